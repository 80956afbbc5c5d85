//! The Q-network's state, per variant, in a compact form that crosses the wire and fills the
//! replay buffer, and its expansion into the network input.
//!
//! # Compact state (what is stored and sent)
//! Per map of `n = cells²` cells, `(2·k + 1) · n` bytes ([`state_len`]), plane-major:
//! - `labels[j·n + i]`, `j < k`: the map channel (0..=40) of the `j`-th most probable class
//!   of cell `i` (descending probability, ties to the lower channel);
//! - `probs[k·n + j·n + i]`: its probability quantised as `round(p · 255)`;
//! - `conf[2k·n + i]`: the cell's confidence quantised as `round(c · 255)`.
//!
//! With `k` = [`TOP_K`] = 4 that is 9 bytes a cell: 36,864 bytes at 64² (the f32 state
//! would be 87 × 4 × 4096 = 1.36 MB; the f32 softmax + confidence alone 672 KB), 147,456 at
//! 128². The mass outside the top 4 is dropped (not renormalised).
//!
//! **The actor acts on exactly what the learner trains on**: it builds the compact state, then
//! expands it with [`CompactState::write_q_input`], the same function the learner uses.
//!
//! # Network input (87 channels)
//! Channels 0..41: the completion (Σ of the top-k probabilities into their channels);
//! channel 41: confidence; channels 42..83: the target's one-hot over the 41 map channels,
//! tiled (the paper's N + 1 = 41 goal channels); channels 83..86: the **agent geometry** of
//! each cell, its centre's agent-frame right offset, forward offset and distance from the
//! agent, divided by half the map side (so right, forward ∈ (−1, 1), distance ∈ [0, √2));
//! channel 86: the **target map**, a copy of channel `goal` of 0..41 (the completion's
//! probability of the target category in each cell; for -CF, the observed target cells).
//!
//! The geometry channels are not in the paper. A spatial action moves the agent one step
//! toward the chosen cell, so a cell's Q value depends on the cell's direction from the agent,
//! the map centre; a fully convolutional network is translation-equivariant and can only learn
//! where the centre is from its padding. The channels hand it the direction (CoordConv, Liu et
//! al. 2018; the spatial-action-map agents of Wu et al. 2020 likewise get agent-position and
//! distance channels). They are the same for every state, so they are not stored. The target
//! map is not new information either (the one-hot selects the same channel), but with it
//! "where might the target be" is one input channel instead of a product of two inputs that
//! the network has to learn first; the one-hot stays for the target's identity (scene priors
//! differ per category).
//!
//! # Variants
//! | variant | channels 0..41 | confidence channel |
//! |---|---|---|
//! | SSCNav, /SA | completion softmax (top-k) | the confidence network's sigmoid |
//! | -CF | the observed map's one-hot (unknown cells: channel 40), no completion | 0 everywhere |
//! | -F | completion softmax (top-k) | 1 everywhere (no confidence estimate: a constant carries no information; 1 = "trust the completion") |
//! | /BC | completion softmax (top-k) | 1 where observed, 0 where not |

use super::DqnError;
use crate::labels::{Category, NUM_CHANNELS, UNKNOWN_CHANNEL};
use crate::mapping::{AgentWindow, MapConfig};
use crate::nets::SparseInput;
use crate::runfile::Variant;
use crate::task::Action;

/// Classes kept per cell in the compact state.
pub const TOP_K: usize = 4;

pub use crate::nets::unet::Q_IN_CHANNELS;

/// Bytes of a compact state of `cells²` cells with `top_k` classes a cell.
pub fn state_len(cells: usize, top_k: usize) -> usize {
    (2 * top_k + 1) * cells * cells
}

/// Whether a variant runs the completion (and confidence) networks.
pub fn needs_completion(variant: Variant) -> bool {
    variant != Variant::Cf
}

/// A compact state ([module docs](self)): top-[`TOP_K`] labels + u8 probabilities + u8
/// confidence per cell, and the target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompactState {
    cells: usize,
    goal: u8,
    bytes: Vec<u8>,
}

fn quantise(p: f32) -> u8 {
    (p.clamp(0.0, 1.0) * 255.0).round() as u8
}

