//! The Q network: the reference ResNet U-Net ([`ResUNet`]) on the 87-channel state
//! ([`super::state`]), a Q value per action.
//!
//! - Spatial variants: one output channel, read as `cells²` Q values (pixel `row · cells + col`).
//! - /SA: eight output channels averaged over the map, one Q value per sparse action (the
//!   paper replaces the output map by a set of 8 values; averaging keeps the same network and
//!   drops the spatial anchoring the ablation is about).
//!
//! Initialisation is deterministic from a seed (Kaiming-normal convolution weights, uniform
//! head bias, batch norm 1 / 0, as the layers' own initialisers but from a ChaCha8 stream), so
//! a fresh run is reproducible. Weights travel as a safetensors blob ([`QNet::to_blob`]) with
//! metadata `format = "sscnav-q-v2"`, `preset`, `variant`, `cells`, `updates`, and every reader
//! checks them.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::DqnError;
use super::state::{
    ActionSpace, CompactState, Q_IN_CHANNELS, SPARSE_ACTIONS, q_input_sparse, write_q_input,
};
use crate::nets::checkpoint::{self, Checkpoint, CheckpointError};
use crate::nets::{ConvBackend, InputPath, NetInput, NormMode, Preset, ResUNet, ResUNetConfig};
use crate::runfile::Variant;

/// `format` metadata of a Q-weights blob or file.
pub const Q_FORMAT: &str = "sscnav-q-v2";

/// Shape of a Q network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QConfig {
    /// Widths.
    pub preset: Preset,
    /// Variant (the /SA head differs).
    pub variant: Variant,
    /// Map cells per side (a multiple of 32).
    pub cells: usize,
    /// Kernels.
    pub backend: ConvBackend,
}

/// Lower-case name of a preset (as in run files and metadata).
pub fn preset_name(p: Preset) -> &'static str {
    match p {
        Preset::Default => "default",
        Preset::Paper => "paper",
    }
}

/// Lower-case name of a variant (as in run files and metadata).
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::Sscnav => "sscnav",
        Variant::Cf => "cf",
        Variant::F => "f",
        Variant::Bc => "bc",
        Variant::Sa => "sa",
    }
}

impl QConfig {
    /// The U-Net of this configuration.
    pub fn unet(&self) -> ResUNetConfig {
        let mut c = ResUNetConfig::q(self.preset, self.backend);
        if self.variant == Variant::Sa {
            c.out_channels = SPARSE_ACTIONS;
        }
        c
    }

    /// The action set.
    pub fn actions(&self) -> ActionSpace {
        ActionSpace::of(self.variant, self.cells)
    }

    /// Metadata every Q blob / checkpoint of this configuration carries.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("preset".to_string(), preset_name(self.preset).to_string()),
            (
                "variant".to_string(),
                variant_name(self.variant).to_string(),
            ),
            ("cells".to_string(), self.cells.to_string()),
        ])
    }

    /// Check a file's or message's metadata against this configuration (preset first, then
    /// variant, then map size).
    pub fn check_metadata(&self, ckpt: &Checkpoint, origin: &Path) -> Result<(), CheckpointError> {
        let meta = self.metadata();
        for k in ["preset", "variant", "cells"] {
            ckpt.expect_meta(origin, k, &meta[k])?;
        }
        Ok(())
    }
}

/// The Q network and its variables.
pub struct QNet {
    net: ResUNet,
    varmap: VarMap,
    cfg: QConfig,
    input_path: InputPath,
}

impl std::fmt::Debug for QNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QNet")
            .field("cfg", &self.cfg)
            .field("variables", &self.sorted_vars().len())
            .finish()
    }
}

/// `Normal(0, std)` from two uniforms (Box–Muller).
fn normal(rng: &mut ChaCha8Rng, std: f64) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * std) as f32
}

impl QNet {
    /// A fresh network, initialised deterministically from `seed`.
    pub fn new(cfg: &QConfig, seed: u64) -> Result<QNet, DqnError> {
        if cfg.cells == 0 || !cfg.cells.is_multiple_of(ResUNetConfig::SIZE_MULTIPLE) {
            return Err(DqnError::Config(format!(
                "Q network: cells must be a positive multiple of {}, got {}",
                ResUNetConfig::SIZE_MULTIPLE,
                cfg.cells
            )));
        }
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = ResUNet::new(&cfg.unet(), vb)?;
        let q = QNet {
            net,
            varmap,
            cfg: *cfg,
            input_path: InputPath::default(),
        };
        q.reinit(seed)?;
        Ok(q)
    }

