//! `permap.experiment` (the paper's simulated experiments, whole or a range of environments),
//! `permap.ExperimentPart` (picklable, so parts travel to and from Dask or multiprocessing
//! workers) and `permap.merge`.

use std::path::{Path, PathBuf};

use permap::sim::{self, ExperimentConfig, ExperimentPart, ExperimentResults, Method, TaskSelection, WorldKind};
use permap::{BackendChoice, PermapError};
use pyo3::prelude::*;
use pyo3::types::{PyRange, PyRangeMethods, PyTuple};

use crate::errors::{library, value_error};
use crate::evaluator::parse;
use crate::horizon_args::HorizonArgs;

/// The Python arguments an experiment was made from: they rebuild its configuration when a
/// pickled part is read.
#[derive(Clone, Debug, PartialEq)]
struct ExperimentArgs {
    task: String,
    world: String,
    envs: usize,
    steps: usize,
    seed: u64,
    methods: Option<Vec<String>>,
    candidates: usize,
    backend: String,
    plots: bool,
    planner: PlannerArgs,
}

/// The planner options of `permap.experiment`: horizon, planner, discount, travel_cost,
/// iterations, exploration, rollout.
type PlannerArgs = (usize, String, f64, f64, usize, f64, String);

/// The horizon planner's options of `args`, checked.
fn horizon_options(args: &PlannerArgs) -> PyResult<permap::planner::HorizonOptions> {
    let (horizon, planner, discount, travel_cost, iterations, exploration, rollout) = args;
    HorizonArgs {
        horizon: *horizon,
        planner,
        discount: *discount,
        travel_cost: *travel_cost,
        iterations: *iterations,
        exploration: *exploration,
        rollout,
    }
    .options(0)
}

impl ExperimentArgs {
    /// The checked configuration, as `permap experiment` builds it from the same options.
    fn config(&self) -> PyResult<ExperimentConfig> {
        let task: TaskSelection = parse(&self.task, "task")?;
        let backend: BackendChoice = parse(&self.backend, "backend")?;
        let world_kind: WorldKind = parse(&self.world, "world")?;
        let methods = match &self.methods {
            None => world_kind.default_methods(),
            Some(names) => names.iter().map(|m| parse::<Method>(m.trim(), "methods")).collect::<PyResult<Vec<_>>>()?,
        };
        let config = ExperimentConfig {
            task,
            envs: self.envs,
            steps: self.steps,
            seed: self.seed,
            methods,
            world_kind,
            candidates: self.candidates,
            plots: self.plots,
            backend,
            planner: horizon_options(&self.planner)?,
            ..ExperimentConfig::default()
        };
        config.check().map_err(|e| match e {
            PermapError::InvalidRequest(m) => value_error(m),
            other => crate::errors::to_py(other),
        })?;
        Ok(config)
    }

    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        (
            &self.task,
            &self.world,
            self.envs,
            self.steps,
            self.seed,
            self.methods.clone(),
            self.candidates,
            &self.backend,
            self.plots,
            self.planner.clone(),
        )
            .into_pyobject(py)
    }
}

/// The runs of a range of an experiment's environments, from ``permap.experiment(...,
/// env_range=(start, stop))``; ``permap.merge`` joins parts covering every environment into the
/// summary of one run. Picklable (exactly: every number travels as its bit pattern).
#[pyclass(module = "permap", name = "ExperimentPart", frozen)]
pub struct PyExperimentPart {
    args: ExperimentArgs,
    part: ExperimentPart,
}

#[pymethods]
impl PyExperimentPart {
    /// The environments this part ran, as ``(start, stop)``.
    #[getter]
    fn env_range(&self) -> (usize, usize) {
        (self.part.envs.start, self.part.envs.end)
    }

    /// The experiment's configuration, as the ``config`` member of ``summary.json``.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?.call_method1("loads", (self.part.config.to_json().to_string(),))
    }

    /// The part's records and end states as JSON text (what pickling carries).
    fn to_json(&self) -> String {
        self.part.to_json()
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let restore = py.import("permap._permap")?.getattr("_part_from_state")?;
        let args = PyTuple::new(py, [self.args.state(py)?.into_any(), self.part.to_json().into_pyobject(py)?.into_any()])?;
        PyTuple::new(py, [restore, args.into_any()])
    }

    fn __repr__(&self) -> String {
        format!(
            "ExperimentPart(env_range=({}, {}), envs={}, steps={}, seed={}, task={:?}, world={:?})",
            self.part.envs.start,
            self.part.envs.end,
            self.args.envs,
            self.args.steps,
            self.args.seed,
            self.args.task,
            self.args.world
        )
    }
}

/// Rebuilds a pickled part (see `PyExperimentPart::__reduce__`).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn _part_from_state(
    py: Python<'_>,
    state: (String, String, usize, usize, u64, Option<Vec<String>>, usize, String, bool, PlannerArgs),
    json: &str,
) -> PyResult<PyExperimentPart> {
    let (task, world, envs, steps, seed, methods, candidates, backend, plots, planner) = state;
    let args = ExperimentArgs { task, world, envs, steps, seed, methods, candidates, backend, plots, planner };
    let config = args.config()?;
    let part = library(py, || ExperimentPart::from_json(&config, json))?;
    Ok(PyExperimentPart { args, part })
}

/// An environment range: `(start, stop)`, `[start, stop]` or `range(start, stop)`.
fn env_range(obj: &Bound<'_, PyAny>) -> PyResult<std::ops::Range<usize>> {
    if let Ok(r) = obj.cast::<PyRange>() {
        if r.step()? != 1 || r.start()? < 0 {
            return Err(value_error("env_range: a range must start at 0 or later and have step 1"));
        }
        return Ok(r.start()? as usize..r.stop()?.max(0) as usize);
    }
    let (a, b): (usize, usize) =
        obj.extract().map_err(|_| value_error("env_range: expected (start, stop) with 0 <= start < stop <= envs, or a range"))?;
    Ok(a..b)
}

