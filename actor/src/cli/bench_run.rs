//! `actor bench run`: the budget of one actor step with the full state pipeline (env step,
//! stop checker, egocentric map, completion + confidence in-process, state, Q forward) and of
//! one learner update, for a preset, one process, the thread count of `--threads`.
//!
//! Networks carry fresh (seeded) weights: their cost does not depend on the values. Actions
//! are the Q network's arg-max, as a greedy actor's. Every network stage runs twice per step,
//! on the exact sparse input layers (what actors and the learner run) and on the dense
//! reference (the expanded input through the ordinary convolution, same weights), so the
//! table shows both side by side from one process; the learner updates alternate the same way.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::completion::{Completer, CompletionConfig, CompletionNets};
use sscnav_common::dqn::qnet::{QConfig, QNet, argmax};
use sscnav_common::dqn::replay::{SLOT_OVERHEAD_BYTES, Sampled};
use sscnav_common::dqn::state::{CompactState, TOP_K, needs_completion, state_len};
use sscnav_common::dqn::train::{DqnConfig, DqnTrainer};
use sscnav_common::mapping::{EgoMapper, MapConfig, PixelLabels};
use sscnav_common::nets::{ConvBackend, InputPath, Preset};
use sscnav_common::runfile::Variant;
use sscnav_common::task::{Env, EnvConfig, EpisodeFile};
use sscnav_common::threads::Clock;

use crate::eval::semantics::SemanticsSpec;
use crate::eval::stop_rule::StopRule;

/// Arguments of `actor bench run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Episodes to step (houses and starts).
    #[arg(long, default_value = "data/episodes/test.json")]
    pub episodes: PathBuf,
    /// Episodes of the file to use.
    #[arg(long, default_value_t = 3)]
    pub count: usize,
    /// Steps per episode at most.
    #[arg(long, default_value_t = 40)]
    pub steps: usize,
    /// Preset (default: 64² maps, or paper: 128²).
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// Variant (sscnav, cf, f, bc, sa).
    #[arg(long, default_value = "sscnav")]
    pub variant: String,
    /// Camera width.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Camera height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Learner updates to time (0: none, the actor step alone).
    #[arg(long, default_value_t = 6)]
    pub updates: usize,
    /// Learner batch size.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// What the confidence network reads: top4 (the shipped default weights) or softmax (the
    /// paper's input, `weights/completion-default-softmax.safetensors`).
    #[arg(long, default_value = "top4")]
    pub confidence_input: sscnav_common::completion::ConfidenceInput,
    /// Replay capacity to size the memory line with.
    #[arg(long, default_value_t = 4000)]
    pub replay_capacity: usize,
    /// Also write the compact states of the steps into FILE (records of one goal byte and
    /// the state's bytes, as a transition carries them): real payloads for `launch
    /// bench-bridge`.
    #[arg(long)]
    pub save_states: Option<PathBuf>,
    /// Per-pixel semantics: gt, or estimated (the segmentation network of
    /// --segmentation-weights on the agent's frame and the stop checker's views; its time is
    /// the "segmentation" row and part of the stop checker's).
    #[arg(long, default_value = "gt")]
    pub segmentation: sscnav_common::segmentation::Segmentation,
    /// The segmentation network for `estimated`.
    #[arg(long, default_value = super::eval::DEFAULT_SEGMENTATION_WEIGHTS)]
    pub segmentation_weights: PathBuf,
    /// What the stages are timed with: `wall` (elapsed time) or `cpu` (this thread's CPU
    /// time: with 1 compute thread every stage runs on it, and other processes on the cores
    /// do not inflate it; for a shared machine).
    #[arg(long, default_value = "wall")]
    pub clock: Clock,
    /// Time the fast path alone (the dense reference columns read "–"): for a profile of
    /// what actors and the learner run, without the reference's samples beside it.
    #[arg(long)]
    pub fast_only: bool,
}

/// A dense-reference cell, or "–" where the reference was not timed (`--fast-only`).
fn dense_cell(value: String, skipped: bool) -> String {
    if skipped { "–".into() } else { value }
}

fn parse_variant(s: &str) -> anyhow::Result<Variant> {
    Ok(match s {
        "sscnav" => Variant::Sscnav,
        "cf" => Variant::Cf,
        "f" => Variant::F,
        "bc" => Variant::Bc,
        "sa" => Variant::Sa,
        other => anyhow::bail!("unknown variant {other:?} (sscnav, cf, f, bc, sa)"),
    })
}

