//! `CoreEnv` (one environment) and `CoreVecEnv` (`n` of them stepped on Rust threads with
//! the GIL released), the Rust halves of `sscnav.ObjectNavEnv` and `sscnav.VectorEnv`.

use super::{info_dict, obs_dict, to_py, world};
use crate::core::{Batch, Core, CoreError, Step, World};
use numpy::PyReadonlyArray1;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// The lock of a core (a panic inside one is reported, never propagated into Python).
fn lock<T>(m: &Mutex<T>) -> PyResult<std::sync::MutexGuard<'_, T>> {
    m.lock()
        .map_err(|_| PyRuntimeError::new_err("the environment failed earlier (poisoned)"))
}

fn dims(w: &World) -> (usize, usize, usize) {
    (w.settings().width, w.settings().height, w.egomap_cells())
}

/// One environment (`sscnav.ObjectNavEnv` wraps it).
#[pyclass(module = "sscnav._sscnav")]
#[derive(Debug)]
pub struct CoreEnv {
    world: Arc<World>,
    core: Mutex<Core>,
}

#[pymethods]
impl CoreEnv {
    /// See `sscnav.ObjectNavEnv`.
    #[new]
    #[pyo3(signature = (*, episodes=None, split=None, house_size="default", semantics="ground-truth",
        segmentation_weights=None, camera=(160, 120), max_steps=500, egomap=true,
        stop_checker=false, categories=None, actions="sparse"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        episodes: Option<PathBuf>,
        split: Option<String>,
        house_size: &str,
        semantics: &str,
        segmentation_weights: Option<PathBuf>,
        camera: (usize, usize),
        max_steps: u32,
        egomap: bool,
        stop_checker: bool,
        categories: Option<Vec<String>>,
        actions: &str,
    ) -> PyResult<Self> {
        let world = world(
            py,
            episodes,
            split,
            house_size,
            semantics,
            segmentation_weights,
            camera,
            max_steps,
            egomap,
            stop_checker,
            categories,
            actions,
        )?;
        let core = Core::new(world.clone()).map_err(to_py)?;
        Ok(CoreEnv {
            world,
            core: Mutex::new(core),
        })
    }

    /// `(width, height, egomap cells)`.
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        dims(&self.world)
    }

    /// `(number of actions, the stop action's index)`.
    #[getter]
    fn actions(&self) -> (i64, i64) {
        let a = self.world.settings().actions;
        (a.len(), a.stop())
    }

    /// Episodes of the file after the category filter (0 for a split).
    #[getter]
    fn num_episodes(&self) -> usize {
        self.world.episodes().len()
    }

    /// Start an episode: `(observation, info)`.
    #[pyo3(signature = (seed=None, index=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
        index: Option<usize>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let (b, info) = py
            .detach(|| -> Result<_, CoreError> {
                let mut c = self.core.lock().map_err(|_| poisoned())?;
                let info = c.reset(seed, index)?;
                Ok((observe(&c)?, info))
            })
            .map_err(to_py)?;
        let (w, h, cells) = dims(&self.world);
        Ok((obs_dict(py, b, w, h, cells, false)?, info_dict(py, &info)?))
    }

    /// One action: `(observation, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyDict>, f32, bool, bool, Bound<'py, PyDict>)> {
        let (b, s) = py
            .detach(|| -> Result<(Batch, Step), CoreError> {
                let mut c = self.core.lock().map_err(|_| poisoned())?;
                let s = c.step(action)?;
                Ok((observe(&c)?, s))
            })
            .map_err(to_py)?;
        let (w, h, cells) = dims(&self.world);
        Ok((
            obs_dict(py, b, w, h, cells, false)?,
            s.reward,
            s.terminated,
            s.truncated,
            info_dict(py, &s.info)?,
        ))
    }

    /// The current colour frame, `height × width × 3` uint8.
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = lock(&self.core)?;
        let rgb = c
            .rgb()
            .ok_or_else(|| PyRuntimeError::new_err("render() before reset()"))?
            .to_vec();
        let (w, h, _) = dims(&self.world);
        super::array(py, rgb, &[h, w, 3])
    }

    /// Free the houses; every later call raises `RuntimeError`.
    fn close(&self) -> PyResult<()> {
        lock(&self.core)?.close();
        Ok(())
    }
}

fn poisoned() -> CoreError {
    CoreError::State("the environment failed earlier (poisoned)".into())
}

fn observe(c: &Core) -> Result<Batch, CoreError> {
    let mut b = Batch::new(c.world(), 1);
    let slot = b
        .slots()
        .pop()
        .ok_or_else(|| CoreError::State("no slot".into()))?;
    c.write_obs(slot)?;
    Ok(b)
}

/// `n` environments stepped together (`sscnav.VectorEnv` wraps it).
#[pyclass(module = "sscnav._sscnav")]
#[derive(Debug)]
pub struct CoreVecEnv {
    world: Arc<World>,
    cores: Mutex<Vec<Core>>,
    pool: rayon::ThreadPool,
}