impl CompactState {
    /// Wrap received bytes, checking their length, every label and the goal.
    pub fn from_bytes(cells: usize, goal: u8, bytes: Vec<u8>) -> Result<CompactState, DqnError> {
        let want = state_len(cells, TOP_K);
        if bytes.len() != want {
            return Err(DqnError::State(format!(
                "{} bytes for {cells}×{cells} cells (expected {want})",
                bytes.len()
            )));
        }
        if usize::from(goal) >= NUM_CHANNELS {
            return Err(DqnError::State(format!(
                "goal channel {goal} (expected 0..41)"
            )));
        }
        let n = cells * cells;
        if let Some(i) = bytes[..TOP_K * n]
            .iter()
            .position(|&l| usize::from(l) > UNKNOWN_CHANNEL)
        {
            return Err(DqnError::State(format!(
                "label {} at byte {i} (expected 0..=40)",
                bytes[i]
            )));
        }
        Ok(CompactState { cells, goal, bytes })
    }

    /// The bytes ([`state_len`] of them).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Cells per side.
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// Target's map channel.
    pub fn goal(&self) -> u8 {
        self.goal
    }

    /// The state of `variant` from the observed map (`cells²` channels 0..=40) and, for every
    /// variant but -CF, the completion softmax (`41 · cells²`, channel-major) and confidence
    /// (`cells²`) of that map.
    pub fn build(
        variant: Variant,
        goal: Category,
        cells: usize,
        observed: &[u8],
        completion: Option<(&[f32], &[f32])>,
    ) -> Result<CompactState, DqnError> {
        let n = cells * cells;
        if observed.len() != n {
            return Err(DqnError::State(format!(
                "observed map of {} cells (expected {n})",
                observed.len()
            )));
        }
        let mut bytes = vec![0u8; state_len(cells, TOP_K)];
        let (labels, rest) = bytes.split_at_mut(TOP_K * n);
        let (probs, conf) = rest.split_at_mut(TOP_K * n);
        if variant == Variant::Cf {
            for (i, &l) in observed.iter().enumerate() {
                if usize::from(l) > UNKNOWN_CHANNEL {
                    return Err(DqnError::State(format!(
                        "observed cell {i} has label {l} (expected 0..=40)"
                    )));
                }
                labels[i] = l;
                probs[i] = 255;
            }
            // Confidence stays 0.
        } else {
            let Some((p, c)) = completion else {
                return Err(DqnError::State(format!(
                    "variant {variant:?} needs the completion and confidence"
                )));
            };
            if p.len() != NUM_CHANNELS * n || c.len() != n {
                return Err(DqnError::State(format!(
                    "completion of {} values and confidence of {} (expected {} and {n})",
                    p.len(),
                    c.len(),
                    NUM_CHANNELS * n
                )));
            }
            let (best_l, best_p) = top_k_channels(p, n);
            for j in 0..TOP_K {
                labels[j * n..(j + 1) * n].copy_from_slice(&best_l[j]);
                for (q, &v) in probs[j * n..(j + 1) * n].iter_mut().zip(&best_p[j]) {
                    *q = quantise(v);
                }
            }
            for (i, cf) in conf.iter_mut().enumerate() {
                *cf = match variant {
                    Variant::F => 255,
                    Variant::Bc => {
                        if usize::from(observed[i]) == UNKNOWN_CHANNEL {
                            0
                        } else {
                            255
                        }
                    }
                    _ => quantise(c[i]),
                };
            }
        }
        Ok(CompactState {
            cells,
            goal: goal.channel() as u8,
            bytes,
        })
    }

    /// Expand into the network input, `87 · cells²` f32 (channel-major) written into `out`.
    pub fn write_q_input(&self, out: &mut [f32]) -> Result<(), DqnError> {
        write_q_input(&self.bytes, self.cells, self.goal, out)
    }
}

