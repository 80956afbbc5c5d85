//! The fast path of map aggregation: every point binned into the window of a pose, the highest
//! one winning each cell, with the result of [`aggregate_reference`](super::ego::aggregate_reference)
//! to the bit.
//!
//! # How
//! - **One key per point**, computed once per cloud ([`CloudIndex::build`]): a `u64` whose
//!   order is the reference's order of preference, so "highest wins, earliest on ties" becomes
//!   an integer `max` that does not depend on the order points are visited in:
//!   bits 63..32 the height `y` as an order-preserving integer (`-0.0` counted as `+0.0`, as
//!   f32 comparison does), bits 31..28 the complement of the cloud's sequence number (clouds
//!   of one map carry increasing numbers, oldest first, so older clouds win ties), bits 27..8
//!   the complement of the point's index in its cloud (earlier points win ties), bits 7..0 the
//!   map channel. 0 never occurs (it would be a NaN height) and marks an empty cell. Hence at
//!   most [`MAX_CLOUDS`] clouds of at most [`MAX_POINTS`] points; the callers fall back to the
//!   reference beyond that. [`EgoMapper`](super::EgoMapper) numbers its frames as they come
//!   and renumbers the held ones when the numbers run out, so its keys are ready to use.
//! - **Chunks with bounds.** Points are grouped in runs of [`CHUNK`] (in cloud order) with their
//!   bounding box. The f32 window arithmetic (subtract, multiply, add, each rounded) is monotone
//!   in `x` and in `z`, so the extreme cells of a box are those of its corners *as computed*:
//!   a chunk whose corners all fall inside the window (and whose heights all lie in the band)
//!   is binned without per-point tests, a chunk whose corners are all beyond one edge is
//!   skipped, the others take the per-point tests.
//! - **Branch-free, vectorised index pass** (float-only floor; with AVX-512 or AVX2 where the
//!   CPU has it, chosen at run time, the same arithmetic 16 or 8 points at a time), then a scatter of `max` into
//!   the cells in four interleaved streams (neighbouring pixels often share a cell; interleaving
//!   keeps consecutive read-modify-writes on different cells). Maps of up to 255² cells use
//!   16-bit cell indices into a fixed 2¹⁶-cell array, so the scatter needs no bounds checks.

use super::cloud::PointCloud;
use super::simd::{Floor, Native, RoundTrick, dispatch, small_to_u32};
use super::{AgentWindow, FLOOR_TOLERANCE_M, MapConfig, TopDownMap};
use crate::labels::UNKNOWN_CHANNEL;
use std::cell::RefCell;

/// Points per chunk (one bounding box each).
pub(crate) const CHUNK: usize = 256;
/// Bits of the point index inside a key.
const INDEX_BITS: u32 = 20;
/// Bits of the cloud sequence number inside a key.
const SEQ_BITS: u32 = 4;
/// Most points per cloud the fast path takes.
pub(crate) const MAX_POINTS: usize = 1 << INDEX_BITS;
/// Most clouds per map the fast path takes.
pub(crate) const MAX_CLOUDS: usize = 1 << SEQ_BITS;
const INDEX_MASK: u32 = (1 << INDEX_BITS) - 1;
const SEQ_SHIFT: u32 = 8 + INDEX_BITS;
const SEQ_MASK: u64 = ((1 << SEQ_BITS) - 1) << SEQ_SHIFT;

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

/// Key of point `index` of a cloud, without the sequence bits.
#[inline(always)]
fn point_key(y: f32, index: usize, channel: u8) -> u64 {
    let low = ((!(index as u32) & INDEX_MASK) << 8) | channel as u32;
    ((order(y) as u64) << 32) | low as u64
}

/// Key bits of sequence number `seq` (`< MAX_CLOUDS`; higher numbers lose ties).
#[inline(always)]
fn seq_bits(seq: usize) -> u64 {
    ((!(seq as u64)) << SEQ_SHIFT) & SEQ_MASK
}

/// Bounding box of one chunk; `finite` is false if any coordinate is not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    x: [f32; 2],
    y: [f32; 2],
    z: [f32; 2],
    finite: bool,
}

/// What the fast path precomputes for one cloud: one key per point (with the cloud's sequence
/// number) and one box per chunk.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct CloudIndex {
    keys: Vec<u64>,
    chunks: Vec<Bounds>,
    seq: usize,
}

