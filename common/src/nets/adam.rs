//! Adam / AdamW with its moments in the open, so a checkpoint can carry the optimiser state
//! and a resumed run continues exactly (candle's `AdamW` keeps its moments private).

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;

use super::checkpoint::{Checkpoint, CheckpointError};

/// Hyper-parameters of [`Adam`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Decoupled weight decay (AdamW); 0 = plain Adam.
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

/// Adam over the variables of a [`VarMap`] whose names start with a prefix.
#[derive(Debug)]
pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    /// Hyper-parameters (the learning rate may be changed between steps).
    pub cfg: AdamConfig,
}

/// Name of a moment tensor in a checkpoint: `adam.m.<var>` / `adam.v.<var>`.
fn moment_name(which: &str, var: &str) -> String {
    format!("adam.{which}.{var}")
}

impl Adam {
    /// Optimise every variable of `varmap` named `prefix…` (sorted by name). Variables that
    /// never get a gradient (batch-norm running statistics) are left alone.
    pub fn new(varmap: &VarMap, prefix: &str, cfg: AdamConfig) -> Result<Adam> {
        let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut vars: Vec<(String, Var)> = data
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        drop(data);
        Adam::from_vars(vars, cfg)
    }

    /// Optimise the given named variables (names key the moments in checkpoints).
    pub fn from_vars(vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Adam> {
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            step: 0,
            cfg,
        })
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Back-propagate `loss` and update every variable that got a gradient.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// Update every variable that has a gradient in `grads`.
    pub fn step(&mut self, grads: &candle_core::backprop::GradStore) -> Result<()> {
        self.step += 1;
        let c = self.cfg;
        let t = self.step as i32;
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2 = 1.0 - c.beta2.powi(t);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = &g.detach();
            let m = ((&self.m[i] * c.beta1)? + (g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let denom = ((&v / bc2)?.sqrt()? + c.eps)?;
            let update = ((&m / bc1)? / denom)?;
            let mut w = var.as_tensor().detach();
            if c.weight_decay > 0.0 {
                w = (&w * (1.0 - c.lr * c.weight_decay))?;
            }
            var.set(&(w - (update * c.lr)?)?)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    /// The optimiser state as checkpoint tensors (`adam.m.*`, `adam.v.*`) and metadata
    /// (`adam_step`).
    pub fn state(&self) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
        let mut t = BTreeMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            t.insert(moment_name("m", name), self.m[i].clone());
            t.insert(moment_name("v", name), self.v[i].clone());
        }
        let meta = BTreeMap::from([("adam_step".to_string(), self.step.to_string())]);
        (t, meta)
    }

    /// The moment tensors alone (`adam.m.*`, `adam.v.*`), for checkpoints that keep the step
    /// count elsewhere.
    pub fn state_tensors(&self) -> BTreeMap<String, Tensor> {
        self.state().0
    }

    /// Restore the moments from `ckpt` and set the step count to `steps`.
    pub fn load_moments(
        &mut self,
        ckpt: &Checkpoint,
        steps: u64,
        path: &Path,
    ) -> std::result::Result<(), CheckpointError> {
        self.load_moment_tensors(ckpt, path)?;
        self.step = steps;
        Ok(())
    }

    /// Restore the state written by [`state`](Self::state), checking that every moment is
    /// there with its variable's shape.
    pub fn load_state(
        &mut self,
        ckpt: &Checkpoint,
        path: &Path,
    ) -> std::result::Result<(), CheckpointError> {
        self.load_moment_tensors(ckpt, path)?;
        let found = ckpt.metadata.get("adam_step").cloned();
        self.step = found
            .as_deref()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| CheckpointError::Metadata {
                path: path.to_path_buf(),
                key: "adam_step".into(),
                expected: "an integer".into(),
                found,
            })?;
        Ok(())
    }

    fn load_moment_tensors(
        &mut self,
        ckpt: &Checkpoint,
        path: &Path,
    ) -> std::result::Result<(), CheckpointError> {
        for (i, (name, var)) in self.vars.iter().enumerate() {
            for (which, slot) in [("m", &mut self.m[i]), ("v", &mut self.v[i])] {
                let key = moment_name(which, name);
                let expected = var.dims().to_vec();
                let t = ckpt
                    .tensors
                    .get(&key)
                    .ok_or_else(|| CheckpointError::Missing {
                        path: path.to_path_buf(),
                        name: key.clone(),
                        expected: expected.clone(),
                    })?;
                if t.dims() != expected.as_slice() {
                    return Err(CheckpointError::Shape {
                        path: path.to_path_buf(),
                        name: key,
                        expected,
                        found: t.dims().to_vec(),
                    });
                }
                *slot = t
                    .to_dtype(var.dtype())
                    .map_err(|e| CheckpointError::Candle {
                        path: path.to_path_buf(),
                        detail: e.to_string(),
                    })?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::{Init, VarBuilder};

    #[test]
    fn adam_matches_the_textbook_update_and_minimises_a_quadratic() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F64, &Device::Cpu);
        let w = vb.get_with_hints(2, "p.w", Init::Const(1.0)).unwrap();
        let cfg = AdamConfig {
            lr: 0.1,
            ..Default::default()
        };
        let mut opt = Adam::new(&vm, "p.", cfg).unwrap();
        // First step of Adam moves every coordinate by lr·sign(g) (bias-corrected).
        let loss = (w.sqr().unwrap().sum_all().unwrap() * 0.5).unwrap();
        opt.backward_step(&loss).unwrap();
        let after = w.to_vec1::<f64>().unwrap();
        assert!(after.iter().all(|&x| (x - 0.9).abs() < 1e-6), "{after:?}");
        for _ in 0..300 {
            let loss = (w.sqr().unwrap().sum_all().unwrap() * 0.5).unwrap();
            opt.backward_step(&loss).unwrap();
        }
        let end = w.to_vec1::<f64>().unwrap();
        assert!(end.iter().all(|&x| x.abs() < 0.05), "{end:?}");
    }

    #[test]
    fn state_round_trips_so_resumed_steps_are_identical() {
        let make = || {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F64, &Device::Cpu);
            let w = vb.get_with_hints(3, "p.w", Init::Const(2.0)).unwrap();
            (vm, w)
        };
        let (vm_a, wa) = make();
        let mut a = Adam::new(&vm_a, "p.", AdamConfig::default()).unwrap();
        for _ in 0..5 {
            a.backward_step(&wa.sqr().unwrap().sum_all().unwrap())
                .unwrap();
        }
        let (tensors, meta) = a.state();
        let ckpt = Checkpoint {
            tensors: tensors.into_iter().collect(),
            metadata: meta,
        };
        let (vm_b, _) = make();
        let mut b = Adam::new(&vm_b, "p.", AdamConfig::default()).unwrap();
        b.load_state(&ckpt, Path::new("x")).unwrap();
        // The same variable values + state → the same next step.
        let vb_var = vm_b.data().lock().unwrap()["p.w"].clone();
        vb_var.set(&wa).unwrap();
        a.backward_step(&wa.sqr().unwrap().sum_all().unwrap())
            .unwrap();
        b.backward_step(&vb_var.as_tensor().sqr().unwrap().sum_all().unwrap())
            .unwrap();
        assert_eq!(
            wa.to_vec1::<f64>().unwrap(),
            vb_var.as_tensor().to_vec1::<f64>().unwrap()
        );
        assert_eq!(b.steps(), 6);
        let empty = Checkpoint {
            tensors: Default::default(),
            metadata: Default::default(),
        };
        let err = b
            .load_state(&empty, Path::new("ck"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("adam.m.p.w"), "{err}");
    }
}
