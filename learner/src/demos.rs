//! Learning from demonstrations (`[demonstrations]` of the run file; DQfD, Hester et al. 2018).
//!
//! The shards of `actor demos` are loaded once into a replay buffer of their own (large
//! enough to hold every one: never evicted; their successor links rebuilt as the actors'
//! are). The learner then
//!
//! 1. pretrains: `pretrain_updates` updates on batches drawn from the demonstrations alone,
//!    before the first weights are broadcast (the actors wait for them);
//! 2. in the online phase draws `share · batch` samples of every batch from the
//!    demonstrations (the share decaying linearly from `share_start` to `share_end` over
//!    `share_decay_updates` online updates), the rest from the actors' replay.
//!
//! Demonstration samples get the TD loss and the large-margin loss
//! ([`sscnav_common::dqn::train::margin_loss`]); the actors' samples the TD loss alone.

use std::path::Path;

use anyhow::Context;
use sscnav_common::dqn::demos;
use sscnav_common::dqn::replay::ReplayBuffer;
use sscnav_common::dqn::train::DemoLoss;
use sscnav_common::runfile::{DemonstrationsSection, RunFile};

/// The demonstrations of a run and how they enter its updates.
#[derive(Debug)]
pub struct DemoSet {
    /// Their replay buffer.
    pub replay: ReplayBuffer,
    /// The loss settings.
    pub loss: DemoLoss,
    section: DemonstrationsSection,
    /// Transitions loaded.
    pub transitions: usize,
}

impl DemoSet {
    /// Load the shards of `section.dir` (resolved against the run file's directory) for maps
    /// of `cells²`; a shard of another map size or variant is refused with its path.
    pub fn load(
        rf: &RunFile,
        run_file_path: &Path,
        section: &DemonstrationsSection,
        cells: usize,
    ) -> anyhow::Result<DemoSet> {
        let dir = rf.resolve(run_file_path, &section.dir);
        let shards = demos::list_shards(&dir)
            .with_context(|| "run file demonstrations.dir: the shards of `actor demos`")?;
        if shards.is_empty() {
            anyhow::bail!(
                "run file demonstrations.dir = {}: no shard-*.bin (record them with `actor demos`)",
                dir.display()
            );
        }
        demos::check_manifest(&dir, rf).with_context(|| "run file demonstrations.dir")?;
        let mut all = Vec::new();
        for p in &shards {
            let s = demos::read_shard(p)?;
            all.extend(s.records);
        }
        let variant = sscnav_common::ipc::variant_code(rf.run.variant);
        if let Some(r) = all
            .iter()
            .find(|r| usize::from(r.header.cells) != cells || r.header.variant != variant)
        {
            anyhow::bail!(
                "{}: demonstrations of {} cells and variant code {}; this run has {cells} cells and variant code {variant} (record them with this run file)",
                dir.display(),
                r.header.cells,
                r.header.variant
            );
        }
        let mut replay = ReplayBuffer::new(all.len().max(2) + 1, cells, rf.run.seed ^ 0xde30)?;
        for r in &all {
            replay.push(&r.header, &r.state)?;
        }
        tracing::info!(
            "demonstrations: {} transitions from {} shard(s) in {} ({} sampleable)",
            all.len(),
            shards.len(),
            dir.display(),
            replay.len()
        );
        Ok(DemoSet {
            replay,
            loss: DemoLoss {
                td_weight: section.td_weight,
                margin_weight: section.margin_weight,
                margin: section.margin as f32,
                radius: section.margin_radius as f32,
            },
            transitions: all.len(),
            section: section.clone(),
        })
    }

    /// Updates of the pretraining phase.
    pub fn pretrain_updates(&self) -> u64 {
        self.section.pretrain_updates
    }

    /// Demonstration samples of a batch of `batch` at update `updates` (all of it while
    /// pretraining).
    pub fn share_of(&self, updates: u64, batch: usize) -> usize {
        let s = &self.section;
        if updates < s.pretrain_updates {
            return batch;
        }
        let t = if s.share_decay_updates == 0 {
            1.0
        } else {
            ((updates - s.pretrain_updates) as f64 / s.share_decay_updates as f64).min(1.0)
        };
        let share = s.share_start + (s.share_end - s.share_start) * t;
        ((share * batch as f64).round() as usize).min(batch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_share_decays_linearly_after_pretraining() {
        let section = DemonstrationsSection {
            dir: "d".into(),
            pretrain_updates: 100,
            margin: 0.8,
            margin_radius: 3.0,
            margin_weight: 1.0,
            td_weight: 1.0,
            share_start: 0.5,
            share_end: 0.1,
            share_decay_updates: 1000,
        };
        let set = DemoSet {
            replay: ReplayBuffer::new(4, 8, 0).unwrap(),
            loss: DemoLoss::td_only(),
            section,
            transitions: 0,
        };
        assert_eq!(set.share_of(0, 16), 16);
        assert_eq!(set.share_of(99, 16), 16);
        assert_eq!(set.share_of(100, 16), 8);
        assert_eq!(set.share_of(600, 16), 5); // 0.3 · 16 = 4.8
        assert_eq!(set.share_of(1100, 16), 2);
        assert_eq!(set.share_of(100_000, 16), 2);
    }
}
