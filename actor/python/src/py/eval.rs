//! `evaluate`: `actor eval`'s evaluator ([`actor::eval::evaluate_frames`]: the same episode
//! checks, runner, stop checker, `results.jsonl`, `eval.json` and `table.md` / `table.csv`)
//! on a Python policy, or on one of the project's agents through a handle (`Frontier`,
//! `Random`, `Oracle`), which then runs in Rust exactly as `actor eval --agent NAME` does.

use super::{obs_dict, semantics_spec};
use crate::core::{ActionSet, Batch, fill_slot};
use actor::agents::{Agent, EpisodeStart, Percept, make_agent};
use actor::eval::{EvalConfig, EvalError, evaluate_frames};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sscnav_common::geom::Pose;
use sscnav_common::labels::Category;
use sscnav_common::mapping::{EgoMapper, MapConfig, PixelLabels, TopDownMap};
use sscnav_common::task::{Action, Env};
use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

macro_rules! handle {
    ($name:ident, $agent:literal, $doc:literal) => {
        #[doc = $doc]
        #[pyclass(module = "sscnav._sscnav", frozen)]
        #[derive(Debug, Clone, Copy)]
        pub struct $name {}

        #[pymethods]
        impl $name {
            /// A handle (the agent itself is built per evaluation worker).
            #[new]
            fn new() -> Self {
                $name {}
            }
            /// The agent's name in `results.jsonl` and the table.
            #[getter]
            fn name(&self) -> &'static str {
                $agent
            }
            fn __repr__(&self) -> String {
                format!("sscnav.agents.{}()", stringify!($name))
            }
        }
    };
}

handle!(
    Frontier,
    "frontier",
    "Classical frontier exploration (`actor eval --agent frontier`), run in Rust."
);
handle!(
    Random,
    "random",
    "A uniformly random spatial action, seeded per episode (`actor eval --agent random`)."
);
handle!(
    Oracle,
    "oracle",
    "The shortest path to the closest target, then stop: privileged (`actor eval --agent oracle`)."
);

/// The name of a built-in agent handle, `None` for any other object.
fn builtin(policy: &Bound<'_, PyAny>) -> Option<&'static str> {
    if policy.is_instance_of::<Frontier>() {
        Some("frontier")
    } else if policy.is_instance_of::<Random>() {
        Some("random")
    } else if policy.is_instance_of::<Oracle>() {
        Some("oracle")
    } else {
        None
    }
}

/// Agent names live as long as the process (the [`Agent`] trait names agents with
/// `&'static str`); each distinct name is leaked once.
fn intern(name: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut set = NAMES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    if let Some(n) = set.get(name) {
        return n;
    }
    let n: &'static str = Box::leak(name.to_string().into_boxed_str());
    set.insert(n);
    n
}

/// A Python policy as an [`Agent`]: `policy.reset(start)` (if it has one) at each episode's
/// start, then `policy.act(obs)` (or `policy(obs)`) on the same observation dict the
/// environments return, its int action decoded as the environments decode it. A Python
/// exception or a bad action ends the episode; the evaluation then fails with it.
struct PyAgent {
    policy: Py<PyAny>,
    actions: ActionSet,
    name: &'static str,
    camera: (usize, usize),
    mapper: Option<EgoMapper>,
    egomap: TopDownMap,
    start: Option<Pose>,
    goal: Category,
    raised: Arc<Mutex<Option<PyErr>>>,
    error: Option<anyhow::Error>,
}

impl PyAgent {
    fn fail(&mut self, e: PyErr) -> Action {
        let msg = e.to_string().replace('\n', " ");
        self.error = Some(anyhow::anyhow!("the Python policy raised {msg}"));
        if let Ok(mut r) = self.raised.lock() {
            r.get_or_insert(e);
        }
        Action::Stop
    }

    fn call(&self, percept: &Percept<'_>) -> PyResult<i64> {
        let (w, h) = self.camera;
        let cells = self.egomap.cells * usize::from(self.mapper.is_some());
        let mut b = Batch::sized(1, w, h, cells);
        let start = self.start.unwrap_or(percept.obs.pose);
        if let Some(slot) = b.slots().pop() {
            fill_slot(
                slot,
                percept.obs,
                percept.labels,
                &start,
                self.goal,
                &self.egomap,
            );
        }
        Python::attach(|py| {
            let d = obs_dict(py, b, w, h, cells, false)?;
            let p = self.policy.bind(py);
            let r = if p.hasattr("act")? {
                p.call_method1("act", (d,))?
            } else {
                p.call1((d,))?
            };
            r.extract::<i64>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "the policy returned {}: expected an int action in 0..{} ({}: stop)",
                    r.repr().map_or("?".into(), |s| s.to_string()),
                    self.actions.len(),
                    self.actions.stop()
                ))
            })
        })
    }
}

