//! The completion-guided frontier agents' options, shared by `actor eval` and
//! `actor episode-view`: where completions come from (the committed networks in-process, or a
//! running completion server) and the scoring parameters ([`GuideConfig`]).

use crate::agents::frontier::guide::{Guidance, Guide, GuideConfig};
use crate::agents::frontier::{FrontierAgent, FrontierConfig};
use sscnav_common::completion::{Completer, CompletionConfig, CompletionNets};
use sscnav_common::ipc::RunPrefix;
use sscnav_common::mapping::MapConfig;
use sscnav_common::nets::ConvBackend;
use sscnav_common::nets::unet::Preset;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// Options of the guided agents (`frontier-completion`, `frontier-confidence`,
/// `frontier-binary`).
#[derive(Debug, Clone, clap::Args)]
pub struct GuideArgs {
    /// Guided agents: completion + confidence weights run in-process (default preset).
    #[arg(long, default_value = "weights/completion-default.safetensors")]
    pub completion: PathBuf,
    /// Guided agents: ask the completion server serving this run name (`completion-server
    /// serve --run NAME`, default preset) under --prefix instead.
    #[arg(long, requires = "prefix")]
    pub served_by: Option<String>,
    /// The iceoryx2 prefix of the completion server (with --served-by).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Guide: belief of a cell nothing is known about.
    #[arg(long, default_value_t = GuideConfig::default().prior)]
    pub guide_prior: f32,
    /// Guide: half side (m) of the square around a frontier whose belief counts for it.
    #[arg(long, default_value_t = GuideConfig::default().radius_m)]
    pub guide_radius: f32,
    /// Guide: metres of walk one m² of expected target area is worth.
    #[arg(long, default_value_t = GuideConfig::default().weight)]
    pub guide_weight: f32,
    /// Guide: score margin (m) for giving up the committed frontier.
    #[arg(long, default_value_t = GuideConfig::default().switch_m)]
    pub guide_switch: f32,
    /// Guide: belief at which the agent heads for a predicted target cell.
    #[arg(long, default_value_t = GuideConfig::default().go_belief)]
    pub guide_go: f32,
    /// Guide: steps between completions.
    #[arg(long, default_value_t = GuideConfig::default().every)]
    pub guide_every: u32,
}

impl GuideArgs {
    /// The guidance an agent name asks for, `None` for the other agents.
    pub fn guidance(agent: &str) -> Option<Guidance> {
        [Guidance::Completion, Guidance::Confidence, Guidance::Binary]
            .into_iter()
            .find(|g| g.agent_name() == agent)
    }

    /// The scoring parameters.
    pub fn config(&self) -> GuideConfig {
        GuideConfig {
            prior: self.guide_prior,
            radius_m: self.guide_radius,
            weight: self.guide_weight,
            switch_m: self.guide_switch,
            go_belief: self.guide_go,
            every: self.guide_every,
        }
    }

    /// What decides a guided agent's results besides the episodes and the run seed: the
    /// parameters and the completion weights' (or the serving run file's) contents.
    pub fn identity(&self, kind: Guidance) -> anyhow::Result<String> {
        let c = self.config();
        let mut s = format!(
            "{} prior={} radius={} weight={} switch={} go={} every={}",
            kind.agent_name(),
            c.prior,
            c.radius_m,
            c.weight,
            c.switch_m,
            c.go_belief,
            c.every
        );
        if kind.needs_completion() {
            match &self.served_by {
                // What the server loaded is the server's business: the run name stands for it.
                Some(run) => s.push_str(&format!(" served-by={run}")),
                None => {
                    let path = &self.completion;
                    let bytes = std::fs::read(path).map_err(|e| {
                        anyhow::anyhow!("completion weights {}: {e}", path.display())
                    })?;
                    s.push_str(&format!(" nets={}", crate::eval::fingerprint(&bytes)));
                }
            }
        }
        Ok(s)
    }

    /// A guided agent of this kind.
    pub fn agent(&self, kind: Guidance) -> anyhow::Result<FrontierAgent> {
        let map_cfg = MapConfig::default_preset();
        let completer: Option<Box<dyn Completer>> = if !kind.needs_completion() {
            None
        } else if let Some(run) = &self.served_by {
            let prefix = RunPrefix::new(self.prefix.as_deref().unwrap_or_default())?;
            Some(crate::agents::dqn::served_completer_of(
                &prefix,
                run,
                map_cfg.cells,
                Duration::from_secs(30),
                Arc::new(AtomicBool::new(false)),
            )?)
        } else {
            let cfg = CompletionConfig {
                preset: Preset::Default,
                cells: map_cfg.cells,
                backend: ConvBackend::Fast,
            };
            let (nets, _) = CompletionNets::load(&cfg, &self.completion).map_err(|e| {
                anyhow::anyhow!("completion weights {}: {e}", self.completion.display())
            })?;
            Some(Box::new(nets))
        };
        if let Some(c) = &completer
            && c.cells() != map_cfg.cells
        {
            anyhow::bail!(
                "the completion serves maps of {} cells; the guided agents use the default preset's {}",
                c.cells(),
                map_cfg.cells
            );
        }
        let guide = Guide::new(kind, self.config(), map_cfg, completer)?;
        Ok(FrontierAgent::guided(FrontierConfig::default(), guide))
    }
}
