//! `sscnav-common`: everything the sscnav-rs processes share.
//!
//! | module | what is inside |
//! |---|---|
//! | [`labels`] | the 40 mpcat40 categories as map channels, the 7 targets, the palette |
//! | [`completion`] | the completion + confidence networks as a pair: input encoding, inference, checkpoints |
//! | [`dqn`] | double DQN: state per variant (compact u8 form), Q network, replay buffer, Adam, the update |
//! | [`exit`] | the exit code of a configuration error (78), which `launch` does not restart |
//! | [`dataset`] | scene-completion training data: exploration samples, verified shards, manifest, reader |
//! | [`ipc`] | iceoryx2 set-up: per-run prefix, nodes, service names, message layouts by direction |
//! | [`mapping`] | the agent-centric semantic top-down map: point clouds, 5-frame aggregation, ground-truth maps |
//! | [`geom`] | Habitat's axis and heading conventions, poses, oriented boxes |
//! | [`render`] | first-person sensors: camera, z-depth / instance / colour frames, rasterizer, reference ray caster |
//! | [`nets`] | candle networks (completion, Q) and fast CPU convolution / norm / pool ops |
//! | [`paths`] | how generated reports name files (relative to the working directory) |
//! | [`runfile`] | the TOML run file of a distributed run: sections, validation, errors naming the key |
//! | [`scene`] | procedural houses: generation, JSON, OBJ export, statistics |
//! | [`segmentation`] | the RGB-D segmentation network (ACNet-style), labelled frames from a split's houses, the network as a pixel labeler |
//! | [`stop`] | the stop checker: 4 in-place views, target pixels within 1 m |
//! | [`nav`] | navigability grid, geodesic distance fields, shortest paths, agent motion |
//! | [`task`] | ObjectNav episodes and splits, sampling, reward, success and SPL, the environment |
//! | [`threads`] | logging and compute-thread set-up for every process |
//! | [`values`] | number parsers of command-line options: finite, positive, in 0..=1, counts ≥ 1 |
//! | [`viz`] | pictures: PNG writing, depth/semantic images, top-down house views, a bitmap font |

pub mod completion;
pub mod dataset;
pub mod dqn;
pub mod exit;
pub mod geom;
pub mod ipc;
pub mod labels;
pub mod mapping;
pub mod nav;
pub mod nets;
pub mod paths;
pub mod render;
pub mod runfile;
pub mod scene;
pub mod segmentation;
pub mod stop;
pub mod task;
pub mod threads;
pub mod values;
pub mod viz;
