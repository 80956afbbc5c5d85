//! The paper's reward (Sec. III-B "Reward"), all four terms in one struct.

use serde::{Deserialize, Serialize};

/// Episode step limit: an episode ends after this many actions.
pub const MAX_STEPS: u32 = 500;

/// Reward parameters; [`RewardConfig::default`] is the paper's.
///
/// The reward of a step is the sum of
/// - `life_penalty` (−0.01) on every step, to favour short paths;
/// - `short_step_penalty` (−0.25) when a movement action moved the agent less than
///   `short_step_threshold` (0.125 m), to punish collisions (not applied to `Stop`, which
///   does not try to move);
/// - `delta_distance_scale · (d_{t−1} − d_t)`, `d` the geodesic distance (m) to the success
///   region of the closest target instance. The paper says "proportional" without a factor;
///   **1.0 per metre is our choice**. Zero when either distance is not finite;
/// - `success_reward` (+10) on the step that ends the episode with success.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RewardConfig {
    /// Added on every step (−0.01).
    pub life_penalty: f32,
    /// Added when a movement moved less than `short_step_threshold` (−0.25).
    pub short_step_penalty: f32,
    /// Distance (m) under which a move counts as short (0.125).
    pub short_step_threshold: f32,
    /// Factor of the geodesic distance decrease, per metre (1.0, our choice).
    pub delta_distance_scale: f32,
    /// Added on success (+10).
    pub success_reward: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            life_penalty: -0.01,
            short_step_penalty: -0.25,
            short_step_threshold: 0.125,
            delta_distance_scale: 1.0,
            success_reward: 10.0,
        }
    }
}

/// The four terms of one step's reward.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Life penalty.
    pub life: f32,
    /// Short-step (collision) penalty.
    pub short_step: f32,
    /// Delta-distance reward.
    pub delta_distance: f32,
    /// Success reward.
    pub success: f32,
}

impl RewardTerms {
    /// Sum of the terms.
    pub fn total(&self) -> f32 {
        self.life + self.short_step + self.delta_distance + self.success
    }
}

impl RewardConfig {
    /// Terms of one step. `moved` is the distance the step moved (`None` for `Stop`),
    /// `d_prev` / `d_now` the geodesic distances to the closest target before and after.
    pub fn terms(&self, moved: Option<f32>, d_prev: f32, d_now: f32, success: bool) -> RewardTerms {
        let short = moved.is_some_and(|m| m < self.short_step_threshold);
        let delta = if d_prev.is_finite() && d_now.is_finite() {
            self.delta_distance_scale * (d_prev - d_now)
        } else {
            0.0
        };
        RewardTerms {
            life: self.life_penalty,
            short_step: if short { self.short_step_penalty } else { 0.0 },
            delta_distance: delta,
            success: if success { self.success_reward } else { 0.0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terms_fire_when_they_should() {
        let r = RewardConfig::default();
        // A full step toward the goal: life penalty and delta reward only.
        let t = r.terms(Some(0.25), 5.0, 4.75, false);
        assert_eq!(t.life, -0.01);
        assert_eq!(t.short_step, 0.0);
        assert!((t.delta_distance - 0.25).abs() < 1e-6);
        assert_eq!(t.success, 0.0);
        // A blocked step: collision penalty, no delta.
        let t = r.terms(Some(0.05), 5.0, 5.0, false);
        assert_eq!(t.short_step, -0.25);
        assert_eq!(t.delta_distance, 0.0);
        assert!((t.total() - (-0.26)).abs() < 1e-6);
        // Moving away is negative.
        assert!(r.terms(Some(0.25), 4.0, 4.2, false).delta_distance < 0.0);
        // Stop: no short-step penalty; success bonus only on success.
        let t = r.terms(None, 0.0, 0.0, true);
        assert_eq!((t.short_step, t.success), (0.0, 10.0));
        assert_eq!(r.terms(None, 3.0, 3.0, false).success, 0.0);
        // Unreachable distances give no delta.
        assert_eq!(
            r.terms(Some(0.25), f32::INFINITY, 3.0, false)
                .delta_distance,
            0.0
        );
    }
}