impl Agent for PyAgent {
    fn name(&self) -> &'static str {
        self.name
    }

    fn reset(&mut self, start: &EpisodeStart) {
        self.goal = start.goal;
        self.start = None;
        if let Some(m) = self.mapper.as_mut() {
            m.clear();
        }
        if self.error.is_some() {
            return;
        }
        let r = Python::attach(|py| -> PyResult<()> {
            let p = self.policy.bind(py);
            if p.hasattr("reset")? {
                let d = PyDict::new(py);
                d.set_item("episode_id", &start.episode_id)?;
                d.set_item("goal", start.goal.name())?;
                d.set_item("objectgoal", start.goal.target_index().unwrap_or(0))?;
                d.set_item("seed", start.seed)?;
                p.call_method1("reset", (d,))?;
            }
            Ok(())
        });
        if let Err(e) = r {
            self.fail(e);
        }
    }

    fn act(&mut self, percept: &Percept<'_>, _env: Option<&mut Env>) -> Action {
        if self.error.is_some() {
            return Action::Stop;
        }
        if self.start.is_none() {
            self.start = Some(percept.obs.pose);
        }
        if let Some(m) = self.mapper.as_mut() {
            let labels = PixelLabels::Categories(percept.labels);
            if let Err(e) = m.push(&percept.obs.pose, &percept.obs.depth, labels) {
                return self.fail(PyRuntimeError::new_err(format!("egocentric map: {e}")));
            }
            m.map_into(&percept.obs.pose, &mut self.egomap);
        }
        match self.call(percept).and_then(|a| {
            self.actions
                .decode(a, &percept.obs.pose)
                .map_err(super::to_py)
        }) {
            Ok(a) => a,
            Err(e) => self.fail(e),
        }
    }

    fn take_error(&mut self) -> Option<anyhow::Error> {
        self.error.take()
    }
}

fn eval_error(e: EvalError) -> PyErr {
    match e {
        EvalError::File(t) => PyFileNotFoundError::new_err(t.to_string()),
        EvalError::Results(r) => PyOSError::new_err(r.to_string()),
        e @ EvalError::Out { .. } => PyOSError::new_err(e.to_string()),
        e => PyValueError::new_err(e.to_string()),
    }
}

