//! Learner → actors: the Q-network weights broadcast.
//!
//! Service [`Channel::Weights`]: publish-subscribe of a byte slice with a [`WeightsHeader`]
//! user header, history [`WEIGHTS_HISTORY`](super::services::WEIGHTS_HISTORY) so a late
//! joiner gets the latest weights. The slice is a safetensors blob of the online Q network
//! (every variable, batch-norm running statistics included, under its ResUNet name; metadata
//! `format = "sscnav-q-v2"`, `preset`, `variant`, `cells`, `updates`; see
//! [`crate::dqn::qnet`]). Actors poll it every `actors.weights_poll_steps` steps and never
//! wait on it.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::node::IpcError;
use super::services::{self, Channel};
use crate::nets::Preset;

/// Layout version carried in [`WeightsHeader::layout_version`] (also in the type name).
pub const WEIGHTS_LAYOUT_VERSION: u32 = 1;

/// User header of one weights message (32 bytes).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("sscnav-weights-v1")]
#[repr(C)]
pub struct WeightsHeader {
    /// [`WEIGHTS_LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Preset code ([`super::preset_code`]).
    pub preset: u8,
    /// Variant code ([`super::variant_code`]).
    pub variant: u8,
    /// Map cells per side.
    pub cells: u16,
    /// The learner's update counter when the weights were taken.
    pub updates: u64,
    /// Transitions the learner had received by then (over all actors: the global step
    /// count of the ε schedule).
    pub transitions: u64,
    /// Bytes of the safetensors blob that follows (the slice length).
    pub blob_len: u64,
}

/// Port factory of the weights broadcast.
pub type WeightsService = PortFactory<ipc::Service, [u8], WeightsHeader>;

/// Open (or create) the weights broadcast of run `run` with the shared limits.
pub fn weights_service(node: &Node<ipc::Service>, run: &str) -> Result<WeightsService, IpcError> {
    let s = Channel::Weights.service_name(run);
    let name =
        ServiceName::new(&s).map_err(|e| IpcError::iceoryx(format!("service name {s:?}"), e))?;
    node.service_builder(&name)
        .publish_subscribe::<[u8]>()
        .user_header::<WeightsHeader>()
        .max_publishers(services::WEIGHTS_MAX_PUBLISHERS)
        .max_subscribers(services::WEIGHTS_MAX_SUBSCRIBERS)
        .max_nodes(services::MAX_NODES)
        .subscriber_max_buffer_size(services::WEIGHTS_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(services::WEIGHTS_HISTORY)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("opening {name}"), e))
}

impl WeightsHeader {
    /// Check a received header against what this actor runs (layout version, preset,
    /// variant, map size, blob length), naming the service and field in the error.
    pub fn check(
        &self,
        preset: Preset,
        variant: crate::runfile::Variant,
        cells: usize,
        payload_len: usize,
        service: &str,
    ) -> Result<(), IpcError> {
        let bad = |detail: String| {
            Err(IpcError::BadMessage {
                service: service.to_string(),
                detail,
            })
        };
        if self.layout_version != WEIGHTS_LAYOUT_VERSION {
            return bad(format!(
                "weights layout_version {} (expected {WEIGHTS_LAYOUT_VERSION})",
                self.layout_version
            ));
        }
        if self.preset != super::preset_code(preset) {
            return bad(format!(
                "weights of preset code {} (this actor runs {preset:?}, code {})",
                self.preset,
                super::preset_code(preset)
            ));
        }
        if self.variant != super::variant_code(variant) {
            return bad(format!(
                "weights of variant code {} (this actor runs {variant:?}, code {})",
                self.variant,
                super::variant_code(variant)
            ));
        }
        if usize::from(self.cells) != cells {
            return bad(format!(
                "weights for {} cells (this actor maps {cells})",
                self.cells
            ));
        }
        if self.blob_len as usize != payload_len {
            return bad(format!(
                "weights blob_len {} but the slice has {payload_len} bytes",
                self.blob_len
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runfile::Variant;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layout_has_the_documented_offsets() {
        assert_eq!(size_of::<WeightsHeader>(), 32);
        assert_eq!(offset_of!(WeightsHeader, preset), 4);
        assert_eq!(offset_of!(WeightsHeader, cells), 6);
        assert_eq!(offset_of!(WeightsHeader, updates), 8);
        assert_eq!(offset_of!(WeightsHeader, blob_len), 24);
    }

    #[test]
    fn weights_of_another_version_or_preset_are_refused() {
        let h = WeightsHeader {
            layout_version: WEIGHTS_LAYOUT_VERSION,
            preset: 0,
            variant: 0,
            cells: 64,
            updates: 7,
            transitions: 9,
            blob_len: 100,
        };
        h.check(Preset::Default, Variant::Sscnav, 64, 100, "w")
            .unwrap();
        let err = WeightsHeader {
            layout_version: 9,
            ..h
        }
        .check(Preset::Default, Variant::Sscnav, 64, 100, "w")
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("layout_version 9") && err.contains("on w"),
            "{err}"
        );
        let err = h
            .check(Preset::Paper, Variant::Sscnav, 64, 100, "w")
            .unwrap_err()
            .to_string();
        assert!(err.contains("preset"), "{err}");
        let err = h
            .check(Preset::Default, Variant::Sa, 64, 100, "w")
            .unwrap_err()
            .to_string();
        assert!(err.contains("variant"), "{err}");
        assert!(
            h.check(Preset::Default, Variant::Sscnav, 128, 100, "w")
                .is_err()
        );
        assert!(
            h.check(Preset::Default, Variant::Sscnav, 64, 99, "w")
                .is_err()
        );
    }
}
