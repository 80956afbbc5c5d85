//! Inter-process communication over iceoryx2 (zero-copy shared memory): the per-run
//! isolation prefix, node set-up, service names and capacity constants, and the message
//! layouts, one module per direction.
//!
//! | module | what is inside |
//! |---|---|
//! | [`node`] | [`node::RunPrefix`] (per-run / per-test isolation), node creation, clean-up of a run's files |
//! | [`services`] | every service name and capacity constant, in one place |
//!
//! Every layout is `#[repr(C)]`, `ZeroCopySend` and carries a versioned `#[type_name]`;
//! `docs/ipc.md` lists each field with its type and bytes so a client in another language
//! can read the streams.

pub mod node;
pub mod services;

pub use node::{IpcError, RunPrefix, create_node, remove_run_files};
