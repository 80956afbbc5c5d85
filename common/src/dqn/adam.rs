//! Adam (Kingma & Ba; PyTorch's form: `θ ← θ − lr · m̂ / (√v̂ + ε)`) whose moments are plain
//! tensors, so a checkpoint can hold them (candle's `AdamW` keeps them private).

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use super::DqnError;
use crate::nets::checkpoint::{Checkpoint, CheckpointError};

/// Adam settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay (0.9).
    pub beta1: f64,
    /// Second-moment decay (0.999).
    pub beta2: f64,
    /// Denominator term (1e-8).
    pub eps: f64,
}

impl AdamConfig {
    /// PyTorch's defaults with learning rate `lr`.
    pub fn new(lr: f64) -> AdamConfig {
        AdamConfig {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam over a fixed, named list of variables.
#[derive(Debug)]
pub struct Adam {
    cfg: AdamConfig,
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: u64,
}

impl Adam {
    /// Adam over `vars` (names are the checkpoint keys `adam.m.<name>` / `adam.v.<name>`).
    pub fn new(vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Adam, DqnError> {
        let mut m = Vec::with_capacity(vars.len());
        for (_, var) in &vars {
            m.push(var.as_tensor().zeros_like()?);
        }
        let v = m.clone();
        Ok(Adam {
            cfg,
            vars,
            m,
            v,
            t: 0,
        })
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One step from `grads`; a variable without a gradient is left alone (its moments too).
    pub fn step(&mut self, grads: &GradStore) -> Result<(), DqnError> {
        self.t += 1;
        let c = self.cfg;
        let t = self.t as i32;
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2 = 1.0 - c.beta2.powi(t);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = g.detach();
            let m = ((&self.m[i] * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let m_hat = (&m / bc1)?;
            let v_hat = (&v / bc2)?;
            let step = (m_hat / (v_hat.sqrt()? + c.eps)?)?;
            let new = (var.as_tensor().detach() - (step * c.lr)?)?;
            var.set(&new)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    /// Moments as checkpoint tensors `adam.m.<name>`, `adam.v.<name>`.
    pub fn state_tensors(&self) -> BTreeMap<String, Tensor> {
        let mut out = BTreeMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.insert(format!("adam.m.{name}"), self.m[i].clone());
            out.insert(format!("adam.v.{name}"), self.v[i].clone());
        }
        out
    }

    /// Restore moments and the step counter from a checkpoint written with
    /// [`state_tensors`](Self::state_tensors) (every moment must be there with its variable's
    /// shape).
    pub fn load_state(
        &mut self,
        ckpt: &Checkpoint,
        steps: u64,
        origin: &Path,
    ) -> Result<(), CheckpointError> {
        for (i, (name, var)) in self.vars.iter().enumerate() {
            for (key, slot) in [
                (format!("adam.m.{name}"), &mut self.m[i]),
                (format!("adam.v.{name}"), &mut self.v[i]),
            ] {
                let t = ckpt
                    .tensors
                    .get(&key)
                    .ok_or_else(|| CheckpointError::Missing {
                        path: origin.to_path_buf(),
                        name: key.clone(),
                        expected: var.dims().to_vec(),
                    })?;
                if t.dims() != var.dims() {
                    return Err(CheckpointError::Shape {
                        path: origin.to_path_buf(),
                        name: key,
                        expected: var.dims().to_vec(),
                        found: t.dims().to_vec(),
                    });
                }
                *slot = t
                    .to_dtype(var.dtype())
                    .map_err(|e| CheckpointError::Candle {
                        path: origin.to_path_buf(),
                        detail: e.to_string(),
                    })?;
            }
        }
        self.t = steps;
        Ok(())
    }
}
