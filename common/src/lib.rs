//! `sscnav-common`: everything the sscnav-rs processes share.
//!
//! | module | what is inside |
//! |---|---|
//! | [`labels`] | the 40 mpcat40 categories as map channels, the 7 targets, the palette |
//! | [`geom`] | Habitat's axis and heading conventions, poses, oriented boxes |
//! | [`nets`] | candle networks (completion, Q) and fast CPU convolution / norm / pool ops |
//! | [`scene`] | procedural houses: generation, JSON, OBJ export, statistics |
//! | [`threads`] | logging and compute-thread set-up for every process |

pub mod geom;
pub mod labels;
pub mod nets;
pub mod scene;
pub mod threads;