/// The [`TOP_K`] most probable channels of every cell of a channel-major map (`41 · n`
/// values), in descending order of probability with ties to the lower channel, and their
/// probabilities: `(labels[j][i], probs[j][i])` for rank `j`. Channels are visited in order
/// and a value takes a rank only when strictly greater than its holder, which then shifts
/// down with the ranks below it, as a stable insertion does; the loop runs over cells with
/// selects instead of branches, so it vectorises. With AVX-512, 16 cells at a time keep their
/// ranks in registers; AVX2 and the baseline compile the portable loop
/// ([`crate::mapping::simd`]): the same comparisons and selects, so every level gives the
/// same result.
pub fn top_k_channels(p: &[f32], n: usize) -> ([Vec<u8>; TOP_K], [Vec<f32>; TOP_K]) {
    let mut bl: [Vec<u8>; TOP_K] = std::array::from_fn(|_| vec![0u8; n]);
    let mut bp: [Vec<f32>; TOP_K] = std::array::from_fn(|_| vec![f32::NEG_INFINITY; n]);
    let p = &p[..NUM_CHANNELS * n];
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn avx2(p: &[f32], n: usize, bl: &mut [Vec<u8>; TOP_K], bp: &mut [Vec<f32>; TOP_K]) {
        top_k_rows(p, n, 0..n, bl, bp);
    }
    crate::mapping::simd::dispatch!(
        top_k_avx512(p, n, &mut bl, &mut bp),
        avx2(p, n, &mut bl, &mut bp),
        top_k_rows(p, n, 0..n, &mut bl, &mut bp)
    );
    (bl, bp)
}

/// The loop of [`top_k_channels`] on cells `cells` (inlined into each compiled version): the
/// ranks stream through memory once per channel.
#[inline(always)]
fn top_k_rows(
    p: &[f32],
    n: usize,
    cells: std::ops::Range<usize>,
    bl: &mut [Vec<u8>; TOP_K],
    bp: &mut [Vec<f32>; TOP_K],
) {
    let [l0, l1, l2, l3] = bl;
    let [p0, p1, p2, p3] = bp;
    let (l0, l1, l2, l3) = (&mut l0[..n], &mut l1[..n], &mut l2[..n], &mut l3[..n]);
    let (p0, p1, p2, p3) = (&mut p0[..n], &mut p1[..n], &mut p2[..n], &mut p3[..n]);
    for ch in 0..NUM_CHANNELS {
        let row = &p[ch * n..(ch + 1) * n];
        for i in cells.clone() {
            // Once the channel's value takes a rank, every rank below shifts down by one.
            let (mut v, mut l, mut shifting) = (row[i], ch as u8, false);
            for (bl, bp) in [
                (&mut l0[i], &mut p0[i]),
                (&mut l1[i], &mut p1[i]),
                (&mut l2[i], &mut p2[i]),
                (&mut l3[i], &mut p3[i]),
            ] {
                let gt = shifting || v > *bp;
                shifting = gt;
                let (nv, nl) = if gt { (*bp, *bl) } else { (v, l) };
                if gt {
                    *bp = v;
                    *bl = l;
                }
                v = nv;
                l = nl;
            }
        }
    }
}

/// [`top_k_rows`] with AVX-512 intrinsics: 16 cells at a time keep their ranks in registers
/// while every channel passes (the same comparisons and selects, so the same result); the
/// cells after the last whole 16 take the portable loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
fn top_k_avx512(p: &[f32], n: usize, bl: &mut [Vec<u8>; TOP_K], bp: &mut [Vec<f32>; TOP_K]) {
    use std::arch::x86_64::*;
    const B: usize = 16;
    let whole = n / B * B;
    for i0 in (0..whole).step_by(B) {
        let mut rp = [_mm512_set1_ps(f32::NEG_INFINITY); TOP_K];
        let mut rl = [_mm512_setzero_si512(); TOP_K];
        for ch in 0..NUM_CHANNELS {
            let row = &p[ch * n + i0..ch * n + i0 + B];
            #[allow(unsafe_code)]
            // SAFETY: `row` holds 16 f32 (the slice above is bounds-checked).
            let mut v = unsafe { _mm512_loadu_ps(row.as_ptr()) };
            let mut l = _mm512_set1_epi32(ch as i32);
            let mut shifting: __mmask16 = 0;
            for j in 0..TOP_K {
                let gt = shifting | _mm512_cmp_ps_mask::<_CMP_GT_OQ>(v, rp[j]);
                shifting = gt;
                let (ov, ol) = (rp[j], rl[j]);
                rp[j] = _mm512_mask_blend_ps(gt, ov, v);
                rl[j] = _mm512_mask_blend_epi32(gt, ol, l);
                v = _mm512_mask_blend_ps(gt, v, ov);
                l = _mm512_mask_blend_epi32(gt, l, ol);
            }
        }
        for j in 0..TOP_K {
            let (dp, dl) = (&mut bp[j][i0..i0 + B], &mut bl[j][i0..i0 + B]);
            #[allow(unsafe_code)]
            // SAFETY: `dp` holds 16 f32 and `dl` 16 bytes (bounds-checked slices above);
            // labels are below 41, so narrowing each 32-bit lane to a byte keeps it.
            unsafe {
                _mm512_storeu_ps(dp.as_mut_ptr(), rp[j]);
                _mm_storeu_si128(dl.as_mut_ptr().cast(), _mm512_cvtepi32_epi8(rl[j]));
            }
        }
    }
    top_k_rows(p, n, whole..n, bl, bp);
}

