//! Run-time choice of compiled code for the mapping loops: the same Rust compiled three times,
//! for AVX-512 (16 floats at a time), AVX2 (8) and the target's baseline (SSE2 on x86-64: 4,
//! and no floor instruction), the best the CPU has chosen when called. All do the same f32
//! operations in the same order (Rust never fuses or reorders float arithmetic), so they give
//! the same bits; tests compare them by running code under [`capped`].

use std::cell::Cell;

/// A compiled version, in increasing order of what it needs from the CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Level {
    /// The target's baseline.
    Baseline,
    /// `avx2`.
    Avx2,
    /// `avx2`, `avx512f`, `avx512bw`, `avx512vl`, `avx512dq`.
    Avx512,
}

thread_local! {
    /// The highest level allowed on this thread ([`capped`]).
    static CAP: Cell<Level> = const { Cell::new(Level::Avx512) };
}

/// The best level this CPU supports.
pub(crate) fn supported() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx2")
            && has!("avx512f")
            && has!("avx512bw")
            && has!("avx512vl")
            && has!("avx512dq")
        {
            Level::Avx512
        } else if has!("avx2") {
            Level::Avx2
        } else {
            Level::Baseline
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Level::Baseline
    }
}

/// The level to run now: the best the CPU supports, at most the [`capped`] one.
#[inline]
pub(crate) fn level() -> Level {
    supported().min(CAP.get())
}

/// Run `f` with at most `cap` (on this thread), e.g. as on a CPU without AVX2.
pub(crate) fn capped<R>(cap: Level, f: impl FnOnce() -> R) -> R {
    /// Restores the previous cap, also on unwind.
    struct Restore(Level);
    impl Drop for Restore {
        fn drop(&mut self) {
            CAP.set(self.0);
        }
    }
    let _restore = Restore(CAP.replace(cap.min(CAP.get())));
    f()
}

/// `dispatch!(avx512_call, avx2_call, baseline_call)`: the call for [`level`]; the first two
/// call functions compiled with `#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]` and
/// `#[target_feature(enable = "avx2")]`.
macro_rules! dispatch {
    ($avx512:expr, $avx2:expr, $baseline:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            use $crate::mapping::simd::Level;
            match $crate::mapping::simd::level() {
                #[allow(unsafe_code)]
                // SAFETY: `level` returns `Avx512` only where the CPU supports avx2, avx512f,
                // avx512bw, avx512vl and avx512dq (detected at run time), the one requirement
                // of calling a function compiled with them.
                Level::Avx512 => unsafe { $avx512 },
                #[allow(unsafe_code)]
                // SAFETY: `level` returns `Avx2` only where the CPU supports AVX2 (detected at
                // run time), the one requirement of calling a function compiled with it.
                Level::Avx2 => unsafe { $avx2 },
                Level::Baseline => $baseline,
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

/// `f32::floor` (one instruction with SSE4.1 and later, so with AVX2 and AVX-512).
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
            2_047.999_9,
        ] {
            assert_eq!(RoundTrick::floor(x), x.floor(), "{x}");
            assert_eq!(Native::floor(x), x.floor(), "{x}");
            assert_eq!(small_to_u32(x.floor()), x.floor() as u32);
        }
    }

    #[test]
    fn cap_is_scoped() {
        let before = level();
        capped(Level::Baseline, || {
            assert_eq!(level(), Level::Baseline);
            capped(Level::Avx512, || assert_eq!(level(), Level::Baseline));
        });
        capped(Level::Avx2, || assert!(level() <= Level::Avx2));
        assert_eq!(level(), before);
        assert_eq!(before, supported());
    }
}
