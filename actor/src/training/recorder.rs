//! Decisions into transitions: what the training actor publishes and `actor demos` records.
//!
//! The evaluation runner reports every step ([`StepRecord`]); the agent hands each decision
//! over a channel as it makes it. A decision's transition stays open while its action runs:
//!
//! - one-step actions (the paper's): one decision per env step; `(s_t, a_t, r_t)` closes when
//!   the next decision is made (`r_t` is then known);
//! - waypoint actions: a decision runs for `k` env steps; its reward is the discounted sum
//!   `r_0 + γ r_1 + … + γ^{k−1} r_{k−1}` of its steps and it carries `k`, so the learner
//!   bootstraps with `γ^k` (a semi-MDP). Steps before the first decision (the opening scan)
//!   belong to no transition;
//! - when the stop checker ends the episode after an action, the stop step's reward is added
//!   at the discount of the action's last step and the transition is terminal; at the step
//!   limit the last transition is terminal and truncated.

use std::sync::mpsc::Receiver;

use sscnav_common::ipc::actor_to_learner::{
    FLAG_DONE, FLAG_RANDOM_ACTION, FLAG_TERMINAL, FLAG_TRUNCATED,
};
use sscnav_common::task::Action;

use crate::agents::dqn::Decision;
use crate::eval::runner::StepRecord;

/// A finished transition: the decision, its (discounted) reward, flags and span.
#[derive(Debug, Clone)]
pub struct Closed {
    /// The decision (state, action, ε, weights).
    pub decision: Decision,
    /// Its reward.
    pub reward: f32,
    /// `FLAG_*` bits (the random-action bit included).
    pub flags: u8,
    /// Env steps it spanned (≥ 1).
    pub env_steps: u32,
}

#[derive(Debug)]
struct Open {
    decision: Decision,
    reward: f32,
    steps: u32,
    scale: f32,
}

impl Open {
    fn new(decision: Decision) -> Open {
        Open {
            decision,
            reward: 0.0,
            steps: 0,
            scale: 1.0,
        }
    }

    fn add(&mut self, r: f32, gamma: f32) {
        self.reward += self.scale * r;
        self.scale *= gamma;
        self.steps += 1;
    }

    fn close(self, flags: u8) -> Closed {
        let random = if self.decision.random {
            FLAG_RANDOM_ACTION
        } else {
            0
        };
        Closed {
            decision: self.decision,
            reward: self.reward,
            flags: flags | random,
            env_steps: self.steps.max(1),
        }
    }
}

/// One episode's open transitions.
#[derive(Debug)]
pub struct EpisodeRecorder {
    gamma: f32,
    sparse_decisions: bool,
    pending: Option<Open>,
    held: Option<Open>,
    ret: f32,
}

impl EpisodeRecorder {
    /// A recorder discounting by `gamma` per env step; `sparse_decisions` when the agent does
    /// not decide at every step (waypoint actions).
    pub fn new(gamma: f32, sparse_decisions: bool) -> EpisodeRecorder {
        EpisodeRecorder {
            gamma,
            sparse_decisions,
            pending: None,
            held: None,
            ret: 0.0,
        }
    }

    /// The sum of the episode's rewards so far (undiscounted).
    pub fn episode_return(&self) -> f32 {
        self.ret
    }

    /// One step record: returns whether an env step was taken from it (a move) and the
    /// transitions it closed. A one-step agent that made no decision for a move is an error.
    pub fn observe(
        &mut self,
        rec: &StepRecord<'_>,
        decisions: &Receiver<Decision>,
    ) -> anyhow::Result<(bool, Vec<Closed>)> {
        let r = rec.info.map(|i| i.reward_terms.total());
        if let Some(r) = r {
            self.ret += r;
        }
        let mut closed = Vec::new();
        match rec.action {
            Some(action) => {
                if let (Some(r), Some(o)) = (r, self.pending.as_mut()) {
                    o.add(r, self.gamma);
                }
                if action == Action::Stop {
                    self.held = self.pending.take();
                    return Ok((false, closed));
                }
                match decisions.try_recv() {
                    Ok(d) => {
                        if let Some(o) = self.pending.take() {
                            closed.push(o.close(0));
                        }
                        self.pending = Some(Open::new(d));
                    }
                    Err(_) if self.sparse_decisions => {}
                    Err(_) => anyhow::bail!("the agent made no decision"),
                }
                Ok((true, closed))
            }
            None => {
                let Some(r) = r else {
                    anyhow::bail!("final step without info");
                };
                if let Some(mut o) = self.held.take() {
                    // The stop checker's stop after the last move: its reward at that move's
                    // discount (the stop is no step of its own).
                    o.reward += o.scale / self.gamma * r;
                    closed.push(o.close(FLAG_DONE | FLAG_TERMINAL));
                } else if let Some(mut o) = self.pending.take() {
                    o.add(r, self.gamma);
                    closed.push(o.close(FLAG_DONE | FLAG_TERMINAL | FLAG_TRUNCATED));
                }
                Ok((false, closed))
            }
        }
    }
}