/// Evaluate `policy` on an episode file into `out` as `actor eval` does; returns a summary
/// dict (`agent`, `episodes`, `resumed`, `success`, `spl`, `table_md`, `table_csv`, `row_md`:
/// the one-row table of `actor demo`'s side-by-side format).
#[pyfunction]
#[pyo3(signature = (policy, *, episodes, out, limit=None, seed=0, camera=(160, 120),
    max_steps=500, jobs=1, semantics="ground-truth", segmentation_weights=None, name=None,
    egomap=true, progress=false, actions="sparse"))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: &Bound<'py, PyAny>,
    episodes: PathBuf,
    out: PathBuf,
    limit: Option<usize>,
    seed: u64,
    camera: (usize, usize),
    max_steps: u32,
    jobs: usize,
    semantics: &str,
    segmentation_weights: Option<PathBuf>,
    name: Option<String>,
    egomap: bool,
    progress: bool,
    actions: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let action_set = ActionSet::parse(actions).map_err(super::to_py)?;
    if !episodes.is_file() {
        return Err(PyFileNotFoundError::new_err(format!(
            "episode file {} does not exist (or is not a file)",
            episodes.display()
        )));
    }
    if jobs == 0 || max_steps == 0 || limit == Some(0) {
        return Err(PyValueError::new_err(
            "jobs, max_steps and limit must be at least 1",
        ));
    }
    let spec = semantics_spec(semantics, segmentation_weights)?;
    let builtin = builtin(policy);
    if builtin.is_none() && !policy.is_callable() && !policy.hasattr("act")? {
        return Err(PyTypeError::new_err(format!(
            "policy {} is neither callable nor has an act(obs) method (nor is an sscnav.agents handle)",
            policy.repr()?
        )));
    }
    if builtin.is_some() && action_set != ActionSet::Sparse {
        return Err(PyValueError::new_err(
            "actions= is the action space of a Python policy; the sscnav.agents handles choose their own",
        ));
    }
    if builtin.is_none() && jobs > 1 {
        return Err(PyValueError::new_err(
            "jobs > 1 runs one agent per worker thread: a Python policy is one object, so it runs with jobs=1",
        ));
    }
    let agent = match (builtin, name) {
        (Some(b), None) => b.to_string(),
        (Some(b), Some(n)) if n == b => n,
        (Some(b), Some(n)) => {
            return Err(PyValueError::new_err(format!(
                "the {b} handle is evaluated under its own name, not '{n}'"
            )));
        }
        (None, Some(n)) => n,
        (None, None) => policy
            .getattr("name")
            .ok()
            .and_then(|n| n.extract::<String>().ok())
            .unwrap_or_else(|| "python".into()),
    };
    if agent.is_empty() || agent.contains(['\n', '|', ',']) {
        return Err(PyValueError::new_err(format!(
            "agent name {agent:?} must be non-empty without newlines, '|' or ','"
        )));
    }
    let cfg = EvalConfig {
        agent: agent.clone(),
        episodes,
        out,
        limit,
        seed,
        width: camera.0,
        height: camera.1,
        max_steps,
        jobs,
        progress,
        semantics: spec,
        identity: if builtin.is_some() {
            String::new()
        } else {
            format!("python-policy:{agent}")
        },
    };
    let raised: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
    let policy: Py<PyAny> = policy.clone().unbind();
    let cells = MapConfig::default_preset().cells;
    let result = py.detach(|| match builtin {
        Some(b) => evaluate_frames(&cfg, &|| Ok(make_agent(b)?), false),
        None => {
            let name = intern(&agent);
            let factory = || -> Result<Box<dyn Agent>, EvalError> {
                let camera = sscnav_common::render::Camera::habitat(cfg.width, cfg.height);
                let mapper = if egomap {
                    Some(
                        EgoMapper::new(MapConfig::default_preset(), &camera)
                            .map_err(|e| EvalError::Config(e.to_string()))?,
                    )
                } else {
                    None
                };
                Ok(Box::new(PyAgent {
                    policy: Python::attach(|py| policy.clone_ref(py)),
                    actions: action_set,
                    name,
                    camera: (cfg.width, cfg.height),
                    mapper,
                    egomap: TopDownMap::unknown(cells),
                    start: None,
                    goal: Category::Bed,
                    raised: raised.clone(),
                    error: None,
                }))
            };
            evaluate_frames(&cfg, &factory, true)
        }
    });
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            let first = raised.lock().ok().and_then(|mut r| r.take());
            return Err(match first {
                Some(pe) => {
                    let outer = PyRuntimeError::new_err(e.to_string());
                    outer.set_cause(py, Some(pe));
                    outer
                }
                None => eval_error(e),
            });
        }
    };
    let n = summary.results.len();
    let mean = |f: &dyn Fn(&actor::eval::results::EpisodeResult) -> f64| {
        summary.results.iter().map(f).sum::<f64>() / n.max(1) as f64
    };
    let d = PyDict::new(py);
    d.set_item("agent", &agent)?;
    d.set_item("episodes", n)?;
    d.set_item("resumed", summary.resumed)?;
    d.set_item("success", mean(&|r| f64::from(u8::from(r.success))))?;
    d.set_item("spl", mean(&|r| f64::from(r.spl)))?;
    d.set_item("table_md", summary.table.markdown())?;
    d.set_item("table_csv", summary.table.csv())?;
    d.set_item(
        "row_md",
        actor::eval::table::Table::side_by_side(std::slice::from_ref(&summary.table)),
    )?;
    Ok(d)
}
