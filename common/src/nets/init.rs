//! Deterministic initialisation. candle 0.11's CPU initialisers draw from an unseedable
//! thread-local generator (`Device::Cpu.set_seed` is an error), so a fixed seed would not
//! give the same network twice. [`reinit_seeded`] overwrites the random variables of a
//! [`VarMap`] with values from a generator seeded by `seed` and each variable's name, using
//! the same distributions as the layers' own initialisers: Kaiming-normal convolution
//! weights (std √2 / √fan_in) and uniform ±1/√fan_in convolution biases. Constant variables
//! (batch-norm scale, shift and running statistics) are left as built.

use candle_core::{Result, Tensor};
use candle_nn::VarMap;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// FNV-1a of a variable name, mixed into the seed so each variable draws its own stream.
fn name_hash(name: &str) -> u64 {
    crate::dataset::fnv1a64(name.as_bytes())
}

/// Re-draw every convolution weight (rank-4 `*.weight`) and convolution bias (`*.bias` next
/// to a rank-4 `*.weight`) of `varmap` from generators seeded by `seed` and the name.
/// Returns how many variables were re-drawn.
pub fn reinit_seeded(varmap: &VarMap, seed: u64) -> Result<usize> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut count = 0;
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let fan_in_of = |w: &[usize]| (w[1] * w[2] * w[3]).max(1) as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ name_hash(name));
        let n: usize = dims.iter().product();
        let values: Option<Vec<f64>> = if name.ends_with(".weight") && dims.len() == 4 {
            let std = (2.0f64).sqrt() / fan_in_of(&dims).sqrt();
            let d = Normal::new(0.0, std).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
            Some((0..n).map(|_| d.sample(&mut rng)).collect())
        } else if let Some(stem) = name.strip_suffix(".bias") {
            match data.get(&format!("{stem}.weight")) {
                Some(w) if w.dims().len() == 4 => {
                    let bound = 1.0 / fan_in_of(w.dims()).sqrt();
                    let d = Uniform::new(-bound, bound)
                        .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
                    Some((0..n).map(|_| d.sample(&mut rng)).collect())
                }
                _ => None,
            }
        } else {
            None
        };
        if let Some(v) = values {
            let t = Tensor::from_vec(v, dims.as_slice(), var.device())?.to_dtype(var.dtype())?;
            var.set(&t)?;
            count += 1;
        }
    }
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{ConvBackend, Preset, ResUNet, ResUNetConfig};
    use candle_core::{DType, Device};
    use candle_nn::VarBuilder;

    fn build() -> VarMap {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        ResUNet::new(&ResUNetConfig::q(Preset::Default, ConvBackend::Fast), vb).unwrap();
        vm
    }

    fn values(vm: &VarMap) -> Vec<(String, Vec<f32>)> {
        let data = vm.data().lock().unwrap();
        let mut v: Vec<(String, Vec<f32>)> = data
            .iter()
            .map(|(k, t)| {
                (
                    k.clone(),
                    t.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
                )
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    #[test]
    fn the_same_seed_gives_the_same_network_and_another_seed_another() {
        let (a, b, c) = (build(), build(), build());
        let n = reinit_seeded(&a, 7).unwrap();
        reinit_seeded(&b, 7).unwrap();
        reinit_seeded(&c, 8).unwrap();
        assert!(n > 10, "{n} variables re-drawn");
        assert_eq!(values(&a), values(&b));
        assert_ne!(values(&a), values(&c));
        // Kaiming scale: the stem's weights have std ≈ √2/√fan_in.
        let data = a.data().lock().unwrap();
        let w = data["stem.conv.weight"].as_tensor();
        let fan_in = (w.dims()[1] * 49) as f64;
        let v: Vec<f32> = w.flatten_all().unwrap().to_vec1().unwrap();
        let var = v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / v.len() as f64;
        let want = 2.0 / fan_in;
        assert!((var / want - 1.0).abs() < 0.1, "variance {var} vs {want}");
    }
}
