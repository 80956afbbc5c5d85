//! The documented message layouts as bytes, for transports that are not shared memory (the
//! Zenoh bridge between hosts): a message is its header's bytes, exactly the `#[repr(C)]`
//! layout of `docs/ipc.md` / `docs/ipc-learner.md` (little-endian, reserved bytes zero),
//! followed by the slice payload where the service has one. So the bytes that cross a
//! network are the same bytes a shared-memory reader sees.
//!
//! Encoding goes field by field at the field's `offset_of!` position (no `unsafe`, no padding
//! read); the tests check that the listed fields cover every byte of each layout.

use std::mem::{offset_of, size_of};

use super::actor_to_learner::{EpisodeResultMsg, TransitionHeader};
use super::heartbeat::Heartbeat;
use super::learner_to_actor::WeightsHeader;

/// A message that is not a layout of this build.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WireError {
    /// Fewer bytes than the header.
    #[error("{what}: {found} bytes, a header needs {expected}")]
    Short {
        /// Which layout.
        what: &'static str,
        /// Bytes the header takes.
        expected: usize,
        /// Bytes received.
        found: usize,
    },
    /// A fixed-size message with a payload after it.
    #[error("{what}: {found} bytes, the layout has exactly {expected}")]
    Long {
        /// Which layout.
        what: &'static str,
        /// Bytes the layout takes.
        expected: usize,
        /// Bytes received.
        found: usize,
    },
    /// A header of another layout version.
    #[error("{what}: layout_version {found} (this build reads {expected})")]
    Version {
        /// Which layout.
        what: &'static str,
        /// The version this build reads.
        expected: u32,
        /// The version in the message.
        found: u32,
    },
}

/// A `#[repr(C)]` layout that can be written to and read from its documented bytes.
pub trait WireLayout: Sized + Copy {
    /// Name for messages (the type name of the layout).
    const NAME: &'static str;
    /// Bytes of the layout (its `size_of`).
    const LEN: usize;
    /// The layout version this build reads.
    const VERSION: u32;
    /// Write the layout into `out[..LEN]`.
    fn write(&self, out: &mut [u8]);
    /// Read a layout from `b[..LEN]` (`b` holds at least `LEN` bytes).
    fn read(b: &[u8]) -> Self;
    /// The `layout_version` field.
    fn layout_version(&self) -> u32;
}

fn arr<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[at..at + N]);
    a
}

macro_rules! wire_layout {
    ($t:ident, $name:literal, $version:path, [$($f:ident : $ty:ty),* $(,)?]) => {
        impl WireLayout for $t {
            const NAME: &'static str = $name;
            const LEN: usize = size_of::<$t>();
            const VERSION: u32 = $version;
            fn write(&self, out: &mut [u8]) {
                out[..Self::LEN].fill(0);
                $(
                    out[offset_of!($t, $f)..offset_of!($t, $f) + size_of::<$ty>()]
                        .copy_from_slice(&self.$f.to_le_bytes());
                )*
            }
            #[allow(clippy::needless_update)]
            fn read(b: &[u8]) -> Self {
                $t {
                    $( $f: <$ty>::from_le_bytes(arr(b, offset_of!($t, $f))), )*
                    ..Default::default()
                }
            }
            fn layout_version(&self) -> u32 {
                self.layout_version
            }
        }
    };
}

wire_layout!(
    TransitionHeader,
    "sscnav-transition-v1",
    super::actor_to_learner::TRANSITION_LAYOUT_VERSION,
    [
        layout_version: u32, actor_id: u32, seq: u64, episode: u64, house_seed: u64,
        weights_updates: u64, step: u32, action: u32, reward: f32, epsilon: f32, cells: u16,
        goal: u8, top_k: u8, flags: u8, variant: u8, payload_len: u32, env_steps: u32,
    ]
);

