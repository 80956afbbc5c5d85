//! The fast path of map aggregation: every point binned into the window of a pose, the highest
//! one winning each cell, with the result of [`aggregate_reference`](super::ego::aggregate_reference)
//! to the bit.
//!
//! # How
//! - **One key per point**, computed once per cloud ([`CloudIndex::build`]): a `u64` whose
//!   order is the reference's order of preference, so "highest wins, earliest on ties" becomes
//!   an integer `max` that does not depend on the order points are visited in:
//!   bits 63..32 the height `y` as an order-preserving integer (`-0.0` counted as `+0.0`, as
//!   f32 comparison does), bits 31..28 the complement of the cloud's rank (older clouds win
//!   ties), bits 27..8 the complement of the point's index in its cloud (earlier points win
//!   ties), bits 7..0 the map channel. 0 never occurs (it would be a NaN height) and marks an
//!   empty cell. Hence at most [`MAX_CLOUDS`] clouds of at most [`MAX_POINTS`] points; the
//!   callers fall back to the reference beyond that.
//! - **Chunks with bounds.** Points are grouped in runs of [`CHUNK`] (in cloud order) with their
//!   bounding box. The f32 window arithmetic (subtract, multiply, add, each rounded) is monotone
//!   in `x` and in `z`, so the extreme cells of a box are those of its corners *as computed*:
//!   a chunk whose corners all fall inside the window (and whose heights all lie in the band)
//!   is binned without per-point tests, a chunk whose corners are all beyond one edge is
//!   skipped, the others take the per-point tests.
//! - **Branch-free, vectorised index pass** (float-only floor; with AVX2 where the CPU has it,
//!   chosen at run time, the same arithmetic 8 points at a time), then a scatter of `max` into
//!   the cells in four interleaved streams (neighbouring pixels often share a cell; interleaving
//!   keeps consecutive read-modify-writes on different cells).

use super::cloud::PointCloud;
use super::{AgentWindow, FLOOR_TOLERANCE_M, MapConfig, TopDownMap};
use crate::labels::UNKNOWN_CHANNEL;
use std::cell::RefCell;

/// Points per chunk (one bounding box each).
pub(crate) const CHUNK: usize = 256;
/// Bits of the point index inside a key.
const INDEX_BITS: u32 = 20;
/// Bits of the cloud rank inside a key.
const RANK_BITS: u32 = 4;
/// Most points per cloud the fast path takes.
pub(crate) const MAX_POINTS: usize = 1 << INDEX_BITS;
/// Most clouds per map the fast path takes.
pub(crate) const MAX_CLOUDS: usize = 1 << RANK_BITS;
const INDEX_MASK: u32 = (1 << INDEX_BITS) - 1;
const RANK_SHIFT: u32 = 8 + INDEX_BITS;

/// f32 → u32 preserving order (`-0.0` and `+0.0` map to the same value; NaN is never asked).
#[inline(always)]
fn order(y: f32) -> u32 {
    let b = (y + 0.0).to_bits();
    b ^ ((((b as i32) >> 31) as u32) | 0x8000_0000)
}

/// Inverse of [`order`].
#[inline(always)]
fn unorder(k: u32) -> f32 {
    let m = ((k as i32) >> 31) as u32;
    f32::from_bits(k ^ (!m | 0x8000_0000))
}

/// Key of point `index` of a cloud, without the rank bits.
#[inline(always)]
fn point_key(y: f32, index: usize, channel: u8) -> u64 {
    let low = ((!(index as u32) & INDEX_MASK) << 8) | channel as u32;
    ((order(y) as u64) << 32) | low as u64
}

/// Rank bits of the `rank`-th cloud (oldest first).
#[inline(always)]
fn rank_bits(rank: usize) -> u64 {
    ((!(rank as u64)) & ((1 << RANK_BITS) - 1)) << RANK_SHIFT
}

/// Bounding box of one chunk; `finite` is false if any coordinate is not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    x: [f32; 2],
    y: [f32; 2],
    z: [f32; 2],
    finite: bool,
}

/// What the fast path precomputes for one cloud: one key per point and one box per chunk.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct CloudIndex {
    keys: Vec<u64>,
    chunks: Vec<Bounds>,
}

impl CloudIndex {
    /// Whether the fast path can take a cloud of `len` points.
    pub(crate) fn fits(len: usize) -> bool {
        len <= MAX_POINTS
    }