impl CloudIndex {
    /// Whether the fast path can take a cloud of `len` points.
    pub(crate) fn fits(len: usize) -> bool {
        len <= MAX_POINTS
    }

    /// Recompute for `cloud` with sequence number `seq` (taken modulo [`MAX_CLOUDS`]),
    /// reusing the buffers. Empty if the cloud does not [`fit`](Self::fits).
    pub(crate) fn build(&mut self, cloud: &PointCloud, seq: usize) {
        dispatch!(
            build_avx512(self, cloud, seq),
            build_avx2(self, cloud, seq),
            build_with(self, cloud, seq)
        )
    }

    /// The sequence number.
    pub(crate) fn seq(&self) -> usize {
        self.seq
    }

    /// Change the sequence number (modulo [`MAX_CLOUDS`]).
    pub(crate) fn renumber(&mut self, seq: usize) {
        self.seq = seq % MAX_CLOUDS;
        let sb = seq_bits(self.seq);
        for k in &mut self.keys {
            *k = (*k & !SEQ_MASK) | sb;
        }
    }

    /// Whether this index was built for a cloud of `len` points.
    fn matches(&self, len: usize) -> bool {
        self.keys.len() == len && self.chunks.len() == len.div_ceil(CHUNK)
    }
}

/// [`CloudIndex::build`].
#[inline(always)]
fn build_with(ix: &mut CloudIndex, cloud: &PointCloud, seq: usize) {
    ix.keys.clear();
    ix.chunks.clear();
    ix.seq = seq % MAX_CLOUDS;
    if !CloudIndex::fits(cloud.len()) {
        return;
    }
    let sb = seq_bits(ix.seq);
    // `extend` from a trusted-length iterator writes each key once (no zero fill first).
    ix.keys.extend(
        cloud
            .y
            .iter()
            .zip(&cloud.channel)
            .enumerate()
            .map(|(i, (&y, &c))| point_key(y, i, c) | sb),
    );
    for ((xs, ys), zs) in cloud
        .x
        .chunks(CHUNK)
        .zip(cloud.y.chunks(CHUNK))
        .zip(cloud.z.chunks(CHUNK))
    {
        let (x, fx) = bounds(xs);
        let (y, fy) = bounds(ys);
        let (z, fz) = bounds(zs);
        ix.chunks.push(Bounds {
            x,
            y,
            z,
            finite: fx && fy && fz,
        });
    }
}

/// [`build_with`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn build_avx2(ix: &mut CloudIndex, cloud: &PointCloud, seq: usize) {
    build_with(ix, cloud, seq)
}

/// [`build_with`] compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
fn build_avx512(ix: &mut CloudIndex, cloud: &PointCloud, seq: usize) {
    build_with(ix, cloud, seq)
}

/// f32 → i32 preserving order (for non-NaN; `-0.0 < +0.0`, numerically equal anyway); NaNs
/// land beyond the infinities.
#[inline(always)]
fn ordered_i32(x: f32) -> i32 {
    let b = x.to_bits() as i32;
    b ^ ((b >> 31) & i32::MAX)
}

/// Inverse of [`ordered_i32`].
#[inline(always)]
fn from_ordered_i32(k: i32) -> f32 {
    f32::from_bits((k ^ ((k >> 31) & i32::MAX)) as u32)
}

/// `([min, max], all finite)` of some values, as integer reductions (they vectorise, float
/// ones do not without reassociation).
#[inline(always)]
fn bounds(v: &[f32]) -> ([f32; 2], bool) {
    let (lo, hi) = v.iter().fold((i32::MAX, i32::MIN), |(lo, hi), &x| {
        let k = ordered_i32(x);
        (lo.min(k), hi.max(k))
    });
    let finite = lo > ordered_i32(f32::NEG_INFINITY) && hi < ordered_i32(f32::INFINITY);
    ([from_ordered_i32(lo), from_ordered_i32(hi)], finite)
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
    /// Every point is in the height band; per-point window tests needed.
    Straddles,
    /// Per-point window and height tests needed.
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
    match (inside, b.y[0] >= p.lo && b.y[1] <= p.hi) {
        (true, true) => Class::Inside,
        (false, true) => Class::Straddles,
        _ => Class::Mixed,
    }
}

