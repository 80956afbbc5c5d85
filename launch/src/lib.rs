//! `launch`: one TOML run file describes a distributed run; `launch train` spawns the
//! completion server, the learner and the actors with explicit thread counts, supervises
//! them (restarts, resume, clean shut-down, no shared-memory files left behind), shows and
//! records progress, and writes the run directory. `launch eval` runs greedy evaluation,
//! `launch status` reads a run directory, `launch bench` measures the system.
//!
//! | module | what is inside |
//! |---|---|
//! | [`cli`] | the command line, one file per subcommand |
//! | [`rundir`] | run-directory layout, the run's iceoryx2 prefix, config snapshot, launch state, directory lock |
//! | [`child`] | one child process: command, log file, spawn, signals, how it ended |
//! | [`supervisor`] | start order, readiness, restarts with back-off and limits, shut-down, clean-up |
//! | [`ipc_watch`] | launch's iceoryx2 node: service readiness, dead-node clean-up |
//! | [`signals`] | SIGINT / SIGTERM to launch as a polled termination request |
//! | [`heartbeats`] | the latest heartbeat of every process and the run's totals |
//! | [`events`] | `launch.jsonl`, the run's event history |
//! | [`progress`] | progress from the children's JSONL files: samples, status line |
//! | [`plots`] | the run's curves as PNG files |
//! | [`bridge`] | the bridge between hosts: a run's services over Zenoh, credentials |
//! | [`validation`] | the validation curve: learner snapshots evaluated on validation episodes, the chosen one |
//! | [`probe`] | the bench's transport probe: one-way latency of a message size between two processes |

pub mod bridge;
pub mod child;
pub mod cli;
pub mod events;
pub mod heartbeats;
pub mod ipc_watch;
pub mod plots;
pub mod probe;
pub mod progress;
pub mod rundir;
pub mod signals;
pub mod supervisor;
pub mod validation;

pub use cli::{Cli, run};
