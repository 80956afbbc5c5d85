//! `actor episode-view`: one episode with one agent, as pictures: the walked path on the
//! house top-down (`path.png`: start blue, end yellow, path red, as the paper's Fig. 5), an
//! animated GIF (`episode.gif`) of the first-person colour view beside the depth and semantic
//! views (with `--segmentation estimated` the network's labels beside the truth), the
//! egocentric 6 m × 6 m semantic map of the last 5 frames ([`EgoMapper`], the agent's labels) and the agent's own pictures (the frontier agent's
//! allocentric map; the DQN agent's observed map, completion, confidence and Q values), and
//! `result.json`. The frame is a row of [`Panel`]s.

use crate::agents::make_agent;
use crate::eval::runner::run_episode;
use crate::eval::semantics::SemanticsSpec;
use crate::eval::stop_rule::StopRule;
use anyhow::Context;
use nalgebra::Vector2;
use sscnav_common::mapping::{EgoMapper, MapConfig, PixelLabels};
use sscnav_common::render::Frame;
use sscnav_common::segmentation::IGNORE_LABEL;
use sscnav_common::task::{Action, Env, EnvConfig, EpisodeFile, TaskError};
use sscnav_common::viz::{
    self,
    gif::save_gif,
    panels::{Panel, compose_row},
};
use std::path::PathBuf;

/// Arguments of `actor episode-view`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Agent: random, frontier, oracle, or dqn (greedy; needs --weights and --run-file; its
    /// panels: observed map, completion, confidence, Q values).
    #[arg(long)]
    pub agent: String,
    /// Options of the completion-guided agents (frontier-completion, frontier-confidence,
    /// frontier-binary; their panels: target belief, observed map, completion, confidence,
    /// the goal's probability).
    #[command(flatten)]
    pub guide: super::guide_args::GuideArgs,
    /// dqn: Q weights (a learner checkpoint or a Q weights file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// dqn: the run file (preset, variant, completion weights).
    #[arg(long)]
    pub run_file: Option<PathBuf>,
    /// dqn: test-time ε (as `actor eval --epsilon`; 0: greedy).
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// Episode file (JSON).
    #[arg(long)]
    pub episodes: PathBuf,
    /// Index of the episode in the file.
    #[arg(long, conflicts_with = "episode_id")]
    pub index: Option<usize>,
    /// Id of the episode.
    #[arg(long)]
    pub episode_id: Option<String>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera width.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Camera height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Step limit.
    #[arg(long, default_value_t = sscnav_common::task::MAX_STEPS)]
    pub max_steps: u32,
    /// Top-down pixels per metre.
    #[arg(long, default_value_t = 40.0)]
    pub px_per_m: f32,
    /// One GIF frame every N steps.
    #[arg(long, default_value_t = 1)]
    pub every: u32,
    /// GIF frame delay, milliseconds.
    #[arg(long, default_value_t = 120)]
    pub delay_ms: u32,
    /// Also write every GIF frame as `frames/NNNN.png`.
    #[arg(long)]
    pub frames_png: bool,
    /// Height of the GIF's panels, pixels.
    #[arg(long, default_value_t = 240)]
    pub panel_height: u32,
    /// Per-pixel semantics of the agent, its map and the stop checker: gt, or estimated (the
    /// network of --segmentation-weights; adds a "segmentation" panel of its labels).
    #[arg(long, default_value = "gt")]
    pub segmentation: sscnav_common::segmentation::Segmentation,
    /// The segmentation network for `estimated`.
    #[arg(long, default_value = super::eval::DEFAULT_SEGMENTATION_WEIGHTS)]
    pub segmentation_weights: PathBuf,
}

fn action_text(a: Option<Action>) -> String {
    match a {
        Some(Action::MoveToward { x, z }) => format!("move toward ({x:.2}, {z:.2})"),
        Some(Action::Sparse(k)) => format!("sparse {k}"),
        Some(Action::Stop) => "stop".to_string(),
        None => "end".to_string(),
    }
}

/// Run `actor episode-view`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let viewed = view(&args);
    args.guide.clean_up_served();
    viewed
}

/// Refuse options the agent would ignore, before any house is built.
fn check_args(args: &Args) -> anyhow::Result<()> {
    super::eval::check_agent_options(
        &args.agent,
        &args.guide,
        &[
            ("--epsilon", args.epsilon != 0.0),
            ("--weights", args.weights.is_some()),
            ("--run-file", args.run_file.is_some()),
        ],
    )
}

