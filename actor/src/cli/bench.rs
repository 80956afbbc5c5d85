//! `actor bench …`: performance measurements, one subcommand per subsystem, each printing a
//! markdown table. Single thread unless a bench says otherwise; use a release build.

use super::view::HouseChoice;
use anyhow::Context;
use clap::Subcommand;
use sscnav_common::geom::Pose;
use sscnav_common::mapping;
use sscnav_common::render::{Camera, Frame, Rasterizer, RayCaster, test_scene};
use std::time::Instant;

/// Arguments of `actor bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// `actor bench` subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// First-person rendering: rasterizer (depth+semantic, and with colour) vs the reference
    /// ray caster, frames per second (median per-frame time over the poses).
    Render(RenderArgs),
    /// Top-down mapping: frames taken in (projected into point clouds and indexed) per second
    /// and 5-frame maps made per second, beside the rasterizer's frames per second on the same
    /// poses; mapping/render per step; the map rate with the SSE2-only code.
    Map(MapArgs),
    /// Environment steps per second (render + motion + reward) with random spatial actions,
    /// next to the rasterizer alone on the same poses.
    Env(super::bench_world::EnvArgs),
    /// Per-house set-up: house generation, navigability grid, geodesic distance fields.
    Nav(super::bench_world::NavArgs),
    /// One actor step with the full state pipeline (env, stop checker, map, completion,
    /// state, Q forward) and one learner double-DQN update.
    Run(super::bench_run::RunArgs),
    /// What each exploration agent costs per step (frontier and the completion-guided
    /// agents) on the same episodes, with their success and SPL.
    Agents(super::bench_agents::AgentsArgs),
}

/// Arguments of `actor bench map`.
#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// The house.
    #[command(flatten)]
    pub house: HouseChoice,
    /// Number of random poses (each the end of a 5-step trajectory).
    #[arg(long, default_value_t = 48)]
    pub poses: usize,
    /// Seed of the poses.
    #[arg(long, default_value_t = 0)]
    pub pose_seed: u64,
    /// Frame sizes as HEIGHTxWIDTH, comma separated.
    #[arg(long, default_value = "120x160", value_delimiter = ',')]
    pub sizes: Vec<String>,
    /// Map sizes (cells per side), comma separated.
    #[arg(long, default_value = "64,128", value_delimiter = ',')]
    pub cells: Vec<usize>,
    /// Frames aggregated per map.
    #[arg(long, default_value_t = 5)]
    pub history: usize,
}

/// Arguments of `actor bench render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// The house.
    #[command(flatten)]
    pub house: HouseChoice,
    /// Number of random poses (free spots in the rooms, random headings).
    #[arg(long, default_value_t = 48)]
    pub poses: usize,
    /// Seed of the poses.
    #[arg(long, default_value_t = 0)]
    pub pose_seed: u64,
    /// Image sizes as HEIGHTxWIDTH, comma separated.
    #[arg(long, default_value = "128x128,120x160,480x640", value_delimiter = ',')]
    pub sizes: Vec<String>,
    /// Skip the ray caster (it is slow at large sizes).
    #[arg(long)]
    pub no_raycast: bool,
}

/// Run `actor bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        BenchCommand::Render(a) => render(a),
        BenchCommand::Map(a) => map(a),
        BenchCommand::Env(a) => super::bench_world::env(a),
        BenchCommand::Nav(a) => super::bench_world::nav(a),
        BenchCommand::Run(a) => super::bench_run::run(a),
        BenchCommand::Agents(a) => super::bench_agents::agents(a),
    }
}

fn parse_size(s: &str) -> anyhow::Result<(usize, usize)> {
    let (h, w) = s
        .trim()
        .split_once('x')
        .with_context(|| format!("size `{s}` is not HEIGHTxWIDTH"))?;
    let h: usize = h
        .parse()
        .with_context(|| format!("bad height in size `{s}`"))?;
    let w: usize = w
        .parse()
        .with_context(|| format!("bad width in size `{s}`"))?;
    if h == 0 || w == 0 {
        anyhow::bail!("size `{s}` must be positive");
    }
    Ok((h, w))
}

