//! Actor → completion server: a completion request.
//!
//! A request is an iceoryx2 request-response message with a user header
//! ([`CompletionRequestHeader`]) and a slice payload of `u8`, one byte per map cell
//! (row-major, `cells × cells`, a map channel 0..=39 or 40 = unknown). The slice, not a fixed
//! 128² array, so a request is as large as its map (4 KiB at 64², 16 KiB at 128²) and a map of
//! the wrong size is visible as a wrong slice length. Byte layouts: `docs/ipc.md`, section
//! "actor → completion server".

use iceoryx2::prelude::ZeroCopySend;

/// Layout version of the completion request and response (their `version` field).
pub const COMPLETION_LAYOUT_VERSION: u32 = 1;

/// User header of a completion request (40 bytes, `#[repr(C)]`, little-endian).
///
/// | field | type | offset | bytes |
/// |---|---|---|---|
/// | `version` | u32 | 0 | 4 |
/// | `cells` | u32 | 4 | 4 |
/// | `seq` | u64 | 8 | 8 |
/// | `listener_id` | [u64; 2] | 16 | 16 |
/// | `client` | u32 | 32 | 4 |
/// | `reserved` | u32 | 36 | 4 |
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sscnav-completion-request-v1")]
pub struct CompletionRequestHeader {
    /// [`COMPLETION_LAYOUT_VERSION`].
    pub version: u32,
    /// Map cells per side; the payload holds `cells²` bytes.
    pub cells: u32,
    /// The client's sequence number, echoed in the response.
    pub seq: u64,
    /// The client's wake-up listener on `Channel::CompletionClientWake`: its
    /// `UniqueListenerId` value as (low 64 bits, high 64 bits). The server notifies exactly
    /// that listener after answering; (0, 0) asks it to notify every listener.
    pub listener_id: [u64; 2],
    /// A number the client chooses (an actor's index), echoed in the response and in logs.
    pub client: u32,
    /// Zero.
    pub reserved: u32,
}

impl Default for CompletionRequestHeader {
    fn default() -> Self {
        CompletionRequestHeader {
            version: COMPLETION_LAYOUT_VERSION,
            cells: 0,
            seq: 0,
            listener_id: [0, 0],
            client: 0,
            reserved: 0,
        }
    }
}

impl CompletionRequestHeader {
    /// Split a `u128` listener id into the header's (low, high) words.
    pub fn split_listener_id(id: u128) -> [u64; 2] {
        [id as u64, (id >> 64) as u64]
    }

    /// The listener id as one `u128`.
    pub fn listener_id_u128(&self) -> u128 {
        u128::from(self.listener_id[0]) | (u128::from(self.listener_id[1]) << 64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn request_header_layout_is_as_documented() {
        assert_eq!(size_of::<CompletionRequestHeader>(), 40);
        assert_eq!(align_of::<CompletionRequestHeader>(), 8);
        assert_eq!(offset_of!(CompletionRequestHeader, version), 0);
        assert_eq!(offset_of!(CompletionRequestHeader, cells), 4);
        assert_eq!(offset_of!(CompletionRequestHeader, seq), 8);
        assert_eq!(offset_of!(CompletionRequestHeader, listener_id), 16);
        assert_eq!(offset_of!(CompletionRequestHeader, client), 32);
        assert_eq!(offset_of!(CompletionRequestHeader, reserved), 36);
    }

    #[test]
    fn listener_ids_round_trip() {
        for id in [
            0u128,
            1,
            u128::MAX,
            0x0123_4567_89ab_cdef_fedc_ba98_7654_3210,
        ] {
            let h = CompletionRequestHeader {
                listener_id: CompletionRequestHeader::split_listener_id(id),
                ..Default::default()
            };
            assert_eq!(h.listener_id_u128(), id);
        }
    }
}