/// Cell indices of an [`Inside`](Class::Inside) chunk.
#[inline(always)]
fn index_inside<F: Floor, C: CellStore>(xs: &[f32], zs: &[f32], idx: &mut [C::Idx], p: &Params) {
    for ((slot, &x), &z) in idx.iter_mut().zip(xs).zip(zs) {
        let (u, v) = p.uv(x, z);
        *slot = C::idx(small_to_u32((p.last - F::floor(v)) * p.n + F::floor(u)));
    }
}

/// Cell indices of a [`Mixed`](Class::Mixed) chunk (or, without height tests, of one that
/// [`Straddles`](Class::Straddles)), `outside` for points not kept. Out of the window `u`, `v`
/// may be anything, so is the index computed from them; the test replaces it.
#[inline(always)]
fn index_tested<F: Floor, C: CellStore, const HEIGHTS: bool>(
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    idx: &mut [C::Idx],
    p: &Params,
    outside: u32,
) {
    for (((slot, &x), &y), &z) in idx.iter_mut().zip(xs).zip(ys).zip(zs) {
        let (u, v) = p.uv(x, z);
        // `&` of comparisons: NaN fails every one.
        let mut keep = (u >= 0.0) & (u < p.n) & (v >= 0.0) & (v < p.n);
        if HEIGHTS {
            keep &= (y >= p.lo) & (y <= p.hi);
        }
        let i = small_to_u32((p.last - F::floor(v)) * p.n + F::floor(u));
        *slot = C::idx(if keep { i } else { outside });
    }
}

/// The cells of one map being binned: `max` of keys per cell, at a cell index type.
trait CellStore {
    /// Cell index as the index pass writes it.
    type Idx: Copy + Default;
    /// Index from the pass's `u32` (in range, or the "outside" value).
    fn idx(i: u32) -> Self::Idx;
    /// `cell = max(cell, key)`; the "outside" index is ignored or lands in a spare cell.
    fn put(&mut self, i: Self::Idx, key: u64);
}

/// Cells of maps up to 255² (`n² + 1 ≤ 2¹⁶`): 16-bit indices, the "outside" index `n²`
/// lands in a spare cell, no bounds checks.
/// `DENSE`: many points per cell, update by a branch (see [`aggregate_with`]).
struct SmallCells<'a, const DENSE: bool>(&'a mut [u64; SMALL_CELLS]);

/// Points per cell from which [`SmallCells`] update by a branch.
const DENSE_POINTS_PER_CELL: usize = 12;

/// Size of [`SmallCells`]' array.
const SMALL_CELLS: usize = 1 << 16;

impl<const DENSE: bool> CellStore for SmallCells<'_, DENSE> {
    type Idx = u16;
    #[inline(always)]
    fn idx(i: u32) -> u16 {
        i as u16
    }
    #[inline(always)]
    fn put(&mut self, i: u16, key: u64) {
        let c = &mut self.0[i as usize];
        if DENSE {
            if key > *c {
                *c = key;
            }
        } else {
            *c = (*c).max(key);
        }
    }
}

/// Cells of larger maps: exactly `n²`, 32-bit indices, "outside" (`n²`) skipped.
struct LargeCells<'a>(&'a mut [u64]);

impl CellStore for LargeCells<'_> {
    type Idx = u32;
    #[inline(always)]
    fn idx(i: u32) -> u32 {
        i
    }
    #[inline(always)]
    fn put(&mut self, i: u32, key: u64) {
        if let Some(c) = self.0.get_mut(i as usize) {
            *c = (*c).max(key);
        }
    }
}

/// `put` of every point, in four interleaved streams.
#[inline(always)]
fn scatter<C: CellStore>(idx: &[C::Idx], keys: &[u64], cells: &mut C) {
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
        cells.put(i0[j], k0[j]);
        cells.put(i1[j], k1[j]);
        cells.put(i2[j], k2[j]);
        cells.put(i3[j], k3[j]);
    }
    for (&i, &k) in i_tail.iter().zip(k_tail) {
        cells.put(i, k);
    }
}

