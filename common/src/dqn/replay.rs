//! The replay buffer: a ring of states, each with the action taken from it, its reward and
//! a link to the next state, filled from the actors' transition stream and sampled uniformly
//! with a seeded generator.
//!
//! Each message of an actor carries `(s_t, a_t, r_t, flags)`; the next state is the state of
//! the same actor's next message (sequence number + 1, same episode). So every state is stored
//! once: slot `id % capacity` holds message `id` (ids count pushes), and a transition becomes
//! sampleable when its successor arrives (or at once when terminal). Slots are overwritten
//! oldest first and a successor is always newer than its predecessor, so a stored link never
//! points at an overwritten state. A gap in an actor's sequence numbers (messages lost to an
//! overflowing buffer) or a restarted actor leaves the pending transition without a successor:
//! it is never sampled and the gap is counted in [`ReplayBuffer::lost`].
//!
//! Memory: `capacity × (state_len + 32)` bytes, allocated as the buffer fills (36,896 bytes
//! a transition at 64², 147,488 at 128²).

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::DqnError;
use super::state::{TOP_K, state_len};
use crate::ipc::actor_to_learner::{FLAG_TERMINAL, TransitionHeader};

/// Bytes of bookkeeping per slot besides the state (documented memory budget).
pub const SLOT_OVERHEAD_BYTES: usize = 32;

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    id: u64,
    action: u32,
    reward: f32,
    goal: u8,
    terminal: bool,
    complete: bool,
    next: u32,
    /// Env steps the message's action spanned (≥ 1).
    span: u32,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    slot: usize,
    id: u64,
    seq: u64,
    episode: u64,
    done: bool,
}

/// One sampled transition, borrowing the buffer.
#[derive(Debug, Clone, Copy)]
pub struct Sampled<'a> {
    /// Compact state `s_t`.
    pub state: &'a [u8],
    /// Target's channel.
    pub goal: u8,
    /// Action index.
    pub action: u32,
    /// Reward: `r_t`, or for an n-step sample ([`ReplayBuffer::get_n`]) the discounted sum
    /// `r_t + γ^{k_t} r_{t+1} + …` of the messages it spans (each message's own reward already
    /// the discounted sum over the `k` env steps its action spanned: 1 for one-step actions).
    pub reward: f32,
    /// The state the target bootstraps from: `None` when the episode ended within the span.
    pub next: Option<&'a [u8]>,
    /// Env steps between `s_t` and `next` (the target's discount is `γ^steps`): the sum of
    /// the spanned messages' [`TransitionHeader::env_steps`]; 1 for a one-step sample of
    /// one-step actions.
    pub steps: u32,
}

