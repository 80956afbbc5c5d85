//! Where the agent's per-pixel semantics come from, for its percept (and so its map) and for
//! the stop checker alike: `gt`, the house's instance → category table (the paper's G+), or
//! `estimated`, the segmentation network on each RGB-D frame (the paper's main rows).

use sscnav_common::render::Camera;
use sscnav_common::segmentation::{NetLabeler, SegWeights, Segmentation};
use std::path::PathBuf;

/// What decides the semantics of a run: the kind and, for `estimated`, the network's file.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SemanticsSpec {
    /// `gt` or `estimated`.
    pub kind: Segmentation,
    /// The segmentation network (`estimated` only).
    pub weights: Option<PathBuf>,
}

impl SemanticsSpec {
    /// Ground truth.
    pub fn gt() -> SemanticsSpec {
        SemanticsSpec::default()
    }

    /// A spec from a kind and a weights file (used only by `estimated`).
    pub fn new(kind: Segmentation, weights: PathBuf) -> SemanticsSpec {
        SemanticsSpec {
            kind,
            weights: (kind == Segmentation::Estimated).then_some(weights),
        }
    }

    /// Whether the frames need colour (the network reads it).
    pub fn needs_rgb(&self) -> bool {
        self.kind == Segmentation::Estimated
    }

    /// What the results depend on beyond the kind: empty for `gt` (so G+ records stay as they
    /// were), `segmentation=estimated:<fingerprint of the weights>` otherwise.
    pub fn identity(&self) -> anyhow::Result<String> {
        Ok(match self.kind {
            Segmentation::Gt => String::new(),
            Segmentation::Estimated => {
                let w = SegWeights::of(self.weights_path()?)?;
                format!("segmentation=estimated:{}", w.fingerprint)
            }
        })
    }

    fn weights_path(&self) -> anyhow::Result<&std::path::Path> {
        self.weights
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("segmentation 'estimated' needs the network's weights"))
    }

    /// The semantics for frames of `camera` (loads the network once; cloning the result
    /// shares its tensors).
    pub fn load(&self, camera: &Camera) -> anyhow::Result<Semantics> {
        Ok(match self.kind {
            Segmentation::Gt => Semantics::GroundTruth,
            Segmentation::Estimated => {
                let path = self.weights_path()?;
                let w = SegWeights::of(path)?;
                Semantics::Estimated(Box::new(w.load(camera)?))
            }
        })
    }
}

/// Loaded semantics (see [`SemanticsSpec::load`]).
#[derive(Debug, Clone)]
pub enum Semantics {
    /// The house's instance → category table.
    GroundTruth,
    /// The segmentation network.
    Estimated(Box<NetLabeler>),
}

impl Semantics {
    /// Whether the frames need colour.
    pub fn needs_rgb(&self) -> bool {
        matches!(self, Semantics::Estimated(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::make_agent;
    use crate::eval::runner::run_episode;
    use crate::eval::stop_rule::StopRule;
    use crate::eval::{EvalConfig, evaluate};
    use sscnav_common::render::Rasterizer;
    use sscnav_common::segmentation::{SegConfig, SegNet};
    use sscnav_common::stop::StopChecker;
    use sscnav_common::task::{Env, EnvConfig, EpisodeFile};

    const TEST_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/episodes/test.json");

    /// An untrained network for `w × h` frames saved in a fresh directory (removed on drop).
    struct SavedNet(PathBuf);

    impl SavedNet {
        fn new(name: &str, w: usize, h: usize) -> SavedNet {
            let dir = std::env::temp_dir()
                .join(format!("sscnav-semantics-{name}-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let (net, vm) =
                SegNet::init_seeded(&SegConfig::new(w, h, Default::default()), 5).unwrap();
            net.save(&vm, &dir.join("seg.safetensors"), &Default::default())
                .unwrap();
            SavedNet(dir)
        }
        fn path(&self) -> PathBuf {
            self.0.join("seg.safetensors")
        }
    }

    impl Drop for SavedNet {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// With estimated semantics the agent's labels are the network's prediction of its own
    /// frame, and every verdict is the full checker's with the network labelling all 4 views
    /// (pruning and the reuse of the agent's frame change no decision).
    #[test]
    fn the_network_labels_the_percept_and_the_checker() {
        let saved = SavedNet::new("runner", 80, 60);
        let file = EpisodeFile::load(std::path::Path::new(TEST_FILE)).unwrap();
        let ep = &file.episodes[0];
        let mut cfg = EnvConfig::new(80, 60);
        cfg.max_steps = 40;
        cfg.render_rgb = true;
        let semantics = SemanticsSpec::new(Segmentation::Estimated, saved.path())
            .load(&cfg.camera)
            .unwrap();
        let Semantics::Estimated(net) = &semantics else {
            panic!("not the network");
        };
        let mut env = Env::for_house(ep.house_id().unwrap(), cfg.clone());
        let mut stop = StopRule::with_semantics(&env, &semantics);
        let raster = Rasterizer::new(env.house());
        let table = env.house().instance_categories();
        let mut full = StopChecker::new(&cfg.camera);
        let target = ep.category().unwrap();
        let mut agent = make_agent("random").unwrap();
        let (mut steps, mut differ) = (0usize, 0usize);
        let mut expected = Vec::new();
        run_episode(&mut env, &mut stop, agent.as_mut(), ep, 0, &mut |rec, _| {
            net.categories(rec.obs, &mut expected).unwrap();
            assert_eq!(rec.labels, expected.as_slice(), "step {}", rec.obs.step);
            let truth = rec
                .obs
                .semantic
                .iter()
                .map(|&i| table.get(i as usize).copied().flatten());
            differ += truth.zip(rec.labels).filter(|(t, l)| t != *l).count();
            if rec.action.is_some() {
                let d = full
                    .check(&raster, &rec.obs.pose, target, &mut (**net).clone())
                    .unwrap();
                assert_eq!(rec.verdict.stop, d.stop, "step {}", rec.obs.step);
                steps += 1;
            }
        })
        .unwrap();
        assert!(
            steps > 10 && differ > 0,
            "{steps} steps, {differ} labels off the truth"
        );
    }

    /// An evaluation records its semantics: a ground-truth run cannot resume in the output
    /// of an estimated one, and `estimated` without a weights file is refused naming it.
    #[test]
    fn evaluations_record_their_semantics() {
        let saved = SavedNet::new("eval", 80, 60);
        let out = saved.0.join("eval");
        let mut cfg = EvalConfig {
            agent: "random".into(),
            episodes: PathBuf::from(TEST_FILE),
            out: out.clone(),
            limit: Some(1),
            seed: 0,
            width: 80,
            height: 60,
            max_steps: 20,
            jobs: 1,
            progress: false,
            identity: String::new(),
            semantics: SemanticsSpec::new(Segmentation::Estimated, saved.path()),
        };
        assert_eq!(evaluate(&cfg).unwrap().results.len(), 1);
        cfg.semantics = SemanticsSpec::gt();
        let err = evaluate(&cfg).unwrap_err().to_string();
        assert!(
            err.contains("identity") && err.contains("segmentation=estimated"),
            "{err}"
        );
        cfg.out = saved.0.join("eval-missing");
        cfg.semantics =
            SemanticsSpec::new(Segmentation::Estimated, saved.0.join("none.safetensors"));
        let err = evaluate(&cfg).unwrap_err().to_string();
        assert!(err.contains("none.safetensors"), "{err}");
    }
}
