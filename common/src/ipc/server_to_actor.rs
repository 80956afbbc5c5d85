//! Completion server → actor: the answer to a completion request.
//!
//! A response is an iceoryx2 request-response message with a user header
//! ([`CompletionResponseHeader`]) and a slice payload of `f32`: on success
//! `42 · cells²` values, the completion softmax (41 channels, channel-major, `41 × cells²`:
//! the representation the Q-network's state takes, as the paper feeds the softmax) followed
//! by the confidence (`cells²`, in [0, 1]); on an error the slice is empty and the header
//! carries the status and a short text. Byte layouts: `docs/ipc.md`, section
//! "completion server → actor".

use iceoryx2::prelude::ZeroCopySend;

use crate::labels::NUM_CHANNELS;

pub use super::actor_to_server::COMPLETION_LAYOUT_VERSION;

/// Bytes of the error text in a response header.
pub const ERROR_TEXT_BYTES: usize = 100;

/// `f32` values of a successful response for maps of `cells × cells`: the softmax
/// (41 · cells²) and the confidence (cells²).
pub fn response_len(cells: usize) -> usize {
    (NUM_CHANNELS + 1) * cells * cells
}

/// Status of a response (the header's `status` field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CompletionStatus {
    /// Answered: the payload holds the softmax and the confidence.
    Ok = 0,
    /// The request's layout version is not [`COMPLETION_LAYOUT_VERSION`].
    BadVersion = 1,
    /// The request's `cells` is not the server's map size.
    WrongCells = 2,
    /// The payload does not hold `cells²` bytes.
    WrongSize = 3,
    /// A cell's label is above 40.
    BadLabel = 4,
    /// The model failed on the batch.
    ModelError = 5,
}

impl CompletionStatus {
    /// The status of a raw `status` field, `None` for a code this build does not know.
    pub fn from_u32(v: u32) -> Option<CompletionStatus> {
        Some(match v {
            0 => CompletionStatus::Ok,
            1 => CompletionStatus::BadVersion,
            2 => CompletionStatus::WrongCells,
            3 => CompletionStatus::WrongSize,
            4 => CompletionStatus::BadLabel,
            5 => CompletionStatus::ModelError,
            _ => return None,
        })
    }
}

/// User header of a completion response (128 bytes, `#[repr(C)]`, little-endian).
///
/// | field | type | offset | bytes |
/// |---|---|---|---|
/// | `version` | u32 | 0 | 4 |
/// | `status` | u32 | 4 | 4 |
/// | `cells` | u32 | 8 | 4 |
/// | `client` | u32 | 12 | 4 |
/// | `seq` | u64 | 16 | 8 |
/// | `error_len` | u32 | 24 | 4 |
/// | `error` | [u8; 100] | 28 | 100 |
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sscnav-completion-response-v1")]
pub struct CompletionResponseHeader {
    /// [`COMPLETION_LAYOUT_VERSION`].
    pub version: u32,
    /// A [`CompletionStatus`] code.
    pub status: u32,
    /// The server's map cells per side (also on errors, so a client learns the right size).
    pub cells: u32,
    /// The request's `client`, echoed.
    pub client: u32,
    /// The request's `seq`, echoed.
    pub seq: u64,
    /// Bytes of `error` in use (0 when the status is Ok).
    pub error_len: u32,
    /// UTF-8 error text, truncated to [`ERROR_TEXT_BYTES`] at a character boundary.
    pub error: [u8; ERROR_TEXT_BYTES],
}

impl Default for CompletionResponseHeader {
    fn default() -> Self {
        CompletionResponseHeader {
            version: COMPLETION_LAYOUT_VERSION,
            status: CompletionStatus::Ok as u32,
            cells: 0,
            client: 0,
            seq: 0,
            error_len: 0,
            error: [0; ERROR_TEXT_BYTES],
        }
    }
}

impl CompletionResponseHeader {
    /// Set `status` and the error text (truncated at a character boundary).
    pub fn set_error(&mut self, status: CompletionStatus, text: &str) {
        self.status = status as u32;
        let mut end = text.len().min(ERROR_TEXT_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.error = [0; ERROR_TEXT_BYTES];
        self.error[..end].copy_from_slice(&text.as_bytes()[..end]);
        self.error_len = end as u32;
    }

    /// The error text (lossy for invalid UTF-8 or an out-of-range length).
    pub fn error_text(&self) -> String {
        let n = (self.error_len as usize).min(ERROR_TEXT_BYTES);
        String::from_utf8_lossy(&self.error[..n]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn response_header_layout_is_as_documented() {
        assert_eq!(size_of::<CompletionResponseHeader>(), 128);
        assert_eq!(align_of::<CompletionResponseHeader>(), 8);
        assert_eq!(offset_of!(CompletionResponseHeader, version), 0);
        assert_eq!(offset_of!(CompletionResponseHeader, status), 4);
        assert_eq!(offset_of!(CompletionResponseHeader, cells), 8);
        assert_eq!(offset_of!(CompletionResponseHeader, client), 12);
        assert_eq!(offset_of!(CompletionResponseHeader, seq), 16);
        assert_eq!(offset_of!(CompletionResponseHeader, error_len), 24);
        assert_eq!(offset_of!(CompletionResponseHeader, error), 28);
        assert_eq!(response_len(64), 42 * 4096);
    }

    #[test]
    fn error_text_is_truncated_at_a_character_boundary() {
        let mut h = CompletionResponseHeader::default();
        h.set_error(CompletionStatus::BadLabel, "label 41 at cell 7");
        assert_eq!(h.error_text(), "label 41 at cell 7");
        assert_eq!(
            CompletionStatus::from_u32(h.status),
            Some(CompletionStatus::BadLabel)
        );
        let long = "é".repeat(80); // 160 bytes
        h.set_error(CompletionStatus::ModelError, &long);
        assert_eq!(h.error_len, 100);
        assert_eq!(h.error_text(), "é".repeat(50));
        assert_eq!(CompletionStatus::from_u32(99), None);
    }
}
