//! Checking requests, writing responses and waking clients.

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use sscnav_common::completion::CompletionOutput;
use sscnav_common::ipc::actor_to_server::{COMPLETION_LAYOUT_VERSION, CompletionRequestHeader};
use sscnav_common::ipc::server_to_actor::{CompletionResponseHeader, CompletionStatus};
use sscnav_common::labels::{NUM_CHANNELS, UNKNOWN_CHANNEL};
use tracing::debug;

/// A request being answered.
pub(super) type Request =
    ActiveRequest<ipc::Service, [u8], CompletionRequestHeader, [f32], CompletionResponseHeader>;

/// Check a request for a server of `cells × cells` maps: the status and text to answer with
/// when it cannot be served.
pub fn check_request(
    h: &CompletionRequestHeader,
    map: &[u8],
    cells: usize,
) -> Result<(), (CompletionStatus, String)> {
    if h.version != COMPLETION_LAYOUT_VERSION {
        return Err((
            CompletionStatus::BadVersion,
            format!(
                "layout version {} (expected {COMPLETION_LAYOUT_VERSION})",
                h.version
            ),
        ));
    }
    if h.cells as usize != cells {
        return Err((
            CompletionStatus::WrongCells,
            format!("cells {} (this server takes {cells})", h.cells),
        ));
    }
    if map.len() != cells * cells {
        return Err((
            CompletionStatus::WrongSize,
            format!(
                "{} map bytes (expected {} for {cells}²)",
                map.len(),
                cells * cells
            ),
        ));
    }
    if let Some(i) = map.iter().position(|&l| usize::from(l) > UNKNOWN_CHANNEL) {
        return Err((
            CompletionStatus::BadLabel,
            format!("label {} at cell {i} (expected 0..=40)", map[i]),
        ));
    }
    Ok(())
}

fn header_for(h: &CompletionRequestHeader, cells: usize) -> CompletionResponseHeader {
    CompletionResponseHeader {
        cells: cells as u32,
        client: h.client,
        seq: h.seq,
        ..Default::default()
    }
}

/// Answer `req` with an error status: whether it was delivered.
pub fn send_error(
    req: &Request,
    h: &CompletionRequestHeader,
    cells: usize,
    status: CompletionStatus,
    text: &str,
) -> bool {
    if !req.is_connected() {
        debug!(
            client = h.client,
            seq = h.seq,
            "client gone before its error answer"
        );
        return false;
    }
    let mut resp = match req.loan_slice_uninit(0) {
        Ok(r) => r,
        Err(e) => {
            debug!(
                client = h.client,
                seq = h.seq,
                "loaning an error answer: {e:?}"
            );
            return false;
        }
    };
    let mut rh = header_for(h, cells);
    rh.set_error(status, text);
    *resp.user_header_mut() = rh;
    match resp.write_from_fn(|_| 0.0).send() {
        Ok(()) => true,
        Err(e) => {
            debug!(
                client = h.client,
                seq = h.seq,
                "sending an error answer: {e:?}"
            );
            false
        }
    }
}

/// Answer `req` with map `i` of `out` (`n` = cells² values per channel): whether it was
/// delivered.
pub fn send_completion(
    req: &Request,
    h: &CompletionRequestHeader,
    out: &CompletionOutput,
    i: usize,
    n: usize,
) -> bool {
    if !req.is_connected() {
        debug!(
            client = h.client,
            seq = h.seq,
            "client gone before its answer"
        );
        return false;
    }
    let split = NUM_CHANNELS * n;
    let mut resp = match req.loan_slice_uninit(split + n) {
        Ok(r) => r,
        Err(e) => {
            debug!(client = h.client, seq = h.seq, "loaning an answer: {e:?}");
            return false;
        }
    };
    *resp.user_header_mut() = header_for(h, out.cells);
    let probs = &out.probs[i * split..(i + 1) * split];
    let conf = &out.confidence[i * n..(i + 1) * n];
    let resp = resp.write_from_fn(|k| if k < split { probs[k] } else { conf[k - split] });
    match resp.send() {
        Ok(()) => true,
        Err(e) => {
            debug!(client = h.client, seq = h.seq, "sending an answer: {e:?}");
            false
        }
    }
}

/// Notify the listeners whose ids are in `ids` (every listener if one id is 0).
pub fn wake_clients(notifier: &Notifier<ipc::Service>, ids: &[u128]) {
    if ids.contains(&0) {
        if let Err(e) = notifier.notify() {
            debug!("waking every client: {e:?}");
        }
        return;
    }
    notifier.for_each_listener(|mono, details| {
        if ids.contains(&details.listener_id.value())
            && let Err(e) = mono.notify()
        {
            debug!("waking listener {}: {e:?}", details.listener_id);
        }
        CallbackProgression::Continue
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(cells: u32) -> CompletionRequestHeader {
        CompletionRequestHeader {
            cells,
            ..Default::default()
        }
    }

    #[test]
    fn requests_are_checked_for_version_size_and_labels() {
        let map = vec![40u8; 64 * 64];
        assert!(check_request(&header(64), &map, 64).is_ok());
        let v2 = CompletionRequestHeader {
            version: 2,
            ..header(64)
        };
        let (s, t) = check_request(&v2, &map, 64).unwrap_err();
        assert_eq!(s, CompletionStatus::BadVersion);
        assert!(t.contains("version 2"), "{t}");
        let (s, t) = check_request(&header(32), &map[..1024], 64).unwrap_err();
        assert_eq!(s, CompletionStatus::WrongCells);
        assert!(t.contains("cells 32") && t.contains("64"), "{t}");
        let (s, t) = check_request(&header(64), &map[..100], 64).unwrap_err();
        assert_eq!(s, CompletionStatus::WrongSize);
        assert!(t.contains("100 map bytes"), "{t}");
        let mut bad = map.clone();
        bad[77] = 41;
        let (s, t) = check_request(&header(64), &bad, 64).unwrap_err();
        assert_eq!(s, CompletionStatus::BadLabel);
        assert!(t.contains("label 41 at cell 77"), "{t}");
    }
}
