//! Double DQN over the spatial action map (the paper's III-B): the state per variant and its
//! compact stored form, the Q network, the replay buffer, Adam with checkpointable moments,
//! and the double-DQN update with its target network.
//!
//! | file | what is inside |
//! |---|---|
//! | [`state`] | [`state::CompactState`] (top-k completion + confidence, u8), the 87-channel network input, variants, [`state::ActionSpace`] |
//! | [`qnet`] | [`qnet::QNet`]: the ResUNet Q network, deterministic init, weights blobs and files |
//! | [`replay`] | [`replay::ReplayBuffer`]: states stored once, successor links, seeded uniform sampling |
//! | [`train`] | [`train::DqnTrainer`]: the double-DQN update, target copies, the learner checkpoint |
//! | [`schedule`] | the ε-greedy schedule and choice |
//! | [`demos`] | demonstration shards: a planner's decisions as transitions (`actor demos`) |

pub mod demos;
pub mod qnet;
pub mod replay;
pub mod schedule;
pub mod state;
pub mod train;

#[cfg(test)]
mod tests;

/// Errors of the DQN pieces.
#[derive(Debug, thiserror::Error)]
pub enum DqnError {
    /// A state, input buffer or action that does not fit the configuration.
    #[error("DQN state: {0}")]
    State(String),
    /// candle failed.
    #[error("DQN network: {0}")]
    Candle(#[from] candle_core::Error),
    /// A checkpoint or weights blob could not be read, written or does not fit.
    #[error(transparent)]
    Checkpoint(#[from] crate::nets::checkpoint::CheckpointError),
    /// A configuration that cannot be used.
    #[error("DQN config: {0}")]
    Config(String),
}
