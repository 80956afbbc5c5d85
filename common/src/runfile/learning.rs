//! The run file's keys for learning beyond the paper: waypoint actions and demonstrations.

use std::path::Path;

use super::{
    ActionMode, DEFAULT_WAYPOINT_STEPS, DemonstrationsSection, RunFile, RunFileError, WaypointGoal,
};

impl RunFile {
    /// `actors.waypoint_steps` when the run walks waypoints, `None` for one-step actions.
    pub fn waypoint_steps(&self) -> Option<u32> {
        match self.actors.action_mode {
            ActionMode::Step => None,
            ActionMode::Waypoint => {
                Some(self.actors.waypoint_steps.unwrap_or(DEFAULT_WAYPOINT_STEPS))
            }
        }
    }

    /// The run's row name in a table: the paper's variant name, then what this project adds
    /// (` + waypoints`, ` + demonstrations`, or ` (behaviour cloning)` for a run that only
    /// imitates them), so runs of one variant with other action modes or learning are never
    /// pooled as seeds of one row.
    pub fn setting_name(&self) -> String {
        let mut name = self.run.variant.paper_name().to_string();
        if self.actors.action_mode == ActionMode::Waypoint {
            name += match self.actors.waypoint_goal {
                WaypointGoal::Free => " + waypoints",
                WaypointGoal::Frontier => " + frontier waypoints",
            };
        }
        match &self.demonstrations {
            Some(d) if d.td_weight == 0.0 && d.pretrain_updates >= self.learner.total_updates => {
                name += " (behaviour cloning)";
            }
            Some(_) => name += " + demonstrations",
            None => {}
        }
        name
    }

    pub(super) fn validate_demonstrations(
        &self,
        d: &DemonstrationsSection,
        path: &Path,
    ) -> Result<(), RunFileError> {
        let bad = |key: &str, found: String, expected: &str| {
            Err(RunFileError::Invalid {
                path: path.to_path_buf(),
                key: format!("demonstrations.{key}"),
                found,
                expected: expected.to_string(),
            })
        };
        if d.pretrain_updates > self.learner.total_updates {
            return bad(
                "pretrain_updates",
                d.pretrain_updates.to_string(),
                &format!(
                    "at most learner.total_updates ({})",
                    self.learner.total_updates
                ),
            );
        }
        for (key, v, lo, hi) in [
            ("margin", d.margin, 0.0, 100.0),
            ("margin_weight", d.margin_weight, 0.0, 100.0),
            ("td_weight", d.td_weight, 0.0, 100.0),
            ("share_start", d.share_start, 0.0, 1.0),
            ("share_end", d.share_end, 0.0, 1.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return bad(
                    key,
                    v.to_string(),
                    &format!("a finite number in [{lo}, {hi}]"),
                );
            }
        }
        if !(d.margin_radius.is_finite() && (1.0..=1000.0).contains(&d.margin_radius)) {
            return bad(
                "margin_radius",
                d.margin_radius.to_string(),
                "pixels in [1, 1000]",
            );
        }
        if d.td_weight == 0.0 && d.pretrain_updates < self.learner.total_updates {
            return bad(
                "td_weight",
                "0".into(),
                "> 0 unless pretrain_updates = learner.total_updates (behaviour cloning alone has no online phase)",
            );
        }
        if d.td_weight == 0.0 && d.margin_weight == 0.0 {
            return bad(
                "margin_weight",
                "0".into(),
                "> 0 when td_weight = 0 (nothing to learn)",
            );
        }
        Ok(())
    }
}