/// Median seconds per frame of `f` over the poses (after one untimed warm-up frame per pose
/// set).
fn median_time(poses: &[Pose], mut f: impl FnMut(&Pose)) -> f64 {
    f(&poses[0]);
    let t: Vec<f64> = poses
        .iter()
        .map(|p| {
            let start = Instant::now();
            f(p);
            start.elapsed().as_secs_f64()
        })
        .collect();
    median(t)
}

/// Median of a non-empty sample.
fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    let n = t.len();
    if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    }
}

fn render(args: RenderArgs) -> anyhow::Result<()> {
    let sizes: Vec<(usize, usize)> = args
        .sizes
        .iter()
        .map(|s| parse_size(s))
        .collect::<Result<_, _>>()?;
    let (house, desc) = args.house.load()?;
    let poses = test_scene::random_poses(&house, args.poses, 0.25, args.pose_seed);
    if poses.is_empty() {
        anyhow::bail!("no free pose found in {desc}");
    }
    let t0 = Instant::now();
    let raster = Rasterizer::new(&house);
    let t_raster = t0.elapsed();
    let t0 = Instant::now();
    let caster = RayCaster::new(&house);
    let t_caster = t0.elapsed();
    println!(
        "{desc}: {} boxes, {} poses, 1 thread; set-up: rasterizer {:.1} ms, ray caster {:.1} ms\n",
        raster.box_count(),
        poses.len(),
        t_raster.as_secs_f64() * 1e3,
        t_caster.as_secs_f64() * 1e3
    );
    println!(
        "| size (h×w) | raster depth+sem fps | raster +rgb fps | ray caster depth+sem fps | raster / ray caster | ids equal |"
    );
    println!("|---|---|---|---|---|---|");
    for (h, w) in sizes {
        let cam = Camera::habitat(w, h);
        let mut frame = Frame::new(&cam);
        let ds = median_time(&poses, |p| raster.render(&cam, p, &mut frame, false));
        let rgb = median_time(&poses, |p| raster.render(&cam, p, &mut frame, true));
        let (rc, agree) = if args.no_raycast {
            (None, None)
        } else {
            let rc = median_time(&poses, |p| caster.render(&cam, p, &mut frame, false));
            // Agreement of the two renderers over the poses (untimed).
            let mut other = Frame::new(&cam);
            let (mut same, mut total) = (0usize, 0usize);
            for p in &poses {
                raster.render(&cam, p, &mut frame, false);
                caster.render(&cam, p, &mut other, false);
                same += frame
                    .instance
                    .iter()
                    .zip(&other.instance)
                    .filter(|(a, b)| a == b)
                    .count();
                total += frame.len();
            }
            (Some(rc), Some(same as f64 / total as f64))
        };
        let fps = |t: f64| format!("{:.0}", 1.0 / t);
        println!(
            "| {h}×{w} | {} | {} | {} | {} | {} |",
            fps(ds),
            fps(rgb),
            rc.map_or("–".into(), fps),
            rc.map_or("–".into(), |rc| format!("{:.1}×", rc / ds)),
            agree.map_or("–".into(), |a| format!("{:.4} %", 100.0 * a)),
        );
    }
    Ok(())
}

fn map(args: MapArgs) -> anyhow::Result<()> {
    let sizes: Vec<(usize, usize)> = args
        .sizes
        .iter()
        .map(|s| parse_size(s))
        .collect::<Result<_, _>>()?;
    let (house, desc) = args.house.load()?;
    let poses = test_scene::random_poses(&house, args.poses, 0.25, args.pose_seed);
    if poses.is_empty() {
        anyhow::bail!("no free pose found in {desc}");
    }
    let rows = mapping::bench::run(&house, &poses, &sizes, &args.cells, args.history)?;
    println!(
        "{desc}: {} poses × {} frames, 1 thread, mapping code for {}; per operation the fastest of 3 repeats, median over operations\n",
        poses.len(),
        args.history,
        mapping::bench::compiled_for()
    );
    print!("{}", mapping::bench::table(&rows));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_as_height_by_width() {
        assert_eq!(parse_size("120x160").unwrap(), (120, 160));
        assert!(parse_size("120").is_err());
        assert!(parse_size("0x5").is_err());
        assert!(parse_size("ax5").is_err());
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
        let mut calls = 0;
        median_time(&[Pose::new(0.0, 0.0, 0.0); 3], |_| calls += 1);
        assert_eq!(calls, 4, "one warm-up frame, then one per pose");
    }
}