/// Bin one cloud; `outside` is the index of points not kept (`n²`).
#[inline(always)]
fn bin_cloud_with<F: Floor, C: CellStore>(
    cloud: &PointCloud,
    index: &CloudIndex,
    p: &Params,
    cells: &mut C,
    idx: &mut [C::Idx; CHUNK],
    outside: u32,
) {
    let len = cloud.len();
    for (c, b) in index.chunks.iter().enumerate() {
        let start = c * CHUNK;
        let end = (start + CHUNK).min(len);
        let slots = &mut idx[..end - start];
        let (xs, zs) = (&cloud.x[start..end], &cloud.z[start..end]);
        match classify(b, p) {
            Class::Outside => continue,
            Class::Inside => index_inside::<F, C>(xs, zs, slots, p),
            Class::Straddles => {
                index_tested::<F, C, false>(xs, &cloud.y[start..end], zs, slots, p, outside)
            }
            Class::Mixed => {
                index_tested::<F, C, true>(xs, &cloud.y[start..end], zs, slots, p, outside)
            }
        }
        scatter(slots, &index.keys[start..end], cells);
    }
}

/// Bin every cloud.
#[inline(always)]
fn bin_all<F: Floor, C: CellStore>(
    clouds: &[(&PointCloud, &CloudIndex)],
    p: &Params,
    cells: &mut C,
    idx: &mut [C::Idx; CHUNK],
    outside: u32,
) {
    for &(cloud, index) in clouds {
        bin_cloud_with::<F, C>(cloud, index, p, cells, idx, outside);
    }
}

/// Per-thread buffers of the fast path (no allocation once warm).
#[derive(Debug)]
struct Scratch {
    /// Cells of maps up to 255² (allocated on first use).
    small: Option<Box<[u64; SMALL_CELLS]>>,
    /// Cells of larger maps.
    large: Vec<u64>,
    idx16: [u16; CHUNK],
    idx32: [u32; CHUNK],
    /// Indexes of clouds passed without (usable) ones.
    indexes: Vec<CloudIndex>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = const {
        RefCell::new(Scratch {
            small: None,
            large: Vec::new(),
            idx16: [0; CHUNK],
            idx32: [0; CHUNK],
            indexes: Vec::new(),
        })
    };
}

/// A cloud to bin, with its index if one was built.
pub(crate) type Source<'a> = (&'a PointCloud, Option<&'a CloudIndex>);

