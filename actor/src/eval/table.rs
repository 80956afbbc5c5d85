//! The paper's Table I layout: success rate / SPL per target category (Bed, Counter, Shower,
//! Sink, Sofa, Table, Toilet) and on average.
//!
//! **Avg is the mean over episodes**, as in the paper: its Avg column exceeds the mean of its
//! seven category columns in every row (e.g. SSCNav: categories average 0.173 success, Avg
//! 0.271), which only a per-episode mean weighted toward the frequent, easy table episodes
//! gives. The mean over categories (each category weighted equally) is reported beside it.

use super::bootstrap::{self, Interval};
use super::results::EpisodeResult;
use sscnav_common::labels::TARGETS;

/// Success rate and SPL of a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Score {
    /// Episodes.
    pub episodes: usize,
    /// Mean success.
    pub success: f64,
    /// Mean SPL.
    pub spl: f64,
    /// Bootstrap 95 % intervals over episodes of success and SPL ([`bootstrap`]); `None`
    /// where there are no episodes, and for the mean over categories.
    pub interval: Option<(Interval, Interval)>,
}

impl Score {
    /// Score of some results (zeros for none).
    pub fn of<'a>(results: impl IntoIterator<Item = &'a EpisodeResult>) -> Score {
        let pairs: Vec<(f64, f64)> = results
            .into_iter()
            .map(|r| (f64::from(u8::from(r.success)), f64::from(r.spl)))
            .collect();
        let n = pairs.len();
        if n == 0 {
            return Score::default();
        }
        Score {
            episodes: n,
            success: pairs.iter().map(|x| x.0).sum::<f64>() / n as f64,
            spl: pairs.iter().map(|x| x.1).sum::<f64>() / n as f64,
            interval: bootstrap::success_spl(&pairs),
        }
    }

    /// The intervals as `[lo, hi]/[lo, hi]` ("–" without).
    fn interval_cell(&self) -> String {
        match self.interval {
            Some((s, p)) => format!("[{:.3}, {:.3}]/[{:.3}, {:.3}]", s.lo, s.hi, p.lo, p.hi),
            None => "–".to_string(),
        }
    }

    fn cell(&self) -> String {
        if self.episodes == 0 {
            "–".to_string()
        } else {
            format!("{:.3}/{:.3}", self.success, self.spl)
        }
    }
}

/// `bed` → `Bed`.
fn title_case(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
        .unwrap_or_default()
}

/// The table of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Row name (the agent).
    pub model: String,
    /// One score per target, in [`TARGETS`] order.
    pub categories: Vec<(String, Score)>,
    /// Mean over episodes (the paper's Avg).
    pub avg_episodes: Score,
    /// Mean over the categories that have episodes, each weighted equally.
    pub avg_categories: Score,
}

impl Table {
    /// Table of a run's results.
    pub fn new(model: &str, results: &[EpisodeResult]) -> Table {
        let categories: Vec<(String, Score)> = TARGETS
            .iter()
            .map(|c| {
                let name = c.name().to_string();
                let s = Score::of(results.iter().filter(|r| r.category == name));
                (name, s)
            })
            .collect();
        let present: Vec<&Score> = categories
            .iter()
            .map(|(_, s)| s)
            .filter(|s| s.episodes > 0)
            .collect();
        let k = present.len().max(1) as f64;
        let avg_categories = Score {
            episodes: present.iter().map(|s| s.episodes).sum(),
            success: present.iter().map(|s| s.success).sum::<f64>() / k,
            spl: present.iter().map(|s| s.spl).sum::<f64>() / k,
            interval: None,
        };
        Table {
            model: model.to_string(),
            categories,
            avg_episodes: Score::of(results),
            avg_categories,
        }
    }

    /// Markdown: the Table I row, then the episode counts and the per-category mean.
    pub fn markdown(&self) -> String {
        let mut out = String::from("| Model |");
        for (name, _) in &self.categories {
            out += &format!(" {} |", title_case(name));
        }
        out += " Avg |\n|---|";
        out += &"---|".repeat(self.categories.len() + 1);
        out += &format!("\n| {} |", self.model);
        for (_, s) in &self.categories {
            out += &format!(" {} |", s.cell());
        }
        out += &format!(" {} |\n| episodes |", self.avg_episodes.cell());
        for (_, s) in &self.categories {
            out += &format!(" {} |", s.episodes);
        }
        out += &format!(" {} |\n| 95 % interval |", self.avg_episodes.episodes);
        for (_, s) in &self.categories {
            out += &format!(" {} |", s.interval_cell());
        }
        out += &format!(" {} |\n\n", self.avg_episodes.interval_cell());
        out += &format!(
            "Success rate / SPL. Avg = mean over episodes (as the paper's Table I); mean over \
             categories: {}. Intervals: bootstrap over episodes ({} resamples, fixed seed), \
             success / SPL.\n",
            self.avg_categories.cell(),
            bootstrap::RESAMPLES
        );
        out
    }

    /// Several tables as the rows of one (for agents side by side on the same episodes):
    /// success / SPL per category and on average (over episodes), the average's bootstrap
    /// 95 % intervals and the episode count.
    pub fn side_by_side(tables: &[Table]) -> String {
        let mut out = String::from("| Model |");
        if let Some(first) = tables.first() {
            for (name, _) in &first.categories {
                out += &format!(" {} |", title_case(name));
            }
        }
        out += " Avg | Avg 95 % interval | episodes |\n|---|";
        out += &"---|".repeat(tables.first().map_or(0, |t| t.categories.len()) + 3);
        for t in tables {
            out += &format!("\n| {} |", t.model);
            for (_, s) in &t.categories {
                out += &format!(" {} |", s.cell());
            }
            out += &format!(
                " {} | {} | {} |",
                t.avg_episodes.cell(),
                t.avg_episodes.interval_cell(),
                t.avg_episodes.episodes
            );
        }
        out.push('\n');
        out
    }

    /// CSV: `model,category,episodes,success,spl,success_lo,success_hi,spl_lo,spl_hi` (the
    /// bootstrap 95 % intervals; empty for `avg_categories` and categories without episodes;
    /// success and SPL empty too for a category without episodes),
    /// one row per category, then `avg_episodes` and `avg_categories`.
    pub fn csv(&self) -> String {
        let mut out = String::from(
            "model,category,episodes,success,spl,success_lo,success_hi,spl_lo,spl_hi\n",
        );
        let rows = self.categories.iter().map(|(n, s)| (n.as_str(), s)).chain([
            ("avg_episodes", &self.avg_episodes),
            ("avg_categories", &self.avg_categories),
        ]);
        for (name, s) in rows {
            let ci = match s.interval {
                Some((a, b)) => format!("{:.4},{:.4},{:.4},{:.4}", a.lo, a.hi, b.lo, b.hi),
                None => ",,,".to_string(),
            };
            // A category without episodes has no score: empty cells, as `table.md`'s "–".
            let (success, spl) = if s.episodes == 0 {
                (String::new(), String::new())
            } else {
                (format!("{:.4}", s.success), format!("{:.4}", s.spl))
            };
            out += &format!(
                "{},{},{},{success},{spl},{ci}\n",
                self.model, name, s.episodes
            );
        }
        out
    }
}