/// Writes every file of `results` into `out`: into a fresh folder beside it first, then moved in,
/// so that a failure leaves no half-written file in `out`.
fn write_files(results: &ExperimentResults, out: &Path) -> permap::Result<()> {
    if out.exists() && !out.is_dir() {
        return Err(PermapError::InvalidRequest(format!("out: {} exists and is not a folder", out.display())));
    }
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| PermapError::io(&parent, e))?;
    let staging = parent.join(format!(".{name}.partial-{}-{}", std::process::id(), unique()));
    let moved = sim::write_all(results, &staging).and_then(|()| {
        std::fs::create_dir_all(out).map_err(|e| PermapError::io(out, e))?;
        let entries = std::fs::read_dir(&staging).map_err(|e| PermapError::io(&staging, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| PermapError::io(&staging, e))?;
            let to = out.join(entry.file_name());
            std::fs::rename(entry.path(), &to).map_err(|e| PermapError::io(&to, e))?;
        }
        Ok(())
    });
    let _ = std::fs::remove_dir_all(&staging);
    moved
}

/// A number that differs between calls in one process (for staging folder names).
fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// The summary (as `summary.json`) as a dict.
fn summary_dict<'py>(py: Python<'py>, results: &ExperimentResults) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (results.summary.to_json().to_string(),))
}

/// The paper's simulated experiments, as ``permap experiment`` runs them: for each task
/// (``"metric"``, ``"semantic"`` or ``"all"``), method and environment, ``steps`` planning steps
/// with ``candidates`` candidates each, the planner's utilities on ``backend``. ``world`` is
/// ``"circles"`` (the paper's: disc occluders in a 10 m square; methods ``Basic``, ``Occlusions``,
/// ``Light``, ``PreviousPoses``, ``Complete``, the default, and ``Calibrated``) or ``"maps"``
/// (10 m floor plans with rooms, walls, doors and furniture and their occupancy map; these also
/// run ``Visibility`` and ``CompleteVisibility``; default ``Basic``, ``Visibility``,
/// ``Complete``, ``CompleteVisibility``). Returns the summary as
/// a dict (the content of ``summary.json``); with ``out``, also writes ``steps.csv``,
/// ``means.csv``, ``summary.json`` and (``plots``) the PNG plots there.
///
/// With ``env_range=(start, stop)`` it runs only those environments (the same runs they get in
/// the whole experiment) and returns a picklable ``permap.ExperimentPart``; ``permap.merge`` of
/// parts that cover ``0..envs`` gives the summary of the whole run, to the bit.
///
/// ``horizon``, ``planner``, ``discount``, ``travel_cost``, ``iterations``, ``exploration`` and
/// ``rollout`` are the planner's options, as ``permap experiment``'s of the same names.
#[pyfunction]
#[pyo3(signature = (task = "all", envs = 50, steps = 50, seed = 0, methods = None, candidates = 100, backend = "auto", out = None, plots = true, env_range = None, world = "circles", horizon = 1, planner = "greedy", discount = permap::planner::tree::DEFAULT_DISCOUNT, travel_cost = permap::planner::tree::DEFAULT_TRAVEL_COST, iterations = permap::planner::tree::DEFAULT_ITERATIONS, exploration = permap::planner::tree::DEFAULT_EXPLORATION, rollout = "greedy"))]
#[allow(clippy::too_many_arguments)]
pub fn experiment<'py>(
    py: Python<'py>,
    task: &str,
    envs: usize,
    steps: usize,
    seed: u64,
    methods: Option<Vec<String>>,
    candidates: usize,
    backend: &str,
    out: Option<PathBuf>,
    plots: bool,
    env_range: Option<&Bound<'py, PyAny>>,
    world: &str,
    horizon: usize,
    planner: &str,
    discount: f64,
    travel_cost: f64,
    iterations: usize,
    exploration: f64,
    rollout: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let planner = (horizon, planner.to_string(), discount, travel_cost, iterations, exploration, rollout.to_string());
    let args = ExperimentArgs {
        task: task.into(),
        world: world.into(),
        envs,
        steps,
        seed,
        methods,
        candidates,
        backend: backend.into(),
        plots,
        planner,
    };
    let config = args.config()?;
    match env_range.map(self::env_range).transpose()? {
        Some(range) => {
            if out.is_some() {
                return Err(value_error("out: a part writes no files; pass out to permap.merge"));
            }
            let part = library(py, || sim::simulate_envs(&config, range, None))?;
            Ok(Bound::new(py, PyExperimentPart { args, part })?.into_any())
        }
        None => {
            let results = library(py, || {
                let results = sim::simulate(&config, None)?;
                if let Some(dir) = &out {
                    write_files(&results, dir)?;
                }
                Ok(results)
            })?;
            summary_dict(py, &results)
        }
    }
}

/// Joins experiment parts (any order) that cover every environment once into the summary of one
/// run (a dict, as ``summary.json``); with ``out``, also writes that run's files. A gap, an
/// overlap or parts of different experiments raise ``ValueError``.
#[pyfunction]
#[pyo3(signature = (parts, out = None))]
pub fn merge<'py>(
    py: Python<'py>,
    parts: Vec<Bound<'py, PyExperimentPart>>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let parts: Vec<ExperimentPart> = parts.iter().map(|p| p.get().part.clone()).collect();
    let results = library(py, || {
        let results = sim::merge(parts)?;
        if let Some(dir) = &out {
            write_files(&results, dir)?;
        }
        Ok(results)
    })?;
    summary_dict(py, &results)
}
