//! The double-DQN update (van Hasselt et al.; the paper's III-B) and the learner checkpoint.
//!
//! For a sampled batch of `(s, a, r, s')`:
//! - the online network picks `a* = argmax_a' Q_θ(s', a')`, the target network values it:
//!   `y = r + γ · Q_θ⁻(s', a*)`, and `y = r` for a terminal transition (no bootstrap); for an
//!   n-step sample (`learner.n_step`, [`super::replay::ReplayBuffer::get_n`]) `r` is the
//!   discounted sum of its `m` rewards, `s'` the state `m` steps on and the factor `γ^m`;
//! - the loss is the mean over the batch of `huber(y − Q_θ(s, a))` with δ = 1 (smooth L1). The
//!   paper writes the absolute error `|y − Q|`; Huber is that error beyond 1 and quadratic
//!   inside (the usual DQN form, with a gradient that does not flip at 0). Only the taken
//!   action's value enters the loss: every other pixel gets no gradient;
//! - batch norm normalises each sample by its own statistics ([`QNet::q_values`]), in the
//!   update, on `s'` and in the actors alike; `s'` is evaluated without gradients;
//! - every `target_update` updates the target network is set to the online one.
//!
//! The checkpoint (`format = "sscnav-learner-v2"`) holds the online and target networks
//! (`online.*`, `target.*`), Adam's moments (`adam.m.*`, `adam.v.*`), and in its metadata the
//! configuration (preset, variant, cells: a file of another one is refused) and the counters
//! the caller adds (updates, transitions, the sampling generator's position). The replay
//! buffer is not checkpointed: a resumed learner refills it from the actors.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{D, Device, Tensor};

use super::DqnError;
use super::qnet::{QConfig, QNet};
use super::replay::Sampled;
use crate::nets::adam::{Adam, AdamConfig};
use crate::nets::checkpoint::{self, CheckpointError};

/// `format` metadata of a learner checkpoint.
pub const CHECKPOINT_FORMAT: &str = "sscnav-learner-v2";

/// Huber δ of the loss.
pub const HUBER_DELTA: f64 = 1.0;

/// Settings of the update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DqnConfig {
    /// Discount γ.
    pub gamma: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Updates between target-network copies.
    pub target_update: u64,
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// Loss of the batch.
    pub loss: f32,
    /// Mean Q(s, a) of the batch (online network, before the step).
    pub mean_q: f32,
    /// Mean target y of the batch.
    pub mean_target: f32,
    /// Mean large-margin loss of the batch's demonstrations (0 without any).
    pub margin: f32,
}

/// The losses of an update with demonstrations (`[demonstrations]` of the run file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoLoss {
    /// Weight of the TD loss (0: behaviour cloning alone).
    pub td_weight: f64,
    /// Weight of the large-margin loss.
    pub margin_weight: f64,
    /// Margin `m`.
    pub margin: f32,
    /// Pixels over which the margin grows from 0 to `m`.
    pub radius: f32,
}

impl DemoLoss {
    /// The plain double-DQN loss (no demonstrations).
    pub fn td_only() -> DemoLoss {
        DemoLoss {
            td_weight: 1.0,
            margin_weight: 0.0,
            margin: 0.0,
            radius: 1.0,
        }
    }
}

/// The margin `l(a_E, a)` of every action against the demonstrated `a_e`:
/// `m · min(1, ‖a − a_E‖ / radius)` in pixels of the spatial action map (neighbouring pixels
/// lead to nearly the same waypoint), `m` for every other sparse action; 0 for `a_E` itself.
pub fn margins(space: &super::state::ActionSpace, a_e: u32, dl: &DemoLoss, out: &mut [f32]) {
    use super::state::ActionSpace;
    match *space {
        ActionSpace::Spatial { cells } => {
            let (re, ce) = ((a_e as usize / cells) as f32, (a_e as usize % cells) as f32);
            for (a, o) in out.iter_mut().enumerate() {
                let (r, c) = ((a / cells) as f32, (a % cells) as f32);
                let d = (r - re).hypot(c - ce);
                *o = dl.margin * (d / dl.radius).min(1.0);
            }
        }
        ActionSpace::Sparse => {
            for (a, o) in out.iter_mut().enumerate() {
                *o = if a as u32 == a_e { 0.0 } else { dl.margin };
            }
        }
    }
}

/// DQfD's large-margin classification loss, averaged over the batch:
/// `max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E)` ([`margins`]); zero once the demonstrated action's
/// value leads every other by its margin. `q` is (b, actions), `a_e` the b demonstrated actions.
pub fn margin_loss(
    q: &Tensor,
    a_e: &[u32],
    space: &super::state::ActionSpace,
    dl: &DemoLoss,
) -> Result<Tensor, DqnError> {
    let (b, n) = q.dims2()?;
    let mut l = vec![0f32; b * n];
    for (k, &a) in a_e.iter().enumerate() {
        margins(space, a, dl, &mut l[k * n..(k + 1) * n]);
    }
    let l = Tensor::from_vec(l, (b, n), &Device::Cpu)?;
    let best = (q + l)?.max(D::Minus1)?;
    let idx = Tensor::from_vec(a_e.to_vec(), (b, 1), &Device::Cpu)?;
    let q_e = q.gather(&idx, D::Minus1)?.flatten_all()?;
    Ok((best - q_e)?.mean_all()?)
}

