//! The ObjectNav task: splits, episodes and their files, episode sampling, reward, success and
//! SPL.
//!
//! | file | what is inside |
//! |---|---|
//! | [`splits`] | the train / val / test house-seed ranges, fixed here and nowhere else |
//! | [`episode`] | [`Episode`] and [`EpisodeFile`] (Habitat / SSCNav JSON shape), loading, validation |
//! | [`error`] | [`TaskError`] |
//! | [`sampling`] | the paper's episode sampler (legal starts, best path lengths) |
//! | [`reward`] | the paper's four reward terms in one documented struct |
//! | [`env`] | [`Env`](env::Env): reset / step over one house, rendering, reward, success, SPL |
//! | [`metrics`] | success (proximity, visibility), SPL, the visibility pixel test |

pub mod env;
pub mod episode;
pub mod error;
pub mod metrics;
pub mod reward;
pub mod sampling;
pub mod splits;

pub use env::{Action, Env, EnvConfig, Observation, StepInfo, StepResult};
pub use episode::{Episode, EpisodeFile, EpisodeInfo, validate_episode};
pub use error::TaskError;
pub use metrics::{EpisodeMetrics, count_category_pixels, spl};
pub use reward::{MAX_STEPS, RewardConfig, RewardTerms};
pub use sampling::{SamplerConfig, sample_episodes};
pub use splits::Split;

#[cfg(test)]
mod tests;

#[cfg(test)]
mod env_generated_tests;
#[cfg(test)]
mod env_tests;