    /// Recompute for `cloud` (reusing the buffers). Empty if the cloud does not
    /// [`fit`](Self::fits).
    pub(crate) fn build(&mut self, cloud: &PointCloud) {
        self.keys.clear();
        self.chunks.clear();
        if !Self::fits(cloud.len()) {
            return;
        }
        self.keys.extend(
            cloud
                .y
                .iter()
                .zip(&cloud.channel)
                .enumerate()
                .map(|(i, (&y, &c))| point_key(y, i, c)),
        );
        for ((xs, ys), zs) in cloud
            .x
            .chunks(CHUNK)
            .zip(cloud.y.chunks(CHUNK))
            .zip(cloud.z.chunks(CHUNK))
        {
            self.chunks.push(Bounds {
                x: min_max(xs),
                y: min_max(ys),
                z: min_max(zs),
                finite: xs.iter().chain(ys).chain(zs).all(|v| v.is_finite()),
            });
        }
    }

    /// Whether this index was built for a cloud of `len` points.
    fn matches(&self, len: usize) -> bool {
        self.keys.len() == len && self.chunks.len() == len.div_ceil(CHUNK)
    }
}

/// `[min, max]` of finite values (the caller checks finiteness separately).
fn min_max(v: &[f32]) -> [f32; 2] {
    v.iter()
        .fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], &x| {
            [lo.min(x), hi.max(x)]
        })
}

/// The window arithmetic of [`AgentWindow::cell_of_world`], unpacked.
#[derive(Debug, Clone, Copy)]
struct Params {
    ox: f32,
    oz: f32,
    r: [f32; 2],
    f: [f32; 2],
    half: f32,
    inv: f32,
    n: f32,
    last: f32,
    lo: f32,
    hi: f32,
}

impl Params {
    fn new(win: &AgentWindow, cfg: &MapConfig) -> Params {
        Params {
            ox: win.origin[0],
            oz: win.origin[1],
            r: win.right,
            f: win.forward,
            half: win.half,
            inv: 1.0 / win.cell,
            n: win.cells as f32,
            last: (win.cells - 1) as f32,
            lo: win.floor - FLOOR_TOLERANCE_M,
            hi: win.floor + cfg.max_height,
        }
    }

    /// `(u, v)` of a world point: exactly the operations of [`AgentWindow::cell_of_world`].
    #[inline(always)]
    fn uv(&self, x: f32, z: f32) -> (f32, f32) {
        let (dx, dz) = (x - self.ox, z - self.oz);
        let right = dx * self.r[0] + dz * self.r[1];
        let forward = dx * self.f[0] + dz * self.f[1];
        (
            (right + self.half) * self.inv,
            (forward + self.half) * self.inv,
        )
    }
}

/// Where a chunk lies relative to the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    /// Every point is in the window and in the height band.
    Inside,
    /// No point is.
    Outside,
    /// Per-point tests needed.
    Mixed,
}

