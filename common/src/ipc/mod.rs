//! Inter-process communication over iceoryx2 (zero-copy shared memory): the per-run
//! isolation prefix, node set-up, service names and capacity constants, and the message
//! layouts, one module per direction.
//!
//! | module | what is inside |
//! |---|---|
//! | [`node`] | [`node::RunPrefix`] (per-run / per-test isolation), node creation, clean-up of a run's files |
//! | [`services`] | every service name and capacity constant, in one place |
//! | [`actor_to_server`] | actor → completion server: the completion request header (map as a `[u8]` slice) |
//! | [`server_to_actor`] | completion server → actor: the response header, status codes (softmax + confidence as a `[f32]` slice) |
//! | [`completion_service`] | opening the completion request-response service and its two wake-up event services with the shared limits |
//! | [`completion_client`] | [`completion_client::CompletionClient`]: a [`crate::completion::Completer`] served by the completion server |
//! | [`actor_to_learner`] | transitions (header + compact state) and episode results |
//! | [`learner_to_actor`] | the Q-network weights broadcast (header + safetensors blob) |
//! | [`heartbeat`] | liveness and progress of every process → launch |
//! | [`wire`] | the same layouts as bytes, for the Zenoh bridge between hosts |
//!
//! Every layout is `#[repr(C)]`, `ZeroCopySend` and carries a versioned `#[type_name]`;
//! `docs/ipc.md` lists each field with its type and bytes so a client in another language
//! can read the streams.

pub mod actor_to_learner;
pub mod actor_to_server;
pub mod completion_client;
pub mod completion_service;
pub mod heartbeat;
pub mod learner_to_actor;
pub mod node;
pub mod server_to_actor;
pub mod services;
pub mod wire;

pub use node::{
    IpcError, RunPrefix, SUPERVISOR_PID_ENV, create_node, die_with_supervisor, remove_run_files,
    supervisor_gone,
};

/// Byte code of a network preset in message headers: 0 default, 1 paper.
pub fn preset_code(p: crate::nets::Preset) -> u8 {
    match p {
        crate::nets::Preset::Default => 0,
        crate::nets::Preset::Paper => 1,
    }
}

/// Byte code of a navigation variant in message headers: 0 SSCNav, 1 -CF, 2 -F, 3 /BC, 4 /SA.
pub fn variant_code(v: crate::runfile::Variant) -> u8 {
    use crate::runfile::Variant;
    match v {
        Variant::Sscnav => 0,
        Variant::Cf => 1,
        Variant::F => 2,
        Variant::Bc => 3,
        Variant::Sa => 4,
    }
}
