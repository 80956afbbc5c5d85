//! `actor bench agents`: what each exploration agent costs per step, side by side on the same
//! episodes in one process (1 thread): the time inside the agent's `act` and the whole step
//! (render, stop checker, agent, motion), with success and SPL of the episodes timed.

use super::guide_args::GuideArgs;
use crate::agents::{Access, Agent, EpisodeStart, Percept, make_agent};
use crate::eval::runner::run_episode;
use crate::eval::stop_rule::StopRule;
use sscnav_common::task::{Action, Env, EnvConfig, EpisodeFile};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Arguments of `actor bench agents`.
#[derive(Debug, clap::Args)]
pub struct AgentsArgs {
    /// Episode file.
    #[arg(long, default_value = "data/episodes/val.json")]
    pub episodes: PathBuf,
    /// Episodes timed (the first N of the file).
    #[arg(long, default_value_t = 20)]
    pub count: usize,
    /// Agents, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "frontier,frontier-binary,frontier-completion,frontier-confidence"
    )]
    pub agents: Vec<String>,
    /// Camera width.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Camera height.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Step limit.
    #[arg(long, default_value_t = sscnav_common::task::MAX_STEPS)]
    pub max_steps: u32,
    /// Options of the guided agents.
    #[command(flatten)]
    pub guide: GuideArgs,
}

/// An agent whose `act` is timed.
struct Timed {
    inner: Box<dyn Agent>,
    spent: Duration,
    acts: u64,
}

impl Agent for Timed {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn access(&self) -> Access {
        self.inner.access()
    }
    fn reset(&mut self, start: &EpisodeStart) {
        self.inner.reset(start);
    }
    fn act(&mut self, percept: &Percept<'_>, env: Option<&mut Env>) -> Action {
        let t = Instant::now();
        let a = self.inner.act(percept, env);
        self.spent += t.elapsed();
        self.acts += 1;
        a
    }
    fn take_error(&mut self) -> Option<anyhow::Error> {
        self.inner.take_error()
    }
}

/// Run `actor bench agents`.
pub fn agents(args: AgentsArgs) -> anyhow::Result<()> {
    let file = EpisodeFile::load(&args.episodes)?;
    let episodes: Vec<_> = file.episodes.iter().take(args.count).collect();
    if episodes.is_empty() {
        anyhow::bail!("{}: no episodes", args.episodes.display());
    }
    let mut cfg = EnvConfig::new(args.width, args.height);
    cfg.max_steps = args.max_steps;
    cfg.render_rgb = false;
    println!(
        "{} episodes of {}, {}x{} camera, 1 thread\n",
        episodes.len(),
        args.episodes.display(),
        args.width,
        args.height
    );
    println!("| agent | steps | agent ms / step | step ms (all) | steps / s | success | SPL |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for name in &args.agents {
        let inner: Box<dyn Agent> = match GuideArgs::guidance(name) {
            Some(kind) => Box::new(args.guide.agent(kind)?),
            None => make_agent(name)?,
        };
        let mut agent = Timed {
            inner,
            spent: Duration::ZERO,
            acts: 0,
        };
        let (mut steps, mut wall, mut succ, mut spl) = (0u64, Duration::ZERO, 0usize, 0.0f64);
        for ep in &episodes {
            let id = ep
                .house_id()
                .ok_or_else(|| anyhow::anyhow!("episode '{}': bad scene id", ep.episode_id))?;
            let mut env = Env::for_house(id, cfg.clone());
            let mut stop = StopRule::new(&env);
            let t = Instant::now();
            let r = run_episode(&mut env, &mut stop, &mut agent, ep, 0, &mut |_, _| {})?;
            wall += t.elapsed();
            if let Some(e) = agent.take_error() {
                anyhow::bail!("{name}, episode '{}': {e:#}", ep.episode_id);
            }
            steps += u64::from(r.steps);
            succ += usize::from(r.success);
            spl += f64::from(r.spl);
        }
        let n = episodes.len() as f64;
        println!(
            "| {name} | {steps} | {:.2} | {:.2} | {:.0} | {:.3} | {:.3} |",
            agent.spent.as_secs_f64() * 1e3 / agent.acts.max(1) as f64,
            wall.as_secs_f64() * 1e3 / steps.max(1) as f64,
            steps as f64 / wall.as_secs_f64().max(1e-9),
            succ as f64 / n,
            spl / n
        );
    }
    println!(
        "\n(step ms (all) = wall time of the episodes / steps: rendering, stop checker, agent, motion; the house set-up is not timed)"
    );
    Ok(())
}
