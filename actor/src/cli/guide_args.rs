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

/// The completion + confidence weights the guided agents run in-process by default.
pub const DEFAULT_COMPLETION: &str = "weights/completion-default.safetensors";

/// Options of the guided agents (`frontier-completion`, `frontier-confidence`,
/// `frontier-binary`).
#[derive(Debug, Clone, clap::Args)]
pub struct GuideArgs {
    /// Guided agents: completion + confidence weights run in-process (default preset;
    /// default: weights/completion-default.safetensors).
    #[arg(long)]
    pub completion: Option<PathBuf>,
    /// Guided agents: ask the completion server serving this run name (`completion-server
    /// serve --run NAME`, default preset) under --prefix instead.
    #[arg(long, requires = "prefix")]
    pub served_by: Option<String>,
    /// The iceoryx2 prefix of the completion server (with --served-by).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Guide: belief of a cell nothing is known about.
    #[arg(long, value_parser = sscnav_common::values::unit_f32)]
    pub guide_prior: Option<f32>,
    /// Guide: half side (m) of the square around a frontier whose belief counts for it.
    #[arg(long, value_parser = sscnav_common::values::positive_f32)]
    pub guide_radius: Option<f32>,
    /// Guide: metres of walk one m² of expected target area is worth.
    #[arg(long, value_parser = sscnav_common::values::non_negative_f32)]
    pub guide_weight: Option<f32>,
    /// Guide: score margin (m) for giving up the committed frontier.
    #[arg(long, value_parser = sscnav_common::values::non_negative_f32)]
    pub guide_switch: Option<f32>,
    /// Guide: belief at which the agent heads for a predicted target cell.
    #[arg(long, value_parser = sscnav_common::values::unit_f32)]
    pub guide_go: Option<f32>,
    /// Guide: steps between completions.
    #[arg(long, value_parser = sscnav_common::values::positive_u32)]
    pub guide_every: Option<u32>,
}

impl GuideArgs {
    /// The guidance an agent name asks for, `None` for the other agents.
    pub fn guidance(agent: &str) -> Option<Guidance> {
        [Guidance::Completion, Guidance::Confidence, Guidance::Binary]
            .into_iter()
            .find(|g| g.agent_name() == agent)
    }

    /// The scoring parameters (each the option's, else [`GuideConfig::default`]'s).
    pub fn config(&self) -> GuideConfig {
        let d = GuideConfig::default();
        GuideConfig {
            prior: self.guide_prior.unwrap_or(d.prior),
            radius_m: self.guide_radius.unwrap_or(d.radius_m),
            weight: self.guide_weight.unwrap_or(d.weight),
            switch_m: self.guide_switch.unwrap_or(d.switch_m),
            go_belief: self.guide_go.unwrap_or(d.go_belief),
            every: self.guide_every.unwrap_or(d.every),
        }
    }

    /// The completion weights run in-process.
    pub fn completion_path(&self) -> PathBuf {
        self.completion
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_COMPLETION))
    }

    /// Refuse the options `agent` does not use (they would be ignored in silence): any of
    /// them for an agent that is not guided, the completion's for a guided one that needs
    /// none.
    pub fn check_used_by(&self, agent: &str) -> anyhow::Result<()> {
        let scoring = [
            ("--guide-prior", self.guide_prior.is_some()),
            ("--guide-radius", self.guide_radius.is_some()),
            ("--guide-weight", self.guide_weight.is_some()),
            ("--guide-switch", self.guide_switch.is_some()),
            ("--guide-go", self.guide_go.is_some()),
            ("--guide-every", self.guide_every.is_some()),
        ];
        let completion = [
            ("--completion", self.completion.is_some()),
            ("--served-by", self.served_by.is_some()),
            ("--prefix", self.prefix.is_some()),
        ];
        let unused: Vec<&str> = match Self::guidance(agent) {
            None => scoring.iter().chain(&completion).collect::<Vec<_>>(),
            Some(kind) if !kind.needs_completion() => completion.iter().collect(),
            Some(_) => Vec::new(),
        }
        .into_iter()
        .filter(|(_, given)| *given)
        .map(|(name, _)| *name)
        .collect();
        if let Some(first) = unused.first() {
            anyhow::bail!(
                "{} not used by --agent {agent} (the guide options are for frontier-completion, frontier-confidence, frontier-binary; --completion / --served-by for the first two): leave {} out",
                unused.join(", "),
                if unused.len() > 1 { "them" } else { *first }
            );
        }
        Ok(())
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
                    let path = &self.completion_path();
                    let bytes = std::fs::read(path).map_err(|e| {
                        anyhow::anyhow!("completion weights {}: {e}", path.display())
                    })?;
                    s.push_str(&format!(" nets={}", crate::eval::fingerprint(&bytes)));
                }
            }
        }
        Ok(s)
    }

    /// After a command that asked a served completion (`--served-by`): the shared-memory
    /// files of `--prefix` when no process of it is left (the server was never there, or has
    /// gone), so a failed evaluation leaves nothing in `/dev/shm`; a running server's files
    /// stay.
    pub fn clean_up_served(&self) {
        if self.served_by.is_none() {
            return;
        }
        let Ok(prefix) = RunPrefix::new(self.prefix.as_deref().unwrap_or_default()) else {
            return;
        };
        match sscnav_common::ipc::node::remove_run_files_if_unused(&prefix) {
            Ok(n) if n > 0 => tracing::debug!("removed {n} file(s) of prefix {}", prefix.as_str()),
            Ok(_) => {}
            Err(e) => tracing::warn!("cleaning up prefix {}: {e}", prefix.as_str()),
        }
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
            let path = self.completion_path();
            let (nets, _) = CompletionNets::load(&cfg, &path)
                .map_err(|e| anyhow::anyhow!("completion weights {}: {e}", path.display()))?;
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