/// Replay buffer over states of `cells²` cells.
#[derive(Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    cells: usize,
    state_len: usize,
    states: Vec<u8>,
    slots: Vec<Slot>,
    pushed: u64,
    complete: usize,
    pending: HashMap<u32, Pending>,
    resumed: HashMap<u32, u64>,
    lost: u64,
    rng: ChaCha8Rng,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` states of `cells²` cells, sampling from `seed`.
    pub fn new(capacity: usize, cells: usize, seed: u64) -> Result<ReplayBuffer, DqnError> {
        if capacity < 2 || capacity > u32::MAX as usize {
            return Err(DqnError::Config(format!(
                "replay capacity {capacity} (expected 2..2^32)"
            )));
        }
        Ok(ReplayBuffer {
            capacity,
            cells,
            state_len: state_len(cells, TOP_K),
            states: Vec::new(),
            slots: Vec::new(),
            pushed: 0,
            complete: 0,
            pending: HashMap::new(),
            resumed: HashMap::new(),
            lost: 0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7265_706c_6179),
        })
    }

    /// Sampleable transitions held.
    pub fn len(&self) -> usize {
        self.complete
    }

    /// Whether no transition can be sampled.
    pub fn is_empty(&self) -> bool {
        self.complete == 0
    }

    /// Messages pushed in total.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Messages lost to sequence gaps.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Per actor, the sequence number of the next message expected (one past the last one
    /// pushed): what a checkpoint keeps so that a resumed learner counts what it missed.
    pub fn next_seqs(&self) -> std::collections::BTreeMap<u32, u64> {
        let mut m: std::collections::BTreeMap<u32, u64> =
            self.resumed.iter().map(|(&k, &v)| (k, v)).collect();
        for (&k, p) in &self.pending {
            m.insert(k, p.seq + 1);
        }
        m
    }

    /// Continue the accounting of an earlier process (a learner resumed from its
    /// checkpoint): `lost` so far, and per actor the next sequence number it expected. The
    /// first message of each actor then counts the gap since then as lost: messages the
    /// earlier process received after its checkpoint, sitting in its buffer when it died,
    /// or sent while no learner listened. An actor whose numbers start again below (it was
    /// restarted too) begins a new count. (Without an expectation an actor's first message
    /// is expected to be its number 0.)
    pub fn resume_accounting(
        &mut self,
        lost: u64,
        next_seqs: &std::collections::BTreeMap<u32, u64>,
    ) {
        self.lost = lost;
        self.resumed = next_seqs.iter().map(|(&k, &v)| (k, v)).collect();
    }

    /// Capacity in states.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Bytes a full buffer takes.
    pub fn full_bytes(&self) -> usize {
        self.capacity * (self.state_len + SLOT_OVERHEAD_BYTES)
    }

    /// The sampling generator's position (for checkpoints).
    pub fn rng_word_pos(&self) -> u128 {
        self.rng.get_word_pos()
    }

    /// Continue the sampling stream at a position from [`rng_word_pos`](Self::rng_word_pos).
    pub fn set_rng_word_pos(&mut self, pos: u128) {
        self.rng.set_word_pos(pos);
    }

    /// Copy one transition message in (header checked against this buffer's map size).
    pub fn push(&mut self, h: &TransitionHeader, state: &[u8]) -> Result<(), DqnError> {
        if usize::from(h.cells) != self.cells || state.len() != self.state_len {
            return Err(DqnError::State(format!(
                "transition of {} cells / {} bytes for a replay buffer of {} cells / {} bytes",
                h.cells,
                state.len(),
                self.cells,
                self.state_len
            )));
        }
        let id = self.pushed;
        let slot = (id % self.capacity as u64) as usize;
        if slot == self.slots.len() {
            self.slots.push(Slot::default());
            self.states.extend_from_slice(state);
        } else {
            if self.slots[slot].complete {
                self.complete -= 1;
            }
            self.states[slot * self.state_len..(slot + 1) * self.state_len].copy_from_slice(state);
        }
        let terminal = h.flags & FLAG_TERMINAL != 0;
        self.slots[slot] = Slot {
            id,
            action: h.action,
            reward: h.reward,
            goal: h.goal,
            terminal,
            complete: terminal,
            next: 0,
            span: h.env_steps.max(1),
        };
        if terminal {
            self.complete += 1;
        }
        self.pushed += 1;
        if !self.pending.contains_key(&h.actor_id) {
            // An actor's first message here: numbers start at 0 in every actor process, so
            // anything before it (or before what a resumed checkpoint expected) was missed.
            let next = self.resumed.remove(&h.actor_id).unwrap_or(0);
            if h.seq > next {
                self.lost += h.seq - next;
            }
        }
        if let Some(p) = self.pending.get(&h.actor_id).copied() {
            if h.seq > p.seq + 1 {
                self.lost += h.seq - p.seq - 1;
            }
            let successor = h.seq == p.seq + 1 && h.episode == p.episode && !p.done;
            let alive = self.slots[p.slot].id == p.id && p.slot != slot;
            if successor && alive {
                let s = &mut self.slots[p.slot];
                s.complete = true;
                s.next = slot as u32;
                self.complete += 1;
            }
        }
        self.pending.insert(
            h.actor_id,
            Pending {
                slot,
                id,
                seq: h.seq,
                episode: h.episode,
                done: terminal,
            },
        );
        Ok(())
    }

    /// Draw `batch` transitions uniformly (with replacement) among the sampleable ones;
    /// `None` while fewer than `batch` are held. Returns slot indices for [`get`](Self::get).
    pub fn sample(&mut self, batch: usize) -> Option<Vec<usize>> {
        if self.complete < batch.max(1) {
            return None;
        }
        let filled = self.slots.len();
        let mut out = Vec::with_capacity(batch);
        while out.len() < batch {
            let i = self.rng.random_range(0..filled);
            if self.slots[i].complete {
                out.push(i);
            }
        }
        Some(out)
    }

    /// The transition in slot `i` (as returned by [`sample`](Self::sample)).
    pub fn get(&self, i: usize) -> Sampled<'_> {
        self.get_n(i, 1, 0.0)
    }

    /// The `n`-step transition from slot `i`: the rewards of up to `n` messages along the
    /// episode, discounted by `gamma` per env step (a message that spanned `k` env steps
    /// discounts the next by `γ^k`), and the state after them. It spans fewer steps `m`
    /// where the episode ends first (then no bootstrap) or where the chain stops at a state
    /// whose own successor has not arrived (lost or not yet sent: then it bootstraps from
    /// that state after `m` steps). Every state of the chain is newer than `s_t`, so none
    /// has been overwritten. `n` = 1 is [`get`](Self::get).
    pub fn get_n(&self, i: usize, n: u32, gamma: f32) -> Sampled<'_> {
        let st = |j: usize| &self.states[j * self.state_len..(j + 1) * self.state_len];
        let first = &self.slots[i];
        let (mut reward, mut last, mut messages, mut scale) = (first.reward, first, 1u32, 1.0f32);
        let mut steps = first.span;
        while messages < n.max(1) && !last.terminal {
            let nx = &self.slots[last.next as usize];
            if !nx.complete {
                break;
            }
            scale *= gamma.powi(i32::try_from(last.span).unwrap_or(i32::MAX));
            reward += scale * nx.reward;
            last = nx;
            messages += 1;
            steps = steps.saturating_add(nx.span);
        }
        Sampled {
            state: st(i),
            goal: first.goal,
            action: first.action,
            reward,
            next: (!last.terminal).then(|| st(last.next as usize)),
            steps,
        }
    }
}