/// Online network, target network and optimiser.
#[derive(Debug)]
pub struct DqnTrainer {
    online: QNet,
    target: QNet,
    adam: Adam,
    cfg: DqnConfig,
    updates: u64,
}

/// Mean Huber loss (δ = [`HUBER_DELTA`]) of `pred − target`, both (b).
pub fn huber_loss(pred: &Tensor, target: &Tensor) -> Result<Tensor, DqnError> {
    let d = (pred - target)?;
    let a = d.abs()?;
    let quad = (d.sqr()? * 0.5)?;
    let lin = (a.clone() - 0.5 * HUBER_DELTA)?.affine(HUBER_DELTA, 0.0)?;
    let small = a.le(HUBER_DELTA)?;
    Ok(small.where_cond(&quad, &lin)?.mean_all()?)
}

/// The loss of a batch: Huber of `y − Q(s, a)` where `Q(s, a)` is read from `q` (b, actions)
/// at `actions` (b, 1) u32, `y` (b); the other actions get no gradient.
pub fn dqn_loss(q: &Tensor, actions: &Tensor, y: &Tensor) -> Result<Tensor, DqnError> {
    let q_sa = q.gather(actions, D::Minus1)?.flatten_all()?;
    huber_loss(&q_sa, y)
}

impl DqnTrainer {
    /// Fresh online network from `seed`, the target a copy of it, Adam at step 0.
    pub fn new(qcfg: &QConfig, cfg: DqnConfig, seed: u64) -> Result<DqnTrainer, DqnError> {
        if cfg.target_update == 0 || !(cfg.gamma >= 0.0 && cfg.gamma < 1.0) {
            return Err(DqnError::Config(format!(
                "gamma {} must be in [0, 1) and target_update {} at least 1",
                cfg.gamma, cfg.target_update
            )));
        }
        let online = QNet::new(qcfg, seed)?;
        let target = QNet::new(qcfg, seed)?;
        target.copy_from(&online)?;
        let adam = Adam::from_vars(
            online.trainable_vars(),
            AdamConfig {
                lr: cfg.learning_rate,
                ..Default::default()
            },
        )?;
        Ok(DqnTrainer {
            online,
            target,
            adam,
            cfg,
            updates: 0,
        })
    }

    /// Which input path both networks take ([`QNet::set_input_path`]).
    pub fn set_input_path(&mut self, path: crate::nets::InputPath) {
        self.online.set_input_path(path);
        self.target.set_input_path(path);
    }

    /// The online network.
    pub fn online(&self) -> &QNet {
        &self.online
    }