fn view(args: &Args) -> anyhow::Result<()> {
    check_args(args)?;
    let mut agent: Box<dyn crate::agents::Agent> = if let Some(kind) =
        super::guide_args::GuideArgs::guidance(&args.agent)
    {
        Box::new(args.guide.agent(kind)?)
    } else if args.agent == "dqn" {
        let (Some(run_file), Some(weights)) = (args.run_file.clone(), args.weights.clone()) else {
            anyhow::bail!("--agent dqn needs --weights FILE and --run-file FILE");
        };
        let spec = crate::agents::dqn::DqnSpec {
            run_file: sscnav_common::runfile::RunFile::load(&run_file)?,
            run_file_path: run_file,
            weights,
        };
        Box::new(spec.evaluation_agent(args.epsilon)?)
    } else {
        make_agent(&args.agent)?
    };
    let file = EpisodeFile::load(&args.episodes)?;
    let name = args.episodes.display().to_string();
    let (index, episode) = match (&args.index, &args.episode_id) {
        (Some(i), _) => (
            *i,
            file.episodes.get(*i).cloned().with_context(|| {
                format!("{name}: no episode #{i} ({} episodes)", file.episodes.len())
            })?,
        ),
        (None, Some(id)) => file
            .episodes
            .iter()
            .enumerate()
            .find(|(_, e)| &e.episode_id == id)
            .map(|(i, e)| (i, e.clone()))
            .with_context(|| format!("{name}: no episode with id '{id}'"))?,
        (None, None) => anyhow::bail!("give --index or --episode-id"),
    };
    let ctx = |e: TaskError| {
        anyhow::anyhow!(
            "episode file {name}: episode #{index} (id '{}'): {e}",
            episode.episode_id
        )
    };
    episode.category().map_err(ctx)?;
    let seed = episode.house_id().ok_or_else(|| {
        ctx(TaskError::UnknownScene {
            episode_id: episode.episode_id.clone(),
            found: episode.scene_id.clone(),
        })
    })?;
    let mut cfg = EnvConfig::new(args.width, args.height);
    cfg.max_steps = args.max_steps;
    let spec = SemanticsSpec::new(args.segmentation, args.segmentation_weights.clone());
    let semantics = spec.load(&cfg.camera)?;
    let estimated = semantics.needs_rgb();
    let mut env = Env::for_house(seed, cfg);
    let mut stop = StopRule::with_semantics(&env, &semantics);
    let table = env.house().instance_categories();
    let mut positions: Vec<Vector2<f32>> = Vec::new();
    let mut frames = Vec::new();
    let mut render_err: Option<anyhow::Error> = None;
    let mut ego = EgoMapper::new(MapConfig::default_preset(), &env.config().camera)?;
    let every = args.every.max(1);
    let result = run_episode(
        &mut env,
        &mut stop,
        agent.as_mut(),
        &episode,
        args.seed,
        &mut |rec, agent| {
            positions.push(rec.obs.pose.xz());
            let last = rec.action.is_none();
            let labels = PixelLabels::Categories(rec.labels);
            if let Err(e) = ego.push(&rec.obs.pose, &rec.obs.depth, labels) {
                render_err.get_or_insert(e.into());
            }
            if !(rec.obs.step % every == 0 || last) || render_err.is_some() {
                return;
            }
            let frame = Frame {
                width: rec.obs.width,
                height: rec.obs.height,
                depth: rec.obs.depth.clone(),
                instance: rec.obs.semantic.clone(),
                rgb: rec.obs.rgb.clone(),
            };
            let pics = (|| -> anyhow::Result<Vec<Panel>> {
                let mut p = vec![
                    Panel::new("rgb", viz::frame_rgb(&frame)?),
                    Panel::new("depth", viz::depth_image(&frame, 5.0)?),
                    Panel::new("semantic", viz::semantic_image(&frame, &table)?),
                ];
                if estimated {
                    let channels: Vec<u8> = rec
                        .labels
                        .iter()
                        .map(|c| c.map_or(IGNORE_LABEL, |c| c as u8))
                        .collect();
                    let img = viz::channel_image(frame.width, frame.height, &channels)?;
                    p.push(Panel::new("segmentation", img));
                }
                p.push(Panel::new("ego map", ego.map(&rec.obs.pose).to_image(4)));
                for (title, img) in agent.debug_images() {
                    p.push(Panel::new(title, img));
                }
                Ok(p)
            })();
            match pics {
                Ok(panels) => {
                    let mut caption = vec![format!(
                        "{} - {} - step {} - {}",
                        agent.name(),
                        episode.object_category,
                        rec.obs.step,
                        action_text(rec.action)
                    )];
                    caption.push(format!(
                        "stop checker: {} px (threshold {:.0}){}",
                        rec.verdict.pixels,
                        rec.verdict.threshold,
                        rec.info.map_or(String::new(), |i| format!(
                            ", to goal {:.2} m, walked {:.2} m{}",
                            i.distance_to_goal,
                            i.path_length,
                            if last {
                                if i.success { ", SUCCESS" } else { ", failure" }
                            } else {
                                ""
                            }
                        ))
                    ));
                    frames.push(compose_row(&panels, args.panel_height, &caption));
                }
                Err(e) => render_err = Some(e),
            }
        },
    )
    .map_err(ctx)?;
    if let Some(e) = agent.take_error() {
        return Err(e.context(format!(
            "agent {} in episode '{}'",
            args.agent, episode.episode_id
        )));
    }
    if let Some(e) = render_err {
        return Err(e);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut td = viz::topdown(env.house(), args.px_per_m);
    td.draw_path(&positions);
    viz::save_png(&td.image, &args.out.join("path.png"))?;
    save_gif(&frames, args.delay_ms, &args.out.join("episode.gif"))?;
    if args.frames_png {
        let dir = args.out.join("frames");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for (k, f) in frames.iter().enumerate() {
            viz::save_png(f, &dir.join(format!("{k:04}.png")))?;
        }
    }
    std::fs::write(
        args.out.join("result.json"),
        serde_json::to_string_pretty(&result)? + "\n",
    )?;
    println!(
        "episode '{}' ({}, {}): success {}, SPL {:.3}, {} steps, {:?}; wrote path.png, episode.gif ({} frames), result.json to {}",
        result.episode_id,
        result.scene_id,
        result.category,
        result.success,
        result.spl,
        result.steps,
        result.stop_reason,
        frames.len(),
        args.out.display()
    );
    Ok(())
}