#[pymethods]
impl CoreVecEnv {
    /// `n` cores of one setting on `threads` worker threads (see `sscnav.VectorEnv`).
    #[new]
    #[pyo3(signature = (n, *, threads=None, episodes=None, split=None, house_size="default",
        semantics="ground-truth", segmentation_weights=None, camera=(160, 120), max_steps=500,
        egomap=true, stop_checker=false, categories=None, actions="sparse"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        n: usize,
        threads: Option<usize>,
        episodes: Option<PathBuf>,
        split: Option<String>,
        house_size: &str,
        semantics: &str,
        segmentation_weights: Option<PathBuf>,
        camera: (usize, usize),
        max_steps: u32,
        egomap: bool,
        stop_checker: bool,
        categories: Option<Vec<String>>,
        actions: &str,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err(
                "n (the number of environments) must be at least 1",
            ));
        }
        let cpus = std::thread::available_parallelism().map_or(1, |c| c.get());
        let threads = threads.unwrap_or(n.min(cpus));
        if threads == 0 {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let world = world(
            py,
            episodes,
            split,
            house_size,
            semantics,
            segmentation_weights,
            camera,
            max_steps,
            egomap,
            stop_checker,
            categories,
            actions,
        )?;
        let cores = (0..n)
            .map(|_| Core::new(world.clone()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(to_py)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("sscnav-env-{i}"))
            .build()
            .map_err(|e| PyRuntimeError::new_err(format!("starting {threads} threads: {e}")))?;
        Ok(CoreVecEnv {
            world,
            cores: Mutex::new(cores),
            pool,
        })
    }

    /// `(width, height, egomap cells)`.
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        dims(&self.world)
    }

    /// `(number of actions, the stop action's index)`.
    #[getter]
    fn actions(&self) -> (i64, i64) {
        let a = self.world.settings().actions;
        (a.len(), a.stop())
    }

    /// Reset every environment, environment `i` with `seeds[i]` (`None` continues its
    /// stream): `(observations, [info, …])`.
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyList>)> {
        let (b, infos) = py
            .detach(|| {
                let mut guard = self.cores.lock().map_err(|_| poisoned())?;
                let cores: &mut Vec<Core> = &mut guard;
                if seeds.len() != cores.len() {
                    return Err(CoreError::Value(format!(
                        "{} seeds for {} environments",
                        seeds.len(),
                        cores.len()
                    )));
                }
                let mut b = Batch::new(&self.world, cores.len());
                let slots = b.slots();
                let infos = self.pool.install(|| {
                    cores
                        .par_iter_mut()
                        .zip(slots)
                        .zip(seeds)
                        .map(|((c, slot), seed)| {
                            let info = c.reset(seed, None)?;
                            c.write_obs(slot)?;
                            Ok(info)
                        })
                        .collect::<Result<Vec<_>, CoreError>>()
                })?;
                Ok((b, infos))
            })
            .map_err(to_py)?;
        let (w, h, cells) = dims(&self.world);
        let list = PyList::empty(py);
        for i in &infos {
            list.append(info_dict(py, i)?)?;
        }
        Ok((obs_dict(py, b, w, h, cells, true)?, list))
    }

    /// One action per environment (an int64 array of shape `(n,)`), Gymnasium's next-step
    /// autoreset: `(observations, rewards, terminated, truncated, [info, …], reset)`, where
    /// `reset[i]` says environment `i` ignored its action and started a new episode.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyList>,
        Bound<'py, PyAny>,
    )> {
        let actions: Vec<i64> = match actions.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => actions.as_array().iter().copied().collect(),
        };
        let n_given = actions.len();
        let out = py
            .detach(|| {
                let mut guard = self.cores.lock().map_err(|_| poisoned())?;
                let cores: &mut Vec<Core> = &mut guard;
                if n_given != cores.len() {
                    return Err(CoreError::Value(format!(
                        "actions has shape ({n_given},): expected ({},), one action per environment",
                        cores.len()
                    )));
                }
                let mut b = Batch::new(&self.world, cores.len());
                let slots = b.slots();
                let steps = self.pool.install(|| {
                    cores
                        .par_iter_mut()
                        .zip(slots)
                        .zip(actions)
                        .map(|((c, slot), a)| {
                            let r = c.step_or_reset(a)?;
                            c.write_obs(slot)?;
                            Ok(r)
                        })
                        .collect::<Result<Vec<_>, CoreError>>()
                })?;
                Ok((b, steps))
            })
            .map_err(to_py)?;
        let (b, steps) = out;
        let (w, h, cells) = dims(&self.world);
        let list = PyList::empty(py);
        for (s, _) in &steps {
            list.append(info_dict(py, &s.info)?)?;
        }
        let rewards: Vec<f32> = steps.iter().map(|(s, _)| s.reward).collect();
        let term: Vec<bool> = steps.iter().map(|(s, _)| s.terminated).collect();
        let trunc: Vec<bool> = steps.iter().map(|(s, _)| s.truncated).collect();
        let reset: Vec<bool> = steps.iter().map(|(_, r)| *r).collect();
        let n = steps.len();
        Ok((
            obs_dict(py, b, w, h, cells, true)?,
            super::array(py, rewards, &[n])?,
            super::array(py, term, &[n])?,
            super::array(py, trunc, &[n])?,
            list,
            super::array(py, reset, &[n])?,
        ))
    }

    /// The colour frames, `n × height × width × 3` uint8.
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let cores = lock(&self.cores)?;
        let mut v = Vec::new();
        for c in cores.iter() {
            v.extend_from_slice(
                c.rgb()
                    .ok_or_else(|| PyRuntimeError::new_err("render() before reset()"))?,
            );
        }
        let (w, h, _) = dims(&self.world);
        super::array(py, v, &[cores.len(), h, w, 3])
    }

    /// Free every environment; later calls raise `RuntimeError`.
    fn close(&self) -> PyResult<()> {
        for c in lock(&self.cores)?.iter_mut() {
            c.close();
        }
        Ok(())
    }
}
