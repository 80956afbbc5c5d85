//! The extension module `sscnav._sscnav` (PyO3): the environment cores ([`env`]), the
//! evaluator on Python policies and Rust agent handles ([`eval`]), and what both share:
//! settings from keyword arguments, errors as Python exceptions, observations as numpy
//! arrays moved (not copied) out of the Rust buffers.

mod env;
mod eval;

use crate::core::{ActionSet, Batch, CoreError, Episodes, Info, Settings, World, parse_categories};
use actor::eval::semantics::SemanticsSpec;
use numpy::IntoPyArray;
use numpy::ndarray::{ArrayD, IxDyn};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sscnav_common::scene::HouseSize;
use sscnav_common::segmentation::Segmentation;
use sscnav_common::task::Split;
use std::path::PathBuf;
use std::sync::Arc;

/// A core error as the Python exception of its kind.
pub(crate) fn to_py(e: CoreError) -> PyErr {
    match e {
        CoreError::Value(m) => PyValueError::new_err(m),
        CoreError::File(m) => PyFileNotFoundError::new_err(m),
        CoreError::State(m) => PyRuntimeError::new_err(m),
    }
}

/// The semantics a `semantics=` argument names (`"ground-truth"` / `"gt"`, `"estimated"`
/// with its network's weights).
pub(crate) fn semantics_spec(semantics: &str, weights: Option<PathBuf>) -> PyResult<SemanticsSpec> {
    match (semantics, weights) {
        ("ground-truth" | "gt", None) => Ok(SemanticsSpec::gt()),
        ("ground-truth" | "gt", Some(_)) => Err(PyValueError::new_err(
            "segmentation_weights is used only with semantics='estimated'",
        )),
        ("estimated", Some(w)) => {
            if !w.is_file() {
                return Err(PyFileNotFoundError::new_err(format!(
                    "segmentation weights {} do not exist",
                    w.display()
                )));
            }
            Ok(SemanticsSpec::new(Segmentation::Estimated, w))
        }
        ("estimated", None) => Err(PyValueError::new_err(
            "semantics='estimated' needs segmentation_weights= (the shipped network is \
             weights/segmentation-default.safetensors in the repository)",
        )),
        (other, _) => Err(PyValueError::new_err(format!(
            "unknown semantics '{other}': expected 'ground-truth' or 'estimated'"
        ))),
    }
}

/// The keyword arguments every environment takes, checked and loaded into a [`World`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn world(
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
) -> PyResult<Arc<World>> {
    let size: HouseSize = house_size.parse().map_err(|_| {
        PyValueError::new_err(format!(
            "unknown house_size '{house_size}': expected 'default' or 'large'"
        ))
    })?;
    let source = match (episodes, split) {
        (Some(_), Some(_)) => {
            return Err(PyValueError::new_err(
                "give episodes= (an episode file) or split= (sampled episodes), not both",
            ));
        }
        (None, None) => {
            return Err(PyValueError::new_err(
                "give episodes= (an episode file, e.g. data/episodes/test.json) or split= \
                 ('train', 'val' or 'test')",
            ));
        }
        (Some(path), None) => {
            if house_size != "default" {
                return Err(PyValueError::new_err(
                    "house_size applies to split= only (an episode file names its houses)",
                ));
            }
            Episodes::File(path)
        }
        (None, Some(s)) => {
            let split: Split = s.parse().map_err(|_| {
                PyValueError::new_err(format!(
                    "unknown split '{s}': expected 'train', 'val' or 'test'"
                ))
            })?;
            Episodes::Split(split, size)
        }
    };
    let settings = Settings {
        episodes: source,
        width: camera.0,
        height: camera.1,
        max_steps,
        semantics: semantics_spec(semantics, segmentation_weights)?,
        egomap,
        stop_checker,
        categories: parse_categories(&categories.unwrap_or_default()).map_err(to_py)?,
        actions: ActionSet::parse(actions).map_err(to_py)?,
    };
    py.detach(|| World::new(settings)).map_err(to_py)
}

/// A flat buffer as a numpy array of `shape`, moved without a copy.
fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), v)
        .map_err(|e| PyRuntimeError::new_err(format!("observation buffer {shape:?}: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// The observation dict of a batch: every array with a leading `n` when `batched`, else the
/// one environment's arrays (`rgb` `h×w×3` uint8, `depth` `h×w×1` float32 metres,
/// `semantic` `h×w×1` uint8 map channels, `objectgoal` `(1,)` int64, `compass` `(1,)` and
/// `gps` `(2,)` float32, `egomap` `c×c` uint8 when on).
pub(crate) fn obs_dict<'py>(
    py: Python<'py>,
    b: Batch,
    width: usize,
    height: usize,
    cells: usize,
    batched: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let n = b.n;
    let lead = |rest: &[usize]| -> Vec<usize> {
        if batched {
            std::iter::once(n).chain(rest.iter().copied()).collect()
        } else {
            rest.to_vec()
        }
    };
    let (w, h) = (width, height);
    let d = PyDict::new(py);
    d.set_item("rgb", array(py, b.rgb, &lead(&[h, w, 3]))?)?;
    d.set_item("depth", array(py, b.depth, &lead(&[h, w, 1]))?)?;
    d.set_item("semantic", array(py, b.semantic, &lead(&[h, w, 1]))?)?;
    d.set_item("objectgoal", array(py, b.objectgoal, &lead(&[1]))?)?;
    d.set_item("compass", array(py, b.compass, &lead(&[1]))?)?;
    d.set_item("gps", array(py, b.gps, &lead(&[2]))?)?;
    if cells > 0 {
        d.set_item("egomap", array(py, b.egomap, &lead(&[cells, cells]))?)?;
    }
    Ok(d)
}

/// The info dict of a step (`spl` and `stop_reason` are `None` until the episode ends).
pub(crate) fn info_dict<'py>(py: Python<'py>, i: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("episode_id", &i.episode_id)?;
    d.set_item("scene_id", &i.scene_id)?;
    d.set_item("category", i.category)?;
    d.set_item("geodesic_distance", i.geodesic_distance)?;
    d.set_item("distance_to_goal", i.distance_to_goal)?;
    d.set_item("success", i.success)?;
    d.set_item("spl", i.spl)?;
    d.set_item("steps", i.steps)?;
    d.set_item("collisions", i.collisions)?;
    d.set_item("path_length", i.path_length)?;
    d.set_item("stop_reason", i.stop_reason.map(stop_reason_name))?;
    Ok(d)
}

/// The name `results.jsonl` gives a stop reason.
pub(crate) fn stop_reason_name(r: actor::eval::results::StopReason) -> &'static str {
    use actor::eval::results::StopReason;
    match r {
        StopReason::StopChecker => "stop_checker",
        StopReason::Agent => "agent",
        StopReason::StepLimit => "step_limit",
    }
}

/// The module.
#[pymodule]
fn _sscnav(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::CoreEnv>()?;
    m.add_class::<env::CoreVecEnv>()?;
    m.add_class::<eval::Frontier>()?;
    m.add_class::<eval::Random>()?;
    m.add_class::<eval::Oracle>()?;
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add("NUM_ACTIONS", crate::core::NUM_ACTIONS)?;
    m.add("STOP", crate::core::STOP)?;
    m.add("TARGETS", crate::core::target_names())?;
    let channels: Vec<usize> = sscnav_common::labels::TARGETS
        .iter()
        .map(|c| c.channel())
        .collect();
    m.add("TARGET_CHANNELS", channels)?;
    Ok(())
}
