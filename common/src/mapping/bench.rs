//! The mapping benchmark (`actor bench map`): rendering, taking in one frame and making a
//! 5-frame map, on the same poses and frame size, through [`EgoMapper`] as an agent uses it,
//! so the cost of mapping per step can be put next to the cost of rendering.

use super::ego::EgoMapper;
use super::simd;
use super::{MapConfig, MappingError, TopDownMap};
use crate::geom::{self, Pose};
use crate::render::{Camera, Frame, Rasterizer};
use crate::scene::House;
use std::time::Instant;

/// One row of the benchmark: a frame size, rendering, projection and map throughputs.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    /// Frame height in pixels.
    pub height: usize,
    /// Frame width in pixels.
    pub width: usize,
    /// Rasterizer frames per second (depth + instance ids, no colour).
    pub render_fps: f64,
    /// Frames taken in per second ([`EgoMapper::push_frame`]: projection into a world point
    /// cloud with ground-truth labels, and its index for the fast path).
    pub project_fps: f64,
    /// Mean points kept per projected frame.
    pub points_per_frame: f64,
    /// Frames aggregated per map.
    pub history: usize,
    /// Per map size (cells per side): `history`-frame maps made per second
    /// ([`EgoMapper::map_into`]).
    pub map_fps: Vec<(usize, f64)>,
    /// The same with the baseline x86-64 (SSE2) code, as on a CPU without AVX2.
    pub map_fps_baseline: Vec<(usize, f64)>,
}

impl BenchRow {
    /// Mapping time per agent step (project the new frame, aggregate one map of `cells`) over
    /// rendering time per step; `None` if `cells` was not measured.
    pub fn mapping_over_render(&self, cells: usize) -> Option<f64> {
        let (_, fps) = self.map_fps.iter().find(|(c, _)| *c == cells)?;
        Some((1.0 / self.project_fps + 1.0 / fps) * self.render_fps)
    }
}

/// Median of a non-empty list of seconds.
fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    let n = t.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    }
}

/// Repeats of every timed operation; the fastest counts (robust to a busy machine).
const REPEATS: usize = 3;

/// Fastest of [`REPEATS`] runs of `f`, with the last result.
fn time<R>(mut f: impl FnMut() -> R) -> (f64, R) {
    let start = Instant::now();
    let mut r = f();
    let mut best = start.elapsed().as_secs_f64();
    for _ in 1..REPEATS {
        let start = Instant::now();
        r = f();
        best = best.min(start.elapsed().as_secs_f64());
    }
    (best, r)
}

/// The agent's last `k` poses ending at `pose`: steps of 0.25 m straight ahead, turning by
/// 10° between steps (a plausible short trajectory; walls are not checked, renderers do not
/// care).
pub fn trajectory(pose: &Pose, k: usize) -> Vec<Pose> {
    let mut out: Vec<Pose> = Vec::with_capacity(k);
    let mut p = *pose;
    out.push(p);
    for _ in 1..k {
        let h = p.heading - 10f32.to_radians();
        let f = geom::forward(p.heading);
        p = Pose {
            position: [
                p.position[0] - 0.25 * f.x,
                p.position[1],
                p.position[2] - 0.25 * f.z,
            ],
            heading: h,
        };
        out.push(p);
    }
    out.reverse();
    out
}

