//! `permap.plan` (the next best view from a pose, as `permap plan` chooses it),
//! `permap.sample_candidates` (the candidates it draws) and `permap.standard_workload` (the seeded
//! workload of `permap bench`).

use std::sync::Arc;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use permap::planner::{self, PlanOptions, tree};
use permap::scene::geodesic::{ReachField, ReachInput};
use permap::{Scene, Task};
use pyo3::prelude::*;

use crate::arrays::{pose as read_pose, viewpoint_rows};
use crate::errors::{library, value_error};
use crate::evaluator::{PyEvaluator, parse};
use crate::horizon_args::HorizonArgs;
use crate::scene::PyScene;

/// A pose of `scene` that lies inside its bounds.
fn pose_in(scene: &Scene, obj: &Bound<'_, PyAny>) -> PyResult<permap::Viewpoint> {
    let p = read_pose(obj, scene.dims, "pose")?;
    if !scene.bounds.contains(&p.position, scene.dims) {
        let at: Vec<f64> = p.position.iter().take(scene.dims).copied().collect();
        return Err(value_error(format!("pose: the position {at:?} is outside the scene's bounds")));
    }
    Ok(p)
}

/// The reach of `pose` within `radius` ([`planner::reach::plan_field`]), its errors naming the
/// argument to blame.
fn reach_field(scene: &Scene, pose: &permap::Viewpoint, radius: f64, clearance: f64) -> PyResult<ReachField> {
    planner::reach::plan_field(scene, pose, radius, clearance).map_err(|e| {
        let argument = match e.input {
            ReachInput::Pose => "pose",
            ReachInput::Budget => "radius",
            ReachInput::Clearance => "clearance",
        };
        value_error(format!("{argument}: {e}"))
    })
}

/// Candidates as a `(N, 3)` / `(N, 5)` float64 array.
fn rows<'py>(py: Python<'py>, cands: &[permap::Viewpoint], dims: usize) -> Bound<'py, PyArray2<f64>> {
    let columns = if dims == 2 { 3 } else { 5 };
    Array2::from_shape_vec((cands.len(), columns), viewpoint_rows(cands, dims)).expect("rows of viewpoints").into_pyarray(py)
}