wire_layout!(
    EpisodeResultMsg,
    "sscnav-episode-result-v1",
    super::actor_to_learner::EPISODE_RESULT_LAYOUT_VERSION,
    [
        layout_version: u32, actor_id: u32, episode: u64, house_seed: u64, env_steps: u64,
        weights_updates: u64, steps: u32, collisions: u32, spl: f32, path_length: f32,
        geodesic_distance: f32, final_distance: f32, episode_return: f32, epsilon: f32,
        category: u8, success: u8, stop_reason: u8, variant: u8,
    ]
);

wire_layout!(
    Heartbeat,
    "sscnav-heartbeat-v1",
    super::heartbeat::HEARTBEAT_LAYOUT_VERSION,
    [
        layout_version: u32, kind: u8, state: u8, id: u32, pid: u32, seq: u64, unix_ms: u64,
        env_steps: u64, episodes: u64, successes: u64, transitions: u64, updates: u64,
        requests: u64, lost: u64, replay_size: u64, loss: f32, mean_q: f32, epsilon: f32,
        rate: f32,
    ]
);

wire_layout!(
    WeightsHeader,
    "sscnav-weights-v1",
    super::learner_to_actor::WEIGHTS_LAYOUT_VERSION,
    [
        layout_version: u32, preset: u8, variant: u8, cells: u16, updates: u64,
        transitions: u64, blob_len: u64,
    ]
);

/// One message: the header's bytes, then `payload`.
pub fn encode<T: WireLayout>(header: &T, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; T::LEN + payload.len()];
    header.write(&mut out);
    out[T::LEN..].copy_from_slice(payload);
    out
}

/// The header and the payload of a message of layout `T` (its version checked).
pub fn decode<T: WireLayout>(bytes: &[u8]) -> Result<(T, &[u8]), WireError> {
    if bytes.len() < T::LEN {
        return Err(WireError::Short {
            what: T::NAME,
            expected: T::LEN,
            found: bytes.len(),
        });
    }
    let h = T::read(bytes);
    if h.layout_version() != T::VERSION {
        return Err(WireError::Version {
            what: T::NAME,
            expected: T::VERSION,
            found: h.layout_version(),
        });
    }
    Ok((h, &bytes[T::LEN..]))
}

