//! ε-greedy exploration: the linear schedule of the run file and the choice itself.

use rand::Rng;

use super::qnet::argmax;

/// Linear ε decay from `start` to `end` over `decay_steps` env steps, then `end`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpsilonSchedule {
    /// ε at step 0.
    pub start: f64,
    /// ε after the decay.
    pub end: f64,
    /// Length of the decay (0: `end` from the start).
    pub decay_steps: u64,
}

impl EpsilonSchedule {
    /// ε after `step` env steps.
    pub fn at(&self, step: u64) -> f64 {
        if self.decay_steps == 0 || step >= self.decay_steps {
            return self.end;
        }
        let f = step as f64 / self.decay_steps as f64;
        self.start + (self.end - self.start) * f
    }
}

/// The action of an ε-greedy policy over `q`: with probability `epsilon` a uniformly random
/// index, else the arg-max. Returns `(index, random?)`.
pub fn epsilon_greedy(q: &[f32], epsilon: f64, rng: &mut impl Rng) -> (usize, bool) {
    if q.is_empty() {
        return (0, false);
    }
    if epsilon > 0.0 && rng.random::<f64>() < epsilon {
        (rng.random_range(0..q.len()), true)
    } else {
        (argmax(q), false)
    }
}