/// The next best view from ``pose`` (2D: x, y, heading; 3D: x, y, z, yaw, pitch) among
/// ``samples`` candidates drawn within ``radius`` metres with ``seed``, as ``permap plan``
/// chooses it: a dict with the content of its ``best.json`` (``best``: ``index``, ``position``,
/// ``heading`` or ``yaw`` and ``pitch``, ``utility``, ``gains``, ``path`` (``[[x, y], ...]`` or
/// ``[[x, y, z], ...]`` in metres, the pose first and the view last: with a map the
/// collision-free path through its free cells, otherwise the straight segment) and
/// ``path_length`` (its length in metres); ``candidates``, ``task``, ``backend``). With a map the
/// candidates are the views reachable along a path of at most ``radius`` metres. Any ``samples``
/// runs in constant memory. ``evaluator`` reuses an open
/// ``Evaluator`` (and its device) instead of opening one for ``backend``.
///
/// ``horizon`` above 1 plans that many views ahead with ``planner`` (``"greedy"`` or ``"mcts"``;
/// ``discount``, ``travel_cost``, ``iterations``, ``exploration`` and ``rollout`` as ``permap
/// plan``'s options of the same names): the dict is then that ``best.json``, with ``sequence``
/// (every planned view with its gains and path) and ``best`` its first view.
#[pyfunction]
#[pyo3(signature = (scene, pose, samples = 100, radius = 2.0, seed = 0, task = "metric", backend = "auto", evaluator = None, clearance = 0.0, horizon = 1, planner = "greedy", discount = tree::DEFAULT_DISCOUNT, travel_cost = tree::DEFAULT_TRAVEL_COST, iterations = tree::DEFAULT_ITERATIONS, exploration = tree::DEFAULT_EXPLORATION, rollout = "greedy"))]
#[allow(clippy::too_many_arguments)]
pub fn plan<'py>(
    py: Python<'py>,
    scene: &PyScene,
    pose: &Bound<'py, PyAny>,
    samples: usize,
    radius: f64,
    seed: u64,
    task: &str,
    backend: &str,
    evaluator: Option<&PyEvaluator>,
    clearance: f64,
    horizon: usize,
    planner: &str,
    discount: f64,
    travel_cost: f64,
    iterations: usize,
    exploration: f64,
    rollout: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let task: Task = parse(task, "task")?;
    let search = HorizonArgs { horizon, planner, discount, travel_cost, iterations, exploration, rollout }.options(seed)?;
    if !(clearance.is_finite() && clearance >= 0.0) {
        return Err(value_error(format!("clearance: {clearance} is not a finite distance >= 0 (metres)")));
    }
    let inner: Arc<Scene> = scene.inner.clone();
    let view = pose_in(&inner, pose)?;
    if samples == 0 {
        return Err(value_error("samples: must be at least 1"));
    }
    let opened;
    let ev = match evaluator {
        Some(ev) if backend != "auto" => {
            return Err(value_error(format!(
                "backend={backend:?} and evaluator: give one of them, not both (got {})",
                ev.requested()
            )));
        }
        Some(ev) => ev,
        None => {
            opened = PyEvaluator::open(py, backend)?;
            &opened
        }
    };
    let options = PlanOptions { samples, budget: radius, seed, clearance };
    let field = reach_field(&inner, &view, radius, clearance)?;
    let json = library(py, || {
        if search.horizon > 1 {
            let source = tree::DiscViews { options, deeper: tree::DeeperViews::Geodesic };
            let plan = planner::plan_horizon(&mut ev.lock(), &inner, &view, &source, &search, task)?;
            return Ok(plan.to_json(inner.dims, task).to_string());
        }
        let plan = planner::plan_reachable(&mut ev.lock(), &inner, &view, &options, task, &field, None)?;
        Ok(plan.to_json(inner.dims, task).to_string())
    })?;
    py.import("json")?.call_method1("loads", (json,))
}

/// The ``n`` candidates ``permap.plan`` draws around ``pose`` within ``radius`` metres with
/// ``seed`` (and no clearance): inside the bounds and outside every occluder and target, with a
/// map in free cells reachable along a path of at most ``radius`` metres, as a float64 array of
/// shape ``(n, 3)`` (2D) or ``(n, 5)`` (3D).
#[pyfunction]
#[pyo3(signature = (scene, pose, n, radius = 2.0, seed = 0))]
pub fn sample_candidates<'py>(
    py: Python<'py>,
    scene: &PyScene,
    pose: &Bound<'py, PyAny>,
    n: usize,
    radius: f64,
    seed: u64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let inner = scene.inner.clone();
    let view = pose_in(&inner, pose)?;
    let field = reach_field(&inner, &view, radius, 0.0)?;
    let cands = library(py, || planner::sample_reachable_candidates_checked(&inner, &view, radius, n, seed, &field))?;
    Ok(rows(py, &cands, inner.dims))
}

/// The seeded workload of ``permap bench`` (10 targets, 10 occluders, 2 lights, 50 previous
/// poses in a 10 m room): its scene in ``dims`` dimensions and ``n`` candidates, as
/// ``(Scene, candidates)``.
#[pyfunction]
#[pyo3(signature = (n, dims = 2, seed = permap::testkit::workloads::STANDARD_SEED))]
pub fn standard_workload<'py>(
    py: Python<'py>,
    n: usize,
    dims: usize,
    seed: u64,
) -> PyResult<(PyScene, Bound<'py, PyArray2<f64>>)> {
    use permap::testkit::workloads::{standard_candidates, standard_scene};
    if dims != 2 && dims != 3 {
        return Err(value_error(format!("dims: {dims}; expected 2 or 3")));
    }
    let (scene, cands) = library(py, || {
        let scene = standard_scene(dims, seed);
        let cands = standard_candidates(&scene, n, seed);
        Ok((scene, cands))
    })?;
    let array = rows(py, &cands, dims);
    Ok((PyScene { inner: Arc::new(scene) }, array))
}
