//! `permap.Evaluator`: ln Ψ, Ψ, utilities, the best candidate and grids of ln Ψ from NumPy, on the
//! path the library's evaluator chooses; every call runs without the GIL.

use std::sync::{Mutex, MutexGuard, PoisonError};

use numpy::ndarray::{Array2, ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn};
use permap::{BackendChoice, Evaluator, Grid, Reduction, TargetSelection, Task};
use pyo3::prelude::*;

use crate::arrays::{float_array, viewpoints_into};
use crate::errors::{detached, library, to_py, value_error};
use crate::scene::PyScene;

/// Parses a name (`backend`, `task`, `reduce`...) with the library's parser; the error names the
/// argument.
pub fn parse<T: std::str::FromStr<Err = permap::PermapError>>(text: &str, name: &str) -> PyResult<T> {
    text.parse::<T>().map_err(|e| match e {
        permap::PermapError::InvalidRequest(m) => value_error(format!("{name}: {m}")),
        other => to_py(other),
    })
}

/// Computes perceptual maps and utilities on one path, keeping its GPU device, pipelines and
/// buffers across calls.
///
/// ``backend`` is ``"auto"`` (a GPU adapter when there is one, else the fast CPU path; small
/// candidate sets and software adapters run on the CPU), ``"gpu"`` (an error without an
/// adapter), ``"cpu"`` (the fast multi-core ``f32`` path) or ``"reference"`` (the slow ``f64``
/// model). Candidates are ``(N, 3)`` arrays (2D: x, y, heading) or ``(N, 5)`` (3D: x, y, z, yaw,
/// pitch) of any real dtype, views and lists included; the evaluator keeps the memory of the largest
/// candidate set it was given for the next call. Calls release the GIL; one evaluator may be shared
/// by threads (its calls then run one at a time).
#[pyclass(module = "permap", name = "Evaluator", frozen)]
pub struct PyEvaluator {
    inner: Mutex<State>,
    choice: BackendChoice,
}

/// What one evaluator keeps across calls: the library's evaluator (device, pipelines, buffers)
/// and the candidates of the last call, whose memory the next call reuses.
pub struct State {
    pub ev: Evaluator,
    cands: Vec<permap::Viewpoint>,
}

impl std::ops::Deref for State {
    type Target = Evaluator;
    fn deref(&self) -> &Evaluator {
        &self.ev
    }
}

impl std::ops::DerefMut for State {
    fn deref_mut(&mut self) -> &mut Evaluator {
        &mut self.ev
    }
}

impl PyEvaluator {
    /// The evaluator, whatever a panic in an earlier call left (no request keeps state in it
    /// that a later one relies on).
    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn open(py: Python<'_>, backend: &str) -> PyResult<PyEvaluator> {
        let choice: BackendChoice = parse(backend, "backend")?;
        let ev = library(py, || Evaluator::new(choice))?;
        Ok(PyEvaluator { inner: Mutex::new(State { ev, cands: Vec::new() }), choice })
    }

    /// Candidates of `scene` read from `candidates` and `run` on them, without the GIL.
    fn with_candidates<T: Send>(
        &self,
        py: Python<'_>,
        scene: &PyScene,
        candidates: &Bound<'_, PyAny>,
        run: impl FnOnce(&mut Evaluator, &permap::Scene, &[permap::Viewpoint]) -> permap::Result<T> + Send,
    ) -> PyResult<T> {
        let scene = scene.inner.clone();
        let (columns, _) = crate::arrays::pose_columns(scene.dims);
        let array = float_array(candidates, "candidates", &format!("shape (N, {columns}) for a {}D scene", scene.dims))?;
        let view = array.as_array();
        detached(py, || {
            let mut state = self.lock();
            let State { ev, cands } = &mut *state;
            viewpoints_into(&view, scene.dims, "candidates", cands)?;
            run(ev, &scene, cands).map_err(to_py)
        })
    }
}

#[pymethods]
impl PyEvaluator {
    #[new]
    #[pyo3(signature = (backend = "auto"))]
    fn new(py: Python<'_>, backend: &str) -> PyResult<PyEvaluator> {
        PyEvaluator::open(py, backend)
    }

