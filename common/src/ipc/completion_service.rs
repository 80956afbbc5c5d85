//! The completion services of a run, opened the same way by the server and every client.
//!
//! Three iceoryx2 services carry completions (names from [`Channel`], limits from
//! [`super::services`], because the creator of a service fixes its limits):
//! - [`Channel::Completion`], request-response: requests [`CompletionRequestHeader`] + `[u8]`
//!   map, responses [`CompletionResponseHeader`] + `[f32]` softmax and confidence;
//! - [`Channel::CompletionServerWake`], event: a client notifies after sending requests;
//! - [`Channel::CompletionClientWake`], event: the server notifies the one listener whose id
//!   came in a request header after answering it.
//!
//! Request-response never blocks by itself; the two event services make both sides wait on
//! a listener instead of spinning.

use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponsePortFactory;

use super::IpcError;
use super::actor_to_server::CompletionRequestHeader;
use super::server_to_actor::CompletionResponseHeader;
use super::services::{
    COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT, COMPLETION_MAX_CLIENTS, COMPLETION_MAX_SERVERS,
    COMPLETION_RESPONSE_BUFFER, Channel, MAX_NODES,
};

/// The completion request-response service.
pub type CompletionService = RequestResponsePortFactory<
    ipc::Service,
    [u8],
    CompletionRequestHeader,
    [f32],
    CompletionResponseHeader,
>;

/// A client port of [`CompletionService`].
pub type CompletionClientPort =
    Client<ipc::Service, [u8], CompletionRequestHeader, [f32], CompletionResponseHeader>;

/// A server port of [`CompletionService`].
pub type CompletionServerPort =
    Server<ipc::Service, [u8], CompletionRequestHeader, [f32], CompletionResponseHeader>;

/// An event service (the two wake-up channels).
pub type WakeService = EventPortFactory<ipc::Service>;

fn service_name(channel: Channel, run: &str) -> Result<ServiceName, IpcError> {
    let name = channel.service_name(run);
    ServiceName::new(&name).map_err(|e| IpcError::iceoryx(format!("service name {name:?}"), e))
}

/// Open (or create) run `run`'s completion request-response service.
pub fn open_completion_service(
    node: &Node<ipc::Service>,
    run: &str,
) -> Result<CompletionService, IpcError> {
    let name = service_name(Channel::Completion, run)?;
    node.service_builder(&name)
        .request_response::<[u8], [f32]>()
        .request_user_header::<CompletionRequestHeader>()
        .response_user_header::<CompletionResponseHeader>()
        .max_clients(COMPLETION_MAX_CLIENTS)
        .max_servers(COMPLETION_MAX_SERVERS)
        .max_nodes(MAX_NODES)
        .max_active_requests_per_client(COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(COMPLETION_RESPONSE_BUFFER)
        .max_borrowed_responses_per_pending_response(1)
        .max_loaned_requests(COMPLETION_MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening service {}", name.as_str()), e))
}

/// Open (or create) the event service `channel` (one of the two completion wake-ups) with
/// the shared limits.
pub fn open_wake_service(
    node: &Node<ipc::Service>,
    channel: Channel,
    run: &str,
) -> Result<WakeService, IpcError> {
    let (notifiers, listeners) = match channel {
        Channel::CompletionServerWake => (COMPLETION_MAX_CLIENTS, COMPLETION_MAX_SERVERS),
        Channel::CompletionClientWake => (COMPLETION_MAX_SERVERS, COMPLETION_MAX_CLIENTS),
        other => {
            return Err(IpcError::iceoryx(
                format!("opening {other:?} as a completion wake-up service"),
                "not a completion wake-up channel",
            ));
        }
    };
    let name = service_name(channel, run)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening service {}", name.as_str()), e))
}