/// Expand compact-state `bytes` (checked by [`CompactState::from_bytes`] or built by
/// [`CompactState::build`]) of `cells²` cells and target channel `goal` into the network
/// input, `87 · cells²` f32 (channel-major) written into `out`.
pub fn write_q_input(
    bytes: &[u8],
    cells: usize,
    goal: u8,
    out: &mut [f32],
) -> Result<(), DqnError> {
    let n = cells * cells;
    if out.len() != Q_IN_CHANNELS * n || bytes.len() != state_len(cells, TOP_K) {
        return Err(DqnError::State(format!(
            "Q input buffer of {} values from a state of {} bytes (expected {} and {})",
            out.len(),
            bytes.len(),
            Q_IN_CHANNELS * n,
            state_len(cells, TOP_K)
        )));
    }
    let goal = usize::from(goal);
    if goal >= NUM_CHANNELS {
        return Err(DqnError::State(format!(
            "goal channel {goal} (expected 0..41)"
        )));
    }
    out[..NUM_CHANNELS * n].fill(0.0);
    let (labels, rest) = bytes.split_at(TOP_K * n);
    let (probs, conf) = rest.split_at(TOP_K * n);
    for j in 0..TOP_K {
        let (l, p) = (&labels[j * n..(j + 1) * n], &probs[j * n..(j + 1) * n]);
        for i in 0..n {
            let ch = usize::from(l[i]).min(UNKNOWN_CHANNEL);
            out[ch * n + i] += f32::from(p[i]) / 255.0;
        }
    }
    let c_out = &mut out[NUM_CHANNELS * n..(NUM_CHANNELS + 1) * n];
    for (o, &c) in c_out.iter_mut().zip(conf) {
        *o = f32::from(c) / 255.0;
    }
    let (head, tail) = out.split_at_mut((2 * NUM_CHANNELS + 1) * n);
    let g = &mut head[(NUM_CHANNELS + 1) * n..];
    g.fill(0.0);
    g[goal * n..(goal + 1) * n].fill(1.0);
    let (geometry, target) = tail.split_at_mut(3 * n);
    write_geometry(cells, geometry);
    target.copy_from_slice(&head[goal * n..(goal + 1) * n]);
    Ok(())
}

/// Entry slots per pixel of [`q_input_sparse`]: the top-k classes, confidence, target map.
pub const Q_SPARSE_ENTRIES: usize = TOP_K + 2;

/// The same network input as [`write_q_input`] for a batch of compact states `(bytes, goal)`,
/// held as a [`SparseInput`] for the exact input layers: per pixel the top-k probabilities
/// in their channels, the confidence (channel 41) and the target map (channel 86), each only
/// where non-zero; the goal one-hot as a constant channel; the geometry as shared planes.
/// Every value is computed as [`write_q_input`] computes it (same f32 operations, same order).
pub fn q_input_sparse(states: &[(&[u8], u8)], cells: usize) -> Result<SparseInput, DqnError> {
    let n = cells * cells;
    let mut x = SparseInput::new(states.len(), Q_IN_CHANNELS, cells, cells, Q_SPARSE_ENTRIES)?;
    for (b, (bytes, goal)) in states.iter().enumerate() {
        if bytes.len() != state_len(cells, TOP_K) {
            return Err(DqnError::State(format!(
                "state of {} bytes (expected {} for {cells}×{cells} cells)",
                bytes.len(),
                state_len(cells, TOP_K)
            )));
        }
        let goal = usize::from(*goal);
        if goal >= NUM_CHANNELS {
            return Err(DqnError::State(format!(
                "goal channel {goal} (expected 0..41)"
            )));
        }
        let (labels, rest) = bytes.split_at(TOP_K * n);
        let (probs, conf) = rest.split_at(TOP_K * n);
        for i in 0..n {
            let mut target = 0f32;
            for j in 0..TOP_K {
                let ch = usize::from(labels[j * n + i]).min(UNKNOWN_CHANNEL);
                let p = f32::from(probs[j * n + i]) / 255.0;
                x.push(b, i, ch, p)?;
                if ch == goal {
                    target += p;
                }
            }
            x.push(b, i, NUM_CHANNELS, f32::from(conf[i]) / 255.0)?;
            x.push(b, i, Q_IN_CHANNELS - 1, target)?;
        }
        x.push_constant(b, NUM_CHANNELS + 1 + goal, 1.0)?;
    }
    x.set_shared_planes(geometry_planes(cells)?)?;
    Ok(x)
}