/// Run the benchmark on `poses` (each the end of a [`trajectory`] of `history` frames) for
/// each frame size `(height, width)` and each map size in `cells`, on the current thread.
/// Throughputs are 1 / (median over operations of the fastest of 3 repeats of each).
pub fn run(
    house: &House,
    poses: &[Pose],
    sizes: &[(usize, usize)],
    cells: &[usize],
    history: usize,
) -> Result<Vec<BenchRow>, MappingError> {
    let raster = Rasterizer::new(house);
    let table = house.instance_categories();
    if cells.is_empty() {
        return Err(MappingError::Config {
            field: "cells",
            found: "no map size".into(),
            expected: "at least one map size",
        });
    }
    let mut rows = Vec::with_capacity(sizes.len());
    let cfgs: Vec<MapConfig> = cells
        .iter()
        .map(|&c| MapConfig {
            cells: c,
            history,
            ..MapConfig::default_preset()
        })
        .collect();
    for cfg in &cfgs {
        cfg.validate()?;
    }
    for &(h, w) in sizes {
        let cam = Camera::habitat(w, h);
        let mut frame = Frame::new(&cam);
        // One mapper per map size for the maps; one more, kept full, to time taking frames in
        // (its contents do not matter, only that it is in the steady state).
        let mut mappers: Vec<EgoMapper> = cfgs
            .iter()
            .map(|cfg| EgoMapper::new(*cfg, &cam))
            .collect::<Result<_, _>>()?;
        let mut intake = EgoMapper::new(cfgs[0], &cam)?;
        let mut map = TopDownMap::unknown(1);
        let (mut t_render, mut t_project) = (Vec::new(), Vec::new());
        let mut t_maps: Vec<Vec<f64>> = vec![Vec::new(); cfgs.len()];
        let mut t_base: Vec<Vec<f64>> = vec![Vec::new(); cfgs.len()];
        let mut points = 0usize;
        // One untimed warm-up pose.
        for (pi, pose) in poses.first().into_iter().chain(poses).enumerate() {
            let warm = pi == 0;
            for m in &mut mappers {
                m.clear();
            }
            for p in trajectory(pose, history) {
                let (tr, ()) = time(|| raster.render(&cam, &p, &mut frame, false));
                let (tp, r) = time(|| intake.push_frame(&p, &frame, &table));
                r?;
                for m in &mut mappers {
                    m.push_frame(&p, &frame, &table)?;
                }
                if !warm {
                    t_render.push(tr);
                    t_project.push(tp);
                    points += mappers[0].clouds().last().map_or(0, |(_, c)| c.len());
                }
            }
            for ((m, t), tb) in mappers.iter().zip(&mut t_maps).zip(&mut t_base) {
                let (tm, ()) = time(|| m.map_into(pose, &mut map));
                let (ts, ()) = simd::capped(simd::Level::Baseline, || {
                    time(|| m.map_into(pose, &mut map))
                });
                if !warm {
                    t.push(tm);
                    tb.push(ts);
                }
            }
        }
        let frames = t_project.len().max(1) as f64;
        let fps = |t: Vec<Vec<f64>>| -> Vec<(usize, f64)> {
            cells
                .iter()
                .zip(t)
                .map(|(&c, t)| (c, 1.0 / median(t)))
                .collect()
        };
        rows.push(BenchRow {
            height: h,
            width: w,
            render_fps: 1.0 / median(t_render),
            project_fps: 1.0 / median(t_project),
            points_per_frame: points as f64 / frames,
            history,
            map_fps: fps(t_maps),
            map_fps_baseline: fps(t_base),
        });
    }
    Ok(rows)
}

/// Which compiled version of the mapping loops this CPU runs ("AVX-512", "AVX2" or
/// "baseline"; the table's SSE2 column always runs the baseline).
pub fn compiled_for() -> &'static str {
    match simd::supported() {
        simd::Level::Avx512 => "AVX-512",
        simd::Level::Avx2 => "AVX2",
        simd::Level::Baseline => "baseline",
    }
}

/// The rows as a markdown table.
pub fn table(rows: &[BenchRow]) -> String {
    let history = rows.first().map_or(0, |r| r.history);
    let cells: Vec<usize> = rows
        .first()
        .map(|r| r.map_fps.iter().map(|(c, _)| *c).collect())
        .unwrap_or_default();
    let mut s = String::from("| size (h×w) | render fps | project fps | points/frame |");
    for c in &cells {
        s += &format!(" {history}-frame map {c}² fps |");
    }
    for c in &cells {
        s += &format!(" mapping/render per step ({c}²) |");
    }
    for c in &cells {
        s += &format!(" {c}² map fps, SSE2 code |");
    }
    s += "\n|---|---|---|---|";
    for _ in 0..3 * cells.len() {
        s += "---|";
    }
    s += "\n";
    for r in rows {
        s += &format!(
            "| {}×{} | {:.0} | {:.0} | {:.0} |",
            r.height, r.width, r.render_fps, r.project_fps, r.points_per_frame
        );
        for (_, fps) in &r.map_fps {
            s += &format!(" {fps:.0} |");
        }
        for c in &cells {
            let ratio = r.mapping_over_render(*c).unwrap_or(f64::NAN);
            s += &format!(" {ratio:.2} |");
        }
        for (_, fps) in &r.map_fps_baseline {
            s += &format!(" {fps:.0} |");
        }
        s += "\n";
    }
    s
}