/// Whether the fast path takes these clouds (at most [`MAX_CLOUDS`], each fitting).
pub(crate) fn supports(clouds: &[Source<'_>]) -> bool {
    clouds.len() <= MAX_CLOUDS && clouds.iter().all(|(c, _)| CloudIndex::fits(c.len()))
}

/// The fast path: the map of `clouds` (oldest first) in the window of `win` into `out`. The
/// caller checks [`supports`]. The given indexes are used if they all match their clouds and
/// their sequence numbers increase; otherwise every cloud is indexed afresh.
pub(crate) fn aggregate_fast(
    clouds: &[Source<'_>],
    win: &AgentWindow,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    SCRATCH.with_borrow_mut(|s| {
        dispatch!(
            aggregate_avx512(s, clouds, win, cfg, out),
            aggregate_avx2(s, clouds, win, cfg, out),
            aggregate_with::<RoundTrick>(s, clouds, win, cfg, out)
        )
    });
}

/// [`aggregate_with`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn aggregate_avx2(
    s: &mut Scratch,
    clouds: &[Source<'_>],
    win: &AgentWindow,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    aggregate_with::<Native>(s, clouds, win, cfg, out)
}

/// [`aggregate_with`] compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
fn aggregate_avx512(
    s: &mut Scratch,
    clouds: &[Source<'_>],
    win: &AgentWindow,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    aggregate_with::<Native>(s, clouds, win, cfg, out)
}

/// [`aggregate_fast`] with a floor.
#[inline(always)]
fn aggregate_with<F: Floor>(
    s: &mut Scratch,
    clouds: &[Source<'_>],
    win: &AgentWindow,
    cfg: &MapConfig,
    out: &mut TopDownMap,
) {
    let n = win.cells;
    let total = n * n;
    let p = Params::new(win, cfg);
    let usable = clouds
        .iter()
        .all(|(c, ix)| ix.is_some_and(|ix| ix.matches(c.len())))
        && clouds
            .windows(2)
            .all(|w| w[0].1.map(CloudIndex::seq) < w[1].1.map(CloudIndex::seq));
    let Scratch {
        small,
        large,
        idx16,
        idx32,
        indexes,
    } = s;
    let mut list: [(&PointCloud, &CloudIndex); MAX_CLOUDS] =
        [(&EMPTY_CLOUD, &EMPTY_INDEX); MAX_CLOUDS];
    if usable {
        for (slot, &(c, ix)) in list.iter_mut().zip(clouds) {
            *slot = (c, ix.unwrap_or(&EMPTY_INDEX));
        }
    } else {
        indexes.resize_with(clouds.len().max(indexes.len()), CloudIndex::default);
        for (seq, (ix, &(c, _))) in indexes.iter_mut().zip(clouds).enumerate() {
            build_with(ix, c, seq);
        }
        for ((slot, ix), &(c, _)) in list.iter_mut().zip(indexes.iter()).zip(clouds) {
            *slot = (c, ix);
        }
    }
    let list = &list[..clouds.len()];
    let outside = total as u32;
    if total < SMALL_CELLS {
        let cells = small.get_or_insert_with(|| {
            vec![0; SMALL_CELLS]
                .into_boxed_slice()
                .try_into()
                .unwrap_or_else(|_| unreachable!("a boxed slice of SMALL_CELLS"))
        });
        cells[..=total].fill(0);
        // Many points per cell: a new point rarely beats its cell, so a (well predicted)
        // branch that skips the store beats an unconditional `max` (measured: 15 % at 64² on
        // 5 frames of 120×160; 10 % slower at 128², hence the threshold).
        let points: usize = list.iter().map(|(c, _)| c.len()).sum();
        if points >= DENSE_POINTS_PER_CELL * total {
            bin_all::<F, _>(list, &p, &mut SmallCells::<true>(cells), idx16, outside);
        } else {
            bin_all::<F, _>(list, &p, &mut SmallCells::<false>(cells), idx16, outside);
        }
        decode(&cells[..total], win.floor, n, out);
    } else {
        large.clear();
        large.resize(total, 0);
        bin_all::<F, _>(list, &p, &mut LargeCells(large), idx32, outside);
        decode(large, win.floor, n, out);
    }
}

/// An empty cloud and index, to fill fixed-size lists.
pub(crate) static EMPTY_CLOUD: PointCloud = PointCloud {
    x: Vec::new(),
    y: Vec::new(),
    z: Vec::new(),
    channel: Vec::new(),
};
static EMPTY_INDEX: CloudIndex = CloudIndex {
    keys: Vec::new(),
    chunks: Vec::new(),
    seq: 0,
};

/// Cells of keys → labels and heights above `floor`.
#[inline(always)]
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
            a in -2.0f32..2.0, b in -2.0f32..2.0, tie in prop::bool::ANY,
            i in 0usize..MAX_POINTS, j in 0usize..MAX_POINTS,
            ra in 0usize..MAX_CLOUDS, rb in 0usize..MAX_CLOUDS, ca in 0u8..40, cb in 0u8..40,
        ) {
            // Half the cases are ties: the same height, or zeros of both signs.
            let (a, b) = match (tie, a < 0.0) {
                (false, _) => (a, b),
                (true, true) => (a, a),
                (true, false) => (0.0, -0.0),
            };
            let ka = point_key(a, i, ca) | seq_bits(ra);
            let kb = point_key(b, j, cb) | seq_bits(rb);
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
    fn bounds_and_finiteness() {
        let v: Vec<f32> = (0..37).map(|i| ((i * 7919) % 37) as f32 - 3.0).collect();
        assert_eq!(bounds(&v), ([-3.0, 33.0], true));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, 8, 36] {
                let mut w = v.clone();
                w[at] = bad;
                assert!(!bounds(&w).1, "{bad} at {at}");
            }
        }
        assert_eq!(bounds(&[2.5]), ([2.5, 2.5], true));
        assert_eq!(bounds(&[-0.0, 1e-40, -7.5]), ([-7.5, 1e-40], true));
        for x in [-3.5f32, -0.0, 0.0, 1e-40, 7.25, f32::MAX, f32::INFINITY] {
            assert_eq!(from_ordered_i32(ordered_i32(x)).to_bits(), x.to_bits());
            assert!(ordered_i32(x) >= ordered_i32(-x.abs()));
        }
        let nans = [f32::NAN, -f32::NAN];
        assert!(nans.iter().all(|&n| !bounds(&[1.0, n]).1));
    }
}