/// The geometry channels of a `cells²` map as shared planes of a [`q_input_sparse`] input,
/// built once per map size and kept (so the layers' [`crate::nets::SparseCache`] recognises
/// them by identity).
fn geometry_planes(cells: usize) -> Result<std::sync::Arc<SparseInput>, DqnError> {
    static PLANES: std::sync::Mutex<Vec<(usize, std::sync::Arc<SparseInput>)>> =
        std::sync::Mutex::new(Vec::new());
    let mut kept = PLANES.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, p)) = kept.iter().find(|(c, _)| *c == cells) {
        return Ok(p.clone());
    }
    let n = cells * cells;
    let mut geometry = vec![0f32; 3 * n];
    write_geometry(cells, &mut geometry);
    let first = 2 * NUM_CHANNELS + 1;
    let mut x = SparseInput::new(1, Q_IN_CHANNELS, cells, cells, 1)?;
    x.set_shared(&[
        (first, &geometry[..n]),
        (first + 1, &geometry[n..2 * n]),
        (first + 2, &geometry[2 * n..]),
    ])?;
    let planes = x.shared_planes().expect("set above");
    kept.push((cells, planes.clone()));
    Ok(planes)
}

/// The agent-geometry channels (module docs) of a `cells²` map: right, forward, distance,
/// each `cells²` values, into `out` (`3 · cells²`).
fn write_geometry(cells: usize, out: &mut [f32]) {
    let n = cells * cells;
    let (right, rest) = out.split_at_mut(n);
    let (forward, dist) = rest.split_at_mut(n);
    let step = 2.0 / cells as f32;
    for row in 0..cells {
        let f = 1.0 - (row as f32 + 0.5) * step;
        for col in 0..cells {
            let r = -1.0 + (col as f32 + 0.5) * step;
            let i = row * cells + col;
            right[i] = r;
            forward[i] = f;
            dist[i] = (r * r + f * f).sqrt();
        }
    }
}

/// The action set of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSpace {
    /// One action per map pixel (`cells²`): turn toward the pixel's centre and move ≤ 0.25 m.
    Spatial {
        /// Cells per side.
        cells: usize,
    },
    /// /SA: the paper's 8 sparse actions (turn right `k · 45°`, move 0.25 m).
    Sparse,
}

/// Sparse actions of /SA.
pub const SPARSE_ACTIONS: usize = 8;

impl ActionSpace {
    /// The action set of `variant` on maps of `cells²`.
    pub fn of(variant: Variant, cells: usize) -> ActionSpace {
        if variant == Variant::Sa {
            ActionSpace::Sparse
        } else {
            ActionSpace::Spatial { cells }
        }
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        match self {
            ActionSpace::Spatial { cells } => cells * cells,
            ActionSpace::Sparse => SPARSE_ACTIONS,
        }
    }

    /// Whether there are no actions (never, for a valid map).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The environment action of action `index` taken at the agent-centred map of `pose`.
    pub fn to_env_action(
        &self,
        index: usize,
        pose: &crate::geom::Pose,
        map: &MapConfig,
    ) -> Result<Action, DqnError> {
        if index >= self.len() {
            return Err(DqnError::State(format!(
                "action {index} outside 0..{}",
                self.len()
            )));
        }
        Ok(match self {
            ActionSpace::Spatial { cells } => {
                let win = AgentWindow::new(pose, map);
                let [x, z] = win.cell_center_world(index / cells, index % cells);
                Action::MoveToward { x, z }
            }
            ActionSpace::Sparse => Action::Sparse(index as u8),
        })
    }
}