/// A fixed-size message of layout `T` (no payload allowed).
pub fn decode_exact<T: WireLayout>(bytes: &[u8]) -> Result<T, WireError> {
    let (h, rest) = decode::<T>(bytes)?;
    if !rest.is_empty() {
        return Err(WireError::Long {
            what: T::NAME,
            expected: T::LEN,
            found: bytes.len(),
        });
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every byte of a layout is either a listed field or a documented reserved field: a
    /// header whose every listed byte is non-zero leaves exactly the reserved bytes zero.
    fn reserved_bytes<T: WireLayout>(h: &T) -> usize {
        let mut out = vec![0xAAu8; T::LEN];
        h.write(&mut out);
        out.iter().filter(|&&b| b == 0).count()
    }

    fn all_ones_transition() -> TransitionHeader {
        TransitionHeader {
            layout_version: u32::MAX,
            actor_id: u32::MAX,
            seq: u64::MAX,
            episode: u64::MAX,
            house_seed: u64::MAX,
            weights_updates: u64::MAX,
            step: u32::MAX,
            action: u32::MAX,
            reward: f32::from_bits(u32::MAX),
            epsilon: f32::from_bits(u32::MAX),
            cells: u16::MAX,
            goal: u8::MAX,
            top_k: u8::MAX,
            flags: u8::MAX,
            variant: u8::MAX,
            reserved: [0; 2],
            payload_len: u32::MAX,
            env_steps: u32::MAX,
        }
    }

    #[test]
    fn the_listed_fields_cover_every_byte_but_the_reserved_ones() {
        // TransitionHeader: reserved [u8; 2].
        assert_eq!(reserved_bytes(&all_ones_transition()), 2);
        let e = EpisodeResultMsg {
            layout_version: u32::MAX,
            actor_id: u32::MAX,
            episode: u64::MAX,
            house_seed: u64::MAX,
            env_steps: u64::MAX,
            weights_updates: u64::MAX,
            steps: u32::MAX,
            collisions: u32::MAX,
            spl: f32::from_bits(u32::MAX),
            path_length: f32::from_bits(u32::MAX),
            geodesic_distance: f32::from_bits(u32::MAX),
            final_distance: f32::from_bits(u32::MAX),
            episode_return: f32::from_bits(u32::MAX),
            epsilon: f32::from_bits(u32::MAX),
            category: u8::MAX,
            success: u8::MAX,
            stop_reason: u8::MAX,
            variant: u8::MAX,
            reserved: 0,
        };
        assert_eq!(reserved_bytes(&e), 4);
        let h = Heartbeat {
            layout_version: u32::MAX,
            kind: u8::MAX,
            state: u8::MAX,
            reserved: [0; 2],
            id: u32::MAX,
            pid: u32::MAX,
            seq: u64::MAX,
            unix_ms: u64::MAX,
            env_steps: u64::MAX,
            episodes: u64::MAX,
            successes: u64::MAX,
            transitions: u64::MAX,
            updates: u64::MAX,
            requests: u64::MAX,
            lost: u64::MAX,
            replay_size: u64::MAX,
            loss: f32::from_bits(u32::MAX),
            mean_q: f32::from_bits(u32::MAX),
            epsilon: f32::from_bits(u32::MAX),
            rate: f32::from_bits(u32::MAX),
        };
        assert_eq!(reserved_bytes(&h), 2);
        let w = WeightsHeader {
            layout_version: u32::MAX,
            preset: u8::MAX,
            variant: u8::MAX,
            cells: u16::MAX,
            updates: u64::MAX,
            transitions: u64::MAX,
            blob_len: u64::MAX,
        };
        assert_eq!(reserved_bytes(&w), 0);
    }

    #[test]
    fn a_transition_round_trips_with_its_payload_at_the_documented_offsets() {
        let h = TransitionHeader {
            layout_version: super::super::actor_to_learner::TRANSITION_LAYOUT_VERSION,
            actor_id: 12,
            seq: 0x0102_0304_0506_0708,
            reward: -0.26,
            cells: 64,
            goal: 5,
            top_k: 4,
            flags: 3,
            payload_len: 3,
            ..Default::default()
        };
        let bytes = encode(&h, &[7, 8, 9]);
        assert_eq!(bytes.len(), 72 + 3);
        // docs/ipc-learner.md: actor_id at 4, seq at 8 (little-endian), cells at 56, goal 58.
        assert_eq!(&bytes[4..8], &12u32.to_le_bytes());
        assert_eq!(&bytes[8..16], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(&bytes[56..58], &64u16.to_le_bytes());
        assert_eq!(bytes[58], 5);
        assert_eq!(&bytes[48..52], &(-0.26f32).to_le_bytes());
        let (back, payload) = decode::<TransitionHeader>(&bytes).unwrap();
        assert_eq!(back, h);
        assert_eq!(payload, &[7, 8, 9]);
    }

    #[test]
    fn short_foreign_or_overlong_messages_are_refused_by_name() {
        let h = Heartbeat::new(super::super::heartbeat::ProcessKind::Actor, 3, 9, 2);
        let bytes = encode(&h, &[]);
        assert_eq!(decode_exact::<Heartbeat>(&bytes).unwrap(), h);
        let err = decode::<Heartbeat>(&bytes[..50]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "sscnav-heartbeat-v1: 50 bytes, a header needs 112"
        );
        let mut v2 = bytes.clone();
        v2[0] = 2;
        let err = decode::<Heartbeat>(&v2).unwrap_err();
        assert!(err.to_string().contains("layout_version 2"), "{err}");
        let long = encode(&h, &[1]);
        assert!(matches!(
            decode_exact::<Heartbeat>(&long),
            Err(WireError::Long { .. })
        ));
        let w = WeightsHeader {
            layout_version: super::super::learner_to_actor::WEIGHTS_LAYOUT_VERSION,
            blob_len: 2,
            ..Default::default()
        };
        let bytes = encode(&w, &[1, 2]);
        let (back, blob) = decode::<WeightsHeader>(&bytes).unwrap();
        assert_eq!((back, blob), (w, &[1u8, 2][..]));
    }
}