    /// The path in use: ``"gpu"`` (an adapter is open; under ``"auto"`` small candidate sets still
    /// run on the CPU), ``"cpu"`` or ``"reference"``.
    #[getter]
    fn backend(&self) -> &'static str {
        self.lock().backend().name()
    }

    /// The backend asked for: ``"auto"``, ``"gpu"``, ``"cpu"`` or ``"reference"``.
    #[getter]
    pub fn requested(&self) -> &'static str {
        self.choice.name()
    }

    /// What runs, as the CLI prints it, e.g. ``cpu: fast path (avx2), 2 threads``.
    fn describe(&self) -> String {
        self.lock().describe()
    }

    /// Under ``"auto"``: the GPU failures this evaluator recovered from on the fast CPU path.
    #[getter]
    fn fallbacks(&self) -> Vec<String> {
        self.lock().fallbacks().to_vec()
    }

    /// Limits the memory one request may take to ``limit`` bytes (``None``: what the machine
    /// has); a larger request raises ``MemoryError`` before anything is allocated.
    #[pyo3(signature = (limit))]
    fn set_memory_limit(&self, limit: Option<u64>) {
        self.lock().set_memory_limit(limit);
    }

    /// ln Ψ of every (candidate, target) pair: a float64 array of shape ``(N, T)``.
    fn log_psi<'py>(
        &self,
        py: Python<'py>,
        scene: &PyScene,
        candidates: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.psi_pairs(py, scene, candidates, false)
    }

    /// Ψ of every (candidate, target) pair (``exp`` of ``log_psi``): float64, shape ``(N, T)``.
    fn psi<'py>(&self, py: Python<'py>, scene: &PyScene, candidates: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.psi_pairs(py, scene, candidates, true)
    }

    /// The utility of every candidate for ``task`` (``"metric"`` or ``"semantic"``): float64, ``(N,)``.
    #[pyo3(signature = (scene, candidates, task = "metric"))]
    fn utility<'py>(
        &self,
        py: Python<'py>,
        scene: &PyScene,
        candidates: &Bound<'py, PyAny>,
        task: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let task: Task = parse(task, "task")?;
        let values = self.with_candidates(py, scene, candidates, |ev, scene, cands| {
            let u = ev.utilities(scene, cands, task)?;
            Ok(u.into_iter().map(f64::from).collect::<Vec<f64>>())
        })?;
        Ok(values.into_pyarray(py))
    }

    /// The candidate with the largest utility (ties: the lowest index) as ``(index, utility)``.
    #[pyo3(signature = (scene, candidates, task = "metric"))]
    fn best(&self, py: Python<'_>, scene: &PyScene, candidates: &Bound<'_, PyAny>, task: &str) -> PyResult<(usize, f64)> {
        let task: Task = parse(task, "task")?;
        let best = self.with_candidates(py, scene, candidates, |ev, scene, cands| ev.best(scene, cands, task))?;
        Ok((best.index, best.utility))
    }

    /// ln Ψ at the cell centres of a grid over the scene's bounds with ``resolution`` cells along
    /// its longest side (default 400 in 2D, 160 in 3D, as ``permap map``): the array that
    /// ``permap map --log --values`` writes, shape ``(ny, nx)`` (2D) or ``(nz, ny, nx)`` (3D).
    /// ``target`` picks one target; otherwise ``reduce`` (``"min"``, ``"max"`` or ``"mean"``, the
    /// last as ln of the mean of Ψ) combines them; with neither, a one-target scene shows its
    /// target and others the mean, as ``permap map`` does.
    #[pyo3(signature = (scene, resolution = None, target = None, reduce = None))]
    fn log_psi_grid<'py>(
        &self,
        py: Python<'py>,
        scene: &PyScene,
        resolution: Option<usize>,
        target: Option<usize>,
        reduce: Option<&str>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let scene = scene.inner.clone();
        let selection = match (target, reduce) {
            (Some(_), Some(_)) => return Err(value_error("target and reduce: give one of them, not both")),
            (Some(k), None) => TargetSelection::Target(k),
            (None, Some(r)) => TargetSelection::Reduce(parse::<Reduction>(r, "reduce")?),
            (None, None) if scene.targets.len() == 1 => TargetSelection::Target(0),
            (None, None) => TargetSelection::Reduce(Reduction::Mean),
        };
        let resolution = resolution.unwrap_or(if scene.dims == 3 { 160 } else { 400 });
        let values = library(py, || {
            let grid = Grid::for_scene(&scene, resolution)?;
            let values = self.lock().log_psi_grid(&scene, &grid, selection)?;
            let shape = if scene.dims == 2 { vec![grid.ny, grid.nx] } else { vec![grid.nz, grid.ny, grid.nx] };
            let values: Vec<f64> = values.into_iter().map(f64::from).collect();
            Ok(ArrayD::from_shape_vec(IxDyn(&shape), values).expect("the grid's cell count"))
        })?;
        Ok(values.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Evaluator(backend={:?}) # {}", self.choice.name(), self.lock().describe())
    }
}

impl PyEvaluator {
    fn psi_pairs<'py>(
        &self,
        py: Python<'py>,
        scene: &PyScene,
        candidates: &Bound<'py, PyAny>,
        exp: bool,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let targets = scene.inner.targets.len();
        let values = self.with_candidates(py, scene, candidates, |ev, scene, cands| {
            let l = ev.log_psi_candidates(scene, cands)?;
            let values: Vec<f64> =
                if exp { l.into_iter().map(|v| (v as f64).exp()).collect() } else { l.into_iter().map(f64::from).collect() };
            Ok(Array2::from_shape_vec((cands.len(), targets), values).expect("one value per (candidate, target) pair"))
        })?;
        Ok(values.into_pyarray(py))
    }
}