    /// The target network.
    pub fn target(&self) -> &QNet {
        &self.target
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Double-DQN targets `y` of a batch (see the module docs), computed without gradients.
    pub fn targets(&self, batch: &[Sampled<'_>]) -> Result<Vec<f32>, DqnError> {
        let gamma = self.cfg.gamma as f32;
        let mut y: Vec<f32> = batch.iter().map(|s| s.reward).collect();
        let live: Vec<usize> = (0..batch.len())
            .filter(|&i| batch[i].next.is_some())
            .collect();
        if live.is_empty() {
            return Ok(y);
        }
        let next: Vec<(&[u8], u8)> = live
            .iter()
            .filter_map(|&i| batch[i].next.map(|n| (n, batch[i].goal)))
            .collect();
        let x = self.online.net_input(&next)?;
        let a_star = self.online.q_values_of(&x)?.argmax_keepdim(D::Minus1)?;
        let q_t = self
            .target
            .q_values_of(&x)?
            .gather(&a_star, D::Minus1)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        for (k, &i) in live.iter().enumerate() {
            let steps = i32::try_from(batch[i].steps.max(1)).unwrap_or(i32::MAX);
            y[i] += gamma.powi(steps) * q_t[k];
        }
        Ok(y)
    }

    /// One update on a sampled batch: targets, loss, gradient, Adam step, and the target copy
    /// when due.
    pub fn update(&mut self, batch: &[Sampled<'_>]) -> Result<UpdateStats, DqnError> {
        crate::threads::on_compute_pool(|| self.update_here(batch))
    }

    /// [`Self::update`] on the calling thread.
    fn update_here(&mut self, batch: &[Sampled<'_>]) -> Result<UpdateStats, DqnError> {
        self.update_mixed_here(batch, 0, &DemoLoss::td_only())
    }

    /// One update on a batch whose first `demos` samples are demonstrations: the TD loss over
    /// the whole batch (× [`DemoLoss::td_weight`]) plus the large-margin loss over the
    /// demonstrations (× [`DemoLoss::margin_weight`]); see [`margin_loss`].
    pub fn update_mixed(
        &mut self,
        batch: &[Sampled<'_>],
        demos: usize,
        loss: &DemoLoss,
    ) -> Result<UpdateStats, DqnError> {
        crate::threads::on_compute_pool(|| self.update_mixed_here(batch, demos, loss))
    }

    fn update_mixed_here(
        &mut self,
        batch: &[Sampled<'_>],
        demos: usize,
        dl: &DemoLoss,
    ) -> Result<UpdateStats, DqnError> {
        if batch.is_empty() || demos > batch.len() {
            return Err(DqnError::Config(format!(
                "update on a batch of {} with {demos} demonstrations",
                batch.len()
            )));
        }
        let y = if dl.td_weight > 0.0 {
            self.targets(batch)?
        } else {
            batch.iter().map(|s| s.reward).collect()
        };
        let states: Vec<(&[u8], u8)> = batch.iter().map(|s| (s.state, s.goal)).collect();
        let x = self.online.net_input(&states)?;
        let actions: Vec<u32> = batch.iter().map(|s| s.action).collect();
        let space = self.online.config().actions();
        let n_actions = space.len();
        if let Some(a) = actions.iter().find(|&&a| a as usize >= n_actions) {
            return Err(DqnError::State(format!(
                "action {a} outside 0..{n_actions}"
            )));
        }
        let q = self.online.q_values_of(&x)?;
        let a = Tensor::from_vec(actions.clone(), (batch.len(), 1), &Device::Cpu)?;
        let y_t = Tensor::from_vec(y.clone(), batch.len(), &Device::Cpu)?;
        let q_sa = q.gather(&a, D::Minus1)?.flatten_all()?;
        let mut loss = if dl.td_weight > 0.0 {
            Some((huber_loss(&q_sa, &y_t)? * dl.td_weight)?)
        } else {
            None
        };
        let mut margin_value = 0f32;
        if demos > 0 && dl.margin_weight > 0.0 {
            let m = margin_loss(&q.narrow(0, 0, demos)?, &actions[..demos], &space, dl)?;
            margin_value = m.to_scalar::<f32>()?;
            let m = (m * dl.margin_weight)?;
            loss = Some(match loss {
                Some(l) => (l + m)?,
                None => m,
            });
        }
        let Some(loss) = loss else {
            return Err(DqnError::Config(
                "an update with neither a TD loss nor demonstrations".into(),
            ));
        };
        let q_sa = q_sa.detach();
        let grads = loss.backward()?;
        self.adam.step(&grads)?;
        self.updates += 1;
        if self.updates.is_multiple_of(self.cfg.target_update) {
            self.target.copy_from(&self.online)?;
        }
        let mean_q = q_sa.mean_all()?.to_scalar::<f32>()?;
        Ok(UpdateStats {
            loss: loss.to_scalar::<f32>()?,
            mean_q,
            mean_target: y.iter().sum::<f32>() / y.len() as f32,
            margin: margin_value,
        })
    }

    /// Write the checkpoint atomically: networks, Adam, configuration, the update counter and
    /// the caller's `extra` metadata.
    pub fn save(
        &self,
        path: &Path,
        extra: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let mut tensors = BTreeMap::new();
        for (k, t) in self.online.tensors() {
            tensors.insert(format!("online.{k}"), t);
        }
        for (k, t) in self.target.tensors() {
            tensors.insert(format!("target.{k}"), t);
        }
        tensors.extend(self.adam.state_tensors());
        let mut meta = self.online.config().metadata();
        meta.insert("format".into(), CHECKPOINT_FORMAT.into());
        meta.insert("updates".into(), self.updates.to_string());
        meta.insert("adam_steps".into(), self.adam.steps().to_string());
        for (k, v) in extra {
            meta.entry(k.clone()).or_insert_with(|| v.clone());
        }
        checkpoint::save(path, &tensors, &meta)
    }

    /// Restore from a checkpoint written by [`save`](Self::save): refuses another format,
    /// preset, variant or map size (naming the metadata key), or a tensor of another shape.
    /// Returns the checkpoint's metadata (the caller's counters).
    pub fn load(&mut self, path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
        let ckpt = checkpoint::read(path)?;
        ckpt.expect_format(path, &[CHECKPOINT_FORMAT])?;
        self.online.config().check_metadata(&ckpt, path)?;
        let num = |key: &str| -> Result<u64, CheckpointError> {
            ckpt.metadata
                .get(key)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| CheckpointError::Metadata {
                    path: path.to_path_buf(),
                    key: key.to_string(),
                    expected: "an unsigned integer".into(),
                    found: ckpt.metadata.get(key).cloned(),
                })
        };
        let updates = num("updates")?;
        let adam_steps = num("adam_steps")?;
        self.online.load_prefixed(&ckpt, "online.", path)?;
        self.target.load_prefixed(&ckpt, "target.", path)?;
        self.adam.load_moments(&ckpt, adam_steps, path)?;
        self.updates = updates;
        Ok(ckpt.metadata)
    }
}