/// Classify a chunk by its box (exact: see the module documentation).
fn classify(b: &Bounds, p: &Params) -> Class {
    if !b.finite {
        return Class::Mixed;
    }
    if b.y[1] < p.lo || b.y[0] > p.hi {
        return Class::Outside;
    }
    let (mut u0, mut u1, mut v0, mut v1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for x in b.x {
        for z in b.z {
            let (u, v) = p.uv(x, z);
            (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
        }
    }
    if u1 < 0.0 || v1 < 0.0 || u0 >= p.n || v0 >= p.n {
        return Class::Outside;
    }
    let inside = u0 >= 0.0 && v0 >= 0.0 && u1 < p.n && v1 < p.n;
    if inside && b.y[0] >= p.lo && b.y[1] <= p.hi {
        Class::Inside
    } else {
        Class::Mixed
    }
}

/// `⌊x⌋` for the kernels: a float-only version for baseline x86-64 (where `floor` is a libm
/// call), the instruction where the CPU has one. Both are exact on `[0, 2²²)`, the only
/// range asked.
trait Floor {
    fn floor(x: f32) -> f32;
}

/// 2²³: adding and subtracting it rounds an f32 in `[0, 2²²)` to an integer.
const ROUND: f32 = 8_388_608.0;

/// Float-only floor.
struct RoundTrick;
impl Floor for RoundTrick {
    #[inline(always)]
    fn floor(x: f32) -> f32 {
        let r = (x + ROUND) - ROUND;
        if r > x { r - 1.0 } else { r }
    }
}

/// `f32::floor` (one instruction with SSE4.1 and later).
#[cfg(target_arch = "x86_64")]
struct Native;
#[cfg(target_arch = "x86_64")]
impl Floor for Native {
    #[inline(always)]
    fn floor(x: f32) -> f32 {
        x.floor()
    }
}

/// An integral f32 in `[0, 2²²)` as `u32`, through its bits (vectorises, unlike `as`).
#[inline(always)]
fn small_to_u32(x: f32) -> u32 {
    (x + ROUND).to_bits() - ROUND.to_bits()
}

/// Cell indices of an [`Inside`](Class::Inside) chunk.
#[inline(always)]
fn index_inside<F: Floor>(xs: &[f32], zs: &[f32], idx: &mut [u32], p: &Params) {
    for ((slot, &x), &z) in idx.iter_mut().zip(xs).zip(zs) {
        let (u, v) = p.uv(x, z);
        *slot = small_to_u32((p.last - F::floor(v)) * p.n + F::floor(u));
    }
}

/// Cell indices of a [`Mixed`](Class::Mixed) chunk, `outside` for points not kept.
#[inline(always)]
fn index_mixed<F: Floor>(
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    idx: &mut [u32],
    p: &Params,
    outside: u32,
) {
    for (((slot, &x), &y), &z) in idx.iter_mut().zip(xs).zip(ys).zip(zs) {
        let (u, v) = p.uv(x, z);
        // `&` of comparisons: NaN fails every one.
        let keep = (u >= 0.0) & (u < p.n) & (v >= 0.0) & (v < p.n) & (y >= p.lo) & (y <= p.hi);
        let col = F::floor(u.max(0.0).min(p.last));
        let row = p.last - F::floor(v.max(0.0).min(p.last));
        let i = small_to_u32(row * p.n + col);
        *slot = if keep { i } else { outside };
    }
}

/// `cells[i] = max(cells[i], key | rank)` for every point (indices past the cells skipped),
/// in four interleaved streams.
#[inline(always)]
fn scatter(idx: &[u32], keys: &[u64], rank: u64, cells: &mut [u64]) {
    let mut put = |i: u32, k: u64| {
        if let Some(c) = cells.get_mut(i as usize) {
            *c = (*c).max(k | rank);
        }
    };
    let q = idx.len().min(keys.len()) / 4;
    let (i0, rest) = idx.split_at(q);
    let (i1, rest) = rest.split_at(q);
    let (i2, rest) = rest.split_at(q);
    let (i3, i_tail) = rest.split_at(q);
    let (k0, rest) = keys.split_at(q);
    let (k1, rest) = rest.split_at(q);
    let (k2, rest) = rest.split_at(q);
    let (k3, k_tail) = rest.split_at(q);
    for j in 0..q {
        put(i0[j], k0[j]);
        put(i1[j], k1[j]);
        put(i2[j], k2[j]);
        put(i3[j], k3[j]);
    }
    for (&i, &k) in i_tail.iter().zip(k_tail) {
        put(i, k);
    }
}

/// Bin one cloud into `cells` (`n²` of them).
#[inline(always)]
fn bin_cloud_with<F: Floor>(
    cloud: &PointCloud,
    index: &CloudIndex,
    rank: usize,
    p: &Params,
    cells: &mut [u64],
    idx: &mut [u32; CHUNK],
) {
    let outside = cells.len() as u32;
    let rank = rank_bits(rank);
    let len = cloud.len();
    for (c, b) in index.chunks.iter().enumerate() {
        let start = c * CHUNK;
        let end = (start + CHUNK).min(len);
        let slots = &mut idx[..end - start];
        let (xs, zs) = (&cloud.x[start..end], &cloud.z[start..end]);
        match classify(b, p) {
            Class::Outside => continue,
            Class::Inside => index_inside::<F>(xs, zs, slots, p),
            Class::Mixed => index_mixed::<F>(xs, &cloud.y[start..end], zs, slots, p, outside),
        }
        scatter(slots, &index.keys[start..end], rank, cells);
    }
}

/// [`bin_cloud_with`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn bin_cloud_avx2(
    cloud: &PointCloud,
    index: &CloudIndex,
    rank: usize,
    p: &Params,
    cells: &mut [u64],
    idx: &mut [u32; CHUNK],
) {
    bin_cloud_with::<Native>(cloud, index, rank, p, cells, idx)
}

/// Which compiled kernel to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// The fastest the CPU supports.
    Best,
    /// Baseline x86-64 (SSE2) / the target's baseline elsewhere.
    Baseline,
}