/// Run the benchmark and print its tables.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let variant = parse_variant(&args.variant)?;
    let (clock, origin) = (args.clock, Instant::now());
    let cells = match args.preset {
        Preset::Default => 64,
        Preset::Paper => 128,
    };
    let file = EpisodeFile::load(&args.episodes)
        .with_context(|| format!("bench run needs episodes from {}", args.episodes.display()))?;
    let episodes: Vec<_> = file.episodes.into_iter().take(args.count).collect();
    anyhow::ensure!(!episodes.is_empty(), "no episodes");
    let map = MapConfig {
        cells,
        ..MapConfig::default_preset()
    };
    let ccfg = CompletionConfig {
        preset: args.preset,
        cells,
        backend: ConvBackend::Fast,
    };
    let completer = if needs_completion(variant) {
        let mut c = CompletionNets::init(&ccfg)?.0;
        c.set_confidence_input(args.confidence_input);
        Some(c)
    } else {
        None
    };
    let mut completer_dense = completer.clone().filter(|_| !args.fast_only).map(|mut c| {
        c.set_input_path(InputPath::Dense);
        c
    });
    let mut completer = completer;
    let qcfg = QConfig {
        preset: args.preset,
        variant,
        cells,
        backend: ConvBackend::Fast,
    };
    let qnet = QNet::new(&qcfg, 0)?;
    let mut qnet_dense = QNet::new(&qcfg, 0)?;
    qnet_dense.set_input_path(InputPath::Dense);
    let actions = qcfg.actions();
    let mut env_cfg = EnvConfig::new(args.width, args.height);
    let semantics = SemanticsSpec::new(args.segmentation, args.segmentation_weights.clone())
        .load(&env_cfg.camera)?;
    env_cfg.render_rgb = semantics.needs_rgb();
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "1".into());
    // s per stage: env, segmentation, stop, map, completion, state + Q; fast and dense
    // reference.
    let mut t = [0f64; 6];
    let mut td = [0f64; 2];
    let mut steps = 0usize;
    let mut states: Vec<CompactState> = Vec::new();
    let mut labels = Vec::new();
    for ep in &episodes {
        let seed = ep
            .house_id()
            .with_context(|| format!("episode {}: not a generated house", ep.episode_id))?;
        let mut env = Env::for_house(seed, env_cfg.clone());
        let mut stop = StopRule::with_semantics(&env, &semantics);
        let goal = ep.category()?;
        let mut obs = env.reset(ep)?;
        let mut mapper = EgoMapper::new(map, &env.config().camera)?;
        let mut observed = sscnav_common::mapping::TopDownMap::unknown(cells);
        for _ in 0..args.steps {
            let c = clock.seconds(origin);
            stop.label(&obs, &mut labels)?;
            t[1] += clock.seconds(origin) - c;
            let c = clock.seconds(origin);
            let verdict = stop.check_observed(&env, &obs, &labels, goal)?;
            t[2] += clock.seconds(origin) - c;
            if verdict.stop {
                break;
            }
            let c = clock.seconds(origin);
            mapper.push(&obs.pose, &obs.depth, PixelLabels::Categories(&labels))?;
            mapper.map_into(&obs.pose, &mut observed);
            t[3] += clock.seconds(origin) - c;
            let c = clock.seconds(origin);
            let completion = match completer.as_mut() {
                Some(cm) => {
                    let o = cm.complete_maps(&observed.labels, 1)?;
                    Some((o.probs, o.confidence))
                }
                None => None,
            };
            t[4] += clock.seconds(origin) - c;
            if let Some(cm) = completer_dense.as_mut() {
                let c = clock.seconds(origin);
                std::hint::black_box(cm.complete_maps(&observed.labels, 1)?);
                td[0] += clock.seconds(origin) - c;
            }
            let build = || {
                CompactState::build(
                    variant,
                    goal,
                    cells,
                    &observed.labels,
                    completion
                        .as_ref()
                        .map(|(p, c)| (p.as_slice(), c.as_slice())),
                )
            };
            let c = clock.seconds(origin);
            let state = build()?;
            let q = qnet.q_of_state(&state)?;
            let action = actions.to_env_action(argmax(&q), &obs.pose, &map)?;
            t[5] += clock.seconds(origin) - c;
            if !args.fast_only {
                let c = clock.seconds(origin);
                let state_d = build()?;
                std::hint::black_box(argmax(&qnet_dense.q_of_state(&state_d)?));
                td[1] += clock.seconds(origin) - c;
            }
            states.push(state);
            let c = clock.seconds(origin);
            let r = env.step(action)?;
            t[0] += clock.seconds(origin) - c;
            steps += 1;
            if r.done {
                break;
            }
            obs = r.observation;
        }
    }
    anyhow::ensure!(
        steps > 0,
        "the stop checker ended every episode before a step"
    );
    if let Some(path) = &args.save_states {
        let mut out = Vec::with_capacity(states.len() * (1 + states[0].bytes().len()));
        for st in &states {
            out.push(st.goal());
            out.extend_from_slice(st.bytes());
        }
        sscnav_common::nets::checkpoint::write_atomic(path, &out)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("{} compact states in {}\n", states.len(), path.display());
    }
    let per = |x: f64| 1e3 * x / steps as f64;
    let total: f64 = t.iter().sum();
    let total_d = t[0] + t[1] + t[2] + t[3] + td[0] + td[1];
    println!(
        "# One actor step, {} {}², {}×{} camera, {} thread(s), {steps} steps over {} episodes, confidence input {}, {} semantics, {} time\n",
        sscnav_common::dqn::qnet::preset_name(args.preset),
        cells,
        args.width,
        args.height,
        threads,
        episodes.len(),
        args.confidence_input.name(),
        args.segmentation,
        clock.describe()
    );
    println!(
        "Network stages on the exact sparse input layers (fast) and on the dense reference (the \
         expanded input through the ordinary convolution, same weights), both in this process.\n"
    );
    println!("| stage | dense reference ms / step | fast ms / step | fast share | speed-up |");
    println!("|---|---:|---:|---:|---:|");
    let dense_of = [t[0], t[1], t[2], t[3], td[0], td[1]];
    for ((name, x), d) in [
        "env step (render, motion, reward)",
        "segmentation of the agent's frame",
        "stop checker",
        "egocentric map (5 frames)",
        "completion + confidence (batch 1)",
        "state + Q forward (batch 1)",
    ]
    .iter()
    .zip(t)
    .zip(dense_of)
    {
        let dense = args.fast_only && d != x;
        let speed = if x > 0.0 && d != x && !dense {
            format!("{:.1}×", d / x)
        } else {
            "–".into()
        };
        println!(
            "| {name} | {} | {:.1} | {:.0} % | {speed} |",
            dense_cell(format!("{:.1}", per(d)), dense),
            per(x),
            100.0 * x / total
        );
    }
    println!(
        "| **full step** | {} | **{:.1} ({:.1} steps/s)** | | {} |\n",
        dense_cell(
            format!(
                "**{:.1} ({:.1} steps/s)**",
                per(total_d),
                steps as f64 / total_d
            ),
            args.fast_only
        ),
        per(total),
        steps as f64 / total,
        dense_cell(format!("**{:.1}×**", total_d / total), args.fast_only)
    );

    if args.updates == 0 {
        return Ok(());
    }
    // Learner updates on the states just seen, the two paths alternating on the same batches.
    let dqn = DqnConfig {
        gamma: 0.99,
        learning_rate: 1e-4,
        target_update: 500,
    };
    let mut trainer = DqnTrainer::new(&qcfg, dqn, 0)?;
    let mut trainer_dense = DqnTrainer::new(&qcfg, dqn, 0)?;
    trainer_dense.set_input_path(InputPath::Dense);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = states.len();
    let (mut times, mut times_d) = (Vec::new(), Vec::new());
    for _ in 0..args.updates {
        let batch: Vec<Sampled<'_>> = (0..args.batch)
            .map(|_| {
                let i = rng.random_range(0..n);
                Sampled {
                    state: states[i].bytes(),
                    goal: states[i].goal(),
                    action: rng.random_range(0..actions.len()) as u32,
                    reward: -0.01,
                    next: (i + 1 < n).then(|| states[i + 1].bytes()),
                    steps: 1,
                }
            })
            .collect();
        let c = clock.seconds(origin);
        trainer.update(&batch)?;
        times.push(clock.seconds(origin) - c);
        if !args.fast_only {
            let c = clock.seconds(origin);
            trainer_dense.update(&batch)?;
            times_d.push(clock.seconds(origin) - c);
        }
    }
    // The first update warms caches and thread-local buffers: report the rest.
    let mean = |times: &[f64]| {
        let timed = if times.len() > 1 { &times[1..] } else { times };
        timed.iter().sum::<f64>() / timed.len() as f64
    };
    let (m, md) = (mean(&times), mean(&times_d));
    let off = args.fast_only;
    let bytes = state_len(cells, TOP_K);
    println!("| learner | dense reference | fast | speed-up |");
    println!("|---|---:|---:|---:|");
    println!(
        "| double-DQN update, batch {} (ms) | {} | {:.0} | {} |",
        args.batch,
        dense_cell(format!("{:.0}", 1e3 * md), off),
        1e3 * m,
        dense_cell(format!("{:.1}×", md / m), off)
    );
    println!(
        "| updates / s | {} | {:.2} | |",
        dense_cell(format!("{:.2}", 1.0 / md), off),
        1.0 / m
    );
    println!(
        "| sampled transitions / s (updates × batch) | {} | {:.0} | |",
        dense_cell(format!("{:.0}", args.batch as f64 / md), off),
        args.batch as f64 / m
    );
    println!(
        "| bytes per transition (wire: 72-byte header + state) | {} | {} | |",
        72 + bytes,
        72 + bytes
    );
    println!(
        "| replay memory at capacity {} (MB) | {:.0} | | |",
        args.replay_capacity,
        (args.replay_capacity * (bytes + SLOT_OVERHEAD_BYTES)) as f64 / 1e6
    );
    Ok(())
}
