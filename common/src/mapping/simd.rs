//! Run-time choice of compiled code for the mapping loops: the same Rust compiled twice, for
//! AVX2 (8 floats at a time, a floor instruction) where the CPU has it and for the target's
//! baseline otherwise (SSE2 on x86-64). Both do the same f32 operations in the same order
//! (Rust never fuses or reorders float arithmetic), so they give the same bits; tests compare
//! them by running code inside [`baseline`].

use std::cell::Cell;

thread_local! {
    /// Whether [`baseline`] is in force on this thread.
    static FORCE_BASELINE: Cell<bool> = const { Cell::new(false) };
}

/// Whether the AVX2 versions run now: the CPU has AVX2 and no [`baseline`] is in force.
#[inline]
pub(crate) fn use_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !FORCE_BASELINE.get() && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Run `f` with the baseline versions only (on this thread), as on a CPU without AVX2.
pub(crate) fn baseline<R>(f: impl FnOnce() -> R) -> R {
    /// Restores the previous setting, also on unwind.
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCE_BASELINE.set(self.0);
        }
    }
    let _restore = Restore(FORCE_BASELINE.replace(true));
    f()
}

/// `dispatch!(avx2_call, baseline_call)`: the first (a call of a function compiled with
/// `#[target_feature(enable = "avx2")]`) where [`use_avx2`] says so, else the second.
macro_rules! dispatch {
    ($avx2:expr, $baseline:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if $crate::mapping::simd::use_avx2() {
                #[allow(unsafe_code)]
                // SAFETY: `use_avx2` is true only where the CPU supports AVX2 (detected at run
                // time), the one requirement of calling a function compiled with
                // `target_feature(enable = "avx2")`.
                unsafe {
                    $avx2
                }
            } else {
                $baseline
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $baseline
        }
    }};
}
pub(crate) use dispatch;

/// `⌊x⌋` for the kernels, exact on `[0, 2²²)` (the only range whose results are used; other
/// values give some float): a float-only version for the baseline (where `f32::floor` is a
/// libm call) and the instruction with AVX2.
pub(crate) trait Floor {
    /// `⌊x⌋`.
    fn floor(x: f32) -> f32;
}

/// 2²³: adding and subtracting it rounds an f32 in `[0, 2²²)` to an integer.
const ROUND: f32 = 8_388_608.0;

/// Float-only floor (rounds, then corrects).
#[derive(Debug)]
pub(crate) struct RoundTrick;

impl Floor for RoundTrick {
    #[inline(always)]
    fn floor(x: f32) -> f32 {
        let r = (x + ROUND) - ROUND;
        if r > x { r - 1.0 } else { r }
    }
}

/// `f32::floor` (one instruction with SSE4.1 and later, so with AVX2).
#[derive(Debug)]
pub(crate) struct Native;

impl Floor for Native {
    #[inline(always)]
    fn floor(x: f32) -> f32 {
        x.floor()
    }
}

/// An integral f32 in `[0, 2²²)` as `u32`, through its bits (vectorises, unlike `as`); any
/// other value gives some `u32` (callers replace those).
#[inline(always)]
pub(crate) fn small_to_u32(x: f32) -> u32 {
    (x + ROUND).to_bits().wrapping_sub(ROUND.to_bits())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_floor_matches_floor() {
        for x in [
            0.0f32,
            0.25,
            0.999_999_9,
            1.0,
            1.5,
            63.999_996,
            64.0,
            127.5,
            2047.999_9,
        ] {
            assert_eq!(RoundTrick::floor(x), x.floor(), "{x}");
            assert_eq!(Native::floor(x), x.floor(), "{x}");
            assert_eq!(small_to_u32(x.floor()), x.floor() as u32);
        }
    }

    #[test]
    fn baseline_is_scoped() {
        let before = use_avx2();
        baseline(|| {
            assert!(!use_avx2());
            baseline(|| assert!(!use_avx2()));
            assert!(!use_avx2());
        });
        assert_eq!(use_avx2(), before);
    }
}