    fn reinit(&self, seed: u64) -> Result<(), DqnError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x514e_4554_u64);
        for (name, var) in self.sorted_vars() {
            let dims = var.dims().to_vec();
            if dims.len() == 4 && name.ends_with(".weight") {
                let fan_in = dims[1] * dims[2] * dims[3];
                let std = (2.0 / fan_in as f64).sqrt();
                let n: usize = dims.iter().product();
                let v: Vec<f32> = (0..n).map(|_| normal(&mut rng, std)).collect();
                var.set(&Tensor::from_vec(v, dims.as_slice(), &Device::Cpu)?)?;
            } else if name == "head.bias" {
                let fan_in = self.net_head_fan_in();
                let b = 1.0 / (fan_in as f32).sqrt();
                let v: Vec<f32> = (0..dims[0]).map(|_| rng.random_range(-b..b)).collect();
                var.set(&Tensor::from_vec(v, dims.as_slice(), &Device::Cpu)?)?;
            }
        }
        Ok(())
    }

    fn net_head_fan_in(&self) -> usize {
        self.cfg.unet().widths[0]
    }

    /// Every variable, sorted by name.
    pub fn sorted_vars(&self) -> Vec<(String, Var)> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// Variables the optimiser trains (everything but batch-norm running statistics), sorted.
    pub fn trainable_vars(&self) -> Vec<(String, Var)> {
        self.sorted_vars()
            .into_iter()
            .filter(|(k, _)| !k.ends_with("running_mean") && !k.ends_with("running_var"))
            .collect()
    }

    /// The configuration.
    pub fn config(&self) -> &QConfig {
        &self.cfg
    }

    /// Which input path [`Self::net_input`] builds: the exact sparse layers (default) or the
    /// dense reference.
    pub fn set_input_path(&mut self, path: InputPath) {
        self.input_path = path;
    }

    /// The input path in use.
    pub fn input_path(&self) -> InputPath {
        self.input_path
    }

    /// The network input of a batch of compact states, on this network's input path:
    /// structured ([`q_input_sparse`]) or the dense expansion ([`Self::input`]).
    pub fn net_input(&self, states: &[(&[u8], u8)]) -> Result<NetInput, DqnError> {
        Ok(match self.input_path {
            InputPath::Sparse => NetInput::Structured {
                sparse: std::sync::Arc::new(q_input_sparse(states, self.cfg.cells)?),
                dense: None,
            },
            InputPath::Dense => NetInput::Dense(self.input(states)?),
        })
    }

    /// [`Self::q_values`] of any network input (the same function on either path).
    pub fn q_values_of(&self, x: &NetInput) -> Result<Tensor, DqnError> {
        let out = self.net.forward_input(x, NormMode::PerSample)?;
        self.head_values(out)
    }

    /// Q values (b, actions) of a batch of inputs (b, 87, cells, cells).
    ///
    /// Batch norm normalises **each sample by its own statistics** ([`NormMode::PerSample`]:
    /// what a batch of one gives in training mode, computed for the whole batch at once), so
    /// a state's Q values are the same whether the actor evaluates it alone, the learner in a
    /// training batch, or the target network: no train / inference mismatch (running
    /// statistics are never used; with them, Q values of inference drifted far from the
    /// trained ones).
    pub fn q_values(&self, x: &Tensor) -> Result<Tensor, DqnError> {
        let out = self.net.forward_mode(x, NormMode::PerSample)?;
        self.head_values(out)
    }

    fn head_values(&self, out: Tensor) -> Result<Tensor, DqnError> {
        let (b, c, h, w) = out.dims4()?;
        Ok(if self.cfg.variant == Variant::Sa {
            out.reshape((b, c, h * w))?.mean(2)?
        } else {
            out.reshape((b, h * w))?
        })
    }

    /// The network input of a batch of compact states (b, 87, cells, cells).
    pub fn input(&self, states: &[(&[u8], u8)]) -> Result<Tensor, DqnError> {
        let cells = self.cfg.cells;
        let per = Q_IN_CHANNELS * cells * cells;
        let mut x = vec![0f32; states.len() * per];
        for (i, (bytes, goal)) in states.iter().enumerate() {
            write_q_input(bytes, cells, *goal, &mut x[i * per..(i + 1) * per])?;
        }
        Ok(Tensor::from_vec(
            x,
            (states.len(), Q_IN_CHANNELS, cells, cells),
            &Device::Cpu,
        )?)
    }

    /// Q values of one state (inference, running statistics), as a vector.
    pub fn q_of_state(&self, state: &CompactState) -> Result<Vec<f32>, DqnError> {
        if state.cells() != self.cfg.cells {
            return Err(DqnError::State(format!(
                "state of {} cells for a Q network of {}",
                state.cells(),
                self.cfg.cells
            )));
        }
        let x = self.net_input(&[(state.bytes(), state.goal())])?;
        Ok(self.q_values_of(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// Every variable as name → tensor.
    pub fn tensors(&self) -> BTreeMap<String, Tensor> {
        checkpoint::varmap_tensors(&self.varmap)
    }

    /// Set every variable from `other` (the target-network copy).
    pub fn copy_from(&self, other: &QNet) -> Result<(), DqnError> {
        let src = other.tensors();
        for (name, var) in self.sorted_vars() {
            let t = src.get(&name).ok_or_else(|| {
                DqnError::Config(format!("copy_from: the source has no variable {name:?}"))
            })?;
            var.set(&t.copy()?)?;
        }
        Ok(())
    }

    /// Set every variable from `ckpt`'s tensors named `prefix + name` (exactly this network's
    /// variables, shapes checked).
    pub fn load_prefixed(
        &self,
        ckpt: &Checkpoint,
        prefix: &str,
        origin: &Path,
    ) -> Result<(), CheckpointError> {
        let stripped = Checkpoint {
            tensors: ckpt
                .tensors
                .iter()
                .filter_map(|(k, t)| k.strip_prefix(prefix).map(|s| (s.to_string(), t.clone())))
                .collect(),
            metadata: ckpt.metadata.clone(),
        };
        checkpoint::load_into(&self.varmap, &stripped, origin, "")
    }

    /// The weights as a safetensors blob (the broadcast payload and the `--weights` file
    /// format), with this configuration's metadata and the update counter.
    pub fn to_blob(&self, updates: u64) -> Result<Vec<u8>, DqnError> {
        let mut meta = self.cfg.metadata();
        meta.insert("format".into(), Q_FORMAT.into());
        meta.insert("updates".into(), updates.to_string());
        Ok(checkpoint::to_bytes(
            &self.tensors(),
            &meta,
            Path::new("Q weights blob"),
        )?)
    }

    /// Load a blob written by [`to_blob`](Self::to_blob), checking format and configuration;
    /// returns its update counter. `origin` names the blob in errors.
    pub fn load_blob(&self, bytes: &[u8], origin: &Path) -> Result<u64, CheckpointError> {
        let ckpt = checkpoint::from_bytes(bytes, origin)?;
        ckpt.expect_meta(origin, "format", Q_FORMAT)?;
        self.cfg.check_metadata(&ckpt, origin)?;
        self.load_prefixed(&ckpt, "", origin)?;
        Ok(updates_of(&ckpt))
    }

    /// Load Q weights from a file: a Q blob written to disk, or a learner checkpoint (its
    /// online network). Returns the update counter.
    pub fn load_file(&self, path: &Path) -> Result<u64, CheckpointError> {
        let ckpt = checkpoint::read(path)?;
        ckpt.expect_format(path, &[Q_FORMAT, super::train::CHECKPOINT_FORMAT])?;
        let format = ckpt.metadata.get("format").cloned().unwrap_or_default();
        self.cfg.check_metadata(&ckpt, path)?;
        if format == super::train::CHECKPOINT_FORMAT {
            self.load_prefixed(&ckpt, "online.", path)?;
        } else {
            ckpt.expect_meta(path, "format", Q_FORMAT)?;
            self.load_prefixed(&ckpt, "", path)?;
        }
        Ok(updates_of(&ckpt))
    }
}

fn updates_of(ckpt: &Checkpoint) -> u64 {
    ckpt.metadata
        .get("updates")
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

/// Index of the largest value (the first on ties); 0 for an empty slice.
pub fn argmax(v: &[f32]) -> usize {
    let mut best = (0usize, f32::NEG_INFINITY);
    for (i, &x) in v.iter().enumerate() {
        if x > best.1 {
            best = (i, x);
        }
    }
    best.0
}
