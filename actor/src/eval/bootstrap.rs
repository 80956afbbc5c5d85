//! Bootstrap 95 % intervals of success rate and SPL over episodes.
//!
//! Episodes are resampled with replacement (success and SPL of an episode stay together),
//! [`RESAMPLES`] times from a fixed seed, so the same results always give the same interval;
//! the interval is the 2.5th and 97.5th percentile of the resampled means.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 2000;

/// Seed of the resampling (fixed: an interval is a function of the results).
const SEED: u64 = 0x5EED_B007;

/// A 95 % interval `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Interval {
    /// 2.5th percentile of the resampled means.
    pub lo: f64,
    /// 97.5th percentile.
    pub hi: f64,
}

impl Interval {
    /// Whether two intervals share a point.
    pub fn overlaps(&self, other: &Interval) -> bool {
        self.lo <= other.hi && other.lo <= self.hi
    }
}

/// Intervals of the mean success and the mean SPL of `(success, spl)` pairs; `None` for no
/// episodes.
pub fn success_spl(pairs: &[(f64, f64)]) -> Option<(Interval, Interval)> {
    let n = pairs.len();
    if n == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED ^ n as u64);
    let mut s_means = Vec::with_capacity(RESAMPLES);
    let mut p_means = Vec::with_capacity(RESAMPLES);
    for _ in 0..RESAMPLES {
        let (mut s, mut p) = (0.0, 0.0);
        for _ in 0..n {
            let (a, b) = pairs[rng.random_range(0..n)];
            s += a;
            p += b;
        }
        s_means.push(s / n as f64);
        p_means.push(p / n as f64);
    }
    Some((percentiles(&mut s_means), percentiles(&mut p_means)))
}

/// The 2.5th and 97.5th percentiles of resampled means (sorts `v`).
pub fn percentiles(v: &mut [f64]) -> Interval {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    Interval {
        lo: at(0.025),
        hi: at(0.975),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        #[test]
        fn the_interval_holds_the_mean_and_lies_in_the_range(
            pairs in proptest::collection::vec((any::<bool>(), 0.0f64..1.0), 1..80)
        ) {
            let pairs: Vec<(f64, f64)> = pairs
                .into_iter()
                .map(|(s, p)| (f64::from(u8::from(s)), if s { p } else { 0.0 }))
                .collect();
            let (s, p) = success_spl(&pairs).unwrap();
            let n = pairs.len() as f64;
            let ms = pairs.iter().map(|x| x.0).sum::<f64>() / n;
            let mp = pairs.iter().map(|x| x.1).sum::<f64>() / n;
            prop_assert!(s.lo <= ms + 1e-12 && ms <= s.hi + 1e-12, "{s:?} {ms}");
            prop_assert!(p.lo <= mp + 1e-12 && mp <= p.hi + 1e-12, "{p:?} {mp}");
            prop_assert!(0.0 <= s.lo && s.hi <= 1.0 && 0.0 <= p.lo && p.hi <= 1.0);
            prop_assert_eq!(success_spl(&pairs), Some((s, p)), "deterministic");
        }
    }

    #[test]
    fn intervals_shrink_with_more_episodes_and_vanish_without_spread() {
        let half = |n: usize| -> Vec<(f64, f64)> {
            (0..n)
                .map(|i| if i % 2 == 0 { (1.0, 0.5) } else { (0.0, 0.0) })
                .collect()
        };
        let (small, _) = success_spl(&half(40)).unwrap();
        let (large, _) = success_spl(&half(700)).unwrap();
        assert!(
            large.hi - large.lo < 0.5 * (small.hi - small.lo),
            "{small:?} {large:?}"
        );
        // The normal approximation for p = 0.5, n = 700: ± 1.96 · 0.0189 = ± 0.037.
        assert!((large.hi - large.lo - 0.074).abs() < 0.015, "{large:?}");
        let all = vec![(1.0, 1.0); 30];
        let (s, p) = success_spl(&all).unwrap();
        assert_eq!((s.lo, s.hi, p.lo, p.hi), (1.0, 1.0, 1.0, 1.0));
        assert_eq!(success_spl(&[]), None);
        assert!(small.overlaps(&large));
        assert!(!Interval { lo: 0.1, hi: 0.2 }.overlaps(&Interval { lo: 0.3, hi: 0.4 }));
    }
}