/// Per-thread buffers of the fast path (no allocation once warm).
#[derive(Debug)]
struct Scratch {
    cells: Vec<u64>,
    idx: Box<[u32; CHUNK]>,
    /// Index of a cloud passed without one ([`aggregate`](super::ego::aggregate)).
    index: CloudIndex,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch {
        cells: Vec::new(),
        idx: Box::new([0; CHUNK]),
        index: CloudIndex::default(),
    });
}

/// A cloud to bin, with its index if one was built.
pub(crate) type Source<'a> = (&'a PointCloud, Option<&'a CloudIndex>);

/// Whether the fast path takes these clouds (at most [`MAX_CLOUDS`], each fitting).
pub(crate) fn supports(clouds: &[Source<'_>]) -> bool {
    clouds.len() <= MAX_CLOUDS && clouds.iter().all(|(c, _)| CloudIndex::fits(c.len()))
}

/// The fast path: the map of `clouds` (oldest first) in the window of `win` into `out`. The
/// caller checks [`supports`]. Indexes that do not match their cloud are rebuilt.
pub(crate) fn aggregate_fast(
    clouds: &[Source<'_>],
    win: &AgentWindow,
    cfg: &MapConfig,
    kernel: Kernel,
    out: &mut TopDownMap,
) {
    let n = win.cells;
    let total = n * n;
    let p = Params::new(win, cfg);
    #[cfg(target_arch = "x86_64")]
    let avx2 = kernel == Kernel::Best && std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    SCRATCH.with_borrow_mut(|s| {
        let Scratch { cells, idx, index } = s;
        cells.clear();
        cells.resize(total, 0);
        for (rank, &(cloud, given)) in clouds.iter().enumerate() {
            let ix = match given {
                Some(ix) if ix.matches(cloud.len()) => ix,
                _ => {
                    index.build(cloud);
                    &*index
                }
            };
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                #[allow(unsafe_code)]
                // SAFETY: the CPU supports AVX2 (detected above), the one requirement of
                // calling a function compiled with `target_feature(enable = "avx2")`.
                unsafe {
                    bin_cloud_avx2(cloud, ix, rank, &p, cells, idx)
                };
                continue;
            }
            bin_cloud_with::<RoundTrick>(cloud, ix, rank, &p, cells, idx);
        }
        decode(cells, win.floor, n, out);
    });
}

/// Cells of keys → labels and heights above `floor`.
fn decode(cells: &[u64], floor: f32, n: usize, out: &mut TopDownMap) {
    out.cells = n;
    out.labels.resize(n * n, 0);
    out.heights.resize(n * n, 0.0);
    for ((l, h), &k) in out.labels.iter_mut().zip(&mut out.heights).zip(cells) {
        let seen = k != 0;
        *l = if seen { k as u8 } else { UNKNOWN_CHANNEL as u8 };
        *h = if seen {
            unorder((k >> 32) as u32) - floor
        } else {
            f32::NEG_INFINITY
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn key_order_is_height_then_earliest(
            a in -2.0f32..2.0, b in -2.0f32..2.0, i in 0usize..MAX_POINTS, j in 0usize..MAX_POINTS,
            ra in 0usize..MAX_CLOUDS, rb in 0usize..MAX_CLOUDS, ca in 0u8..40, cb in 0u8..40,
        ) {
            let ka = point_key(a, i, ca) | rank_bits(ra);
            let kb = point_key(b, j, cb) | rank_bits(rb);
            let a_first = (ra, i) < (rb, j);
            let a_wins = a > b || (a == b && a_first);
            prop_assume!((ra, i) != (rb, j));
            prop_assert_eq!(ka > kb, a_wins);
            prop_assert_eq!(unorder((ka >> 32) as u32), a + 0.0);
            prop_assert_eq!(ka as u8, ca);
            prop_assert!(ka != 0);
        }
    }

    #[test]
    fn zero_heights_of_both_signs_tie() {
        assert_eq!(order(-0.0), order(0.0));
        assert!(order(-1e-30) < order(0.0) && order(0.0) < order(1e-30));
        assert!(order(f32::NEG_INFINITY) < order(-1.0));
    }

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
            assert_eq!(small_to_u32(x.floor()), x.floor() as u32);
        }
    }
}
