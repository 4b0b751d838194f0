//! `permap.Scene`: a validated scene (SCENE.md), loaded from a file, JSON text or a dict.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::IntoPyArray;
use numpy::ndarray::ArrayD;
use permap::Scene;
use permap::scene::{Cell, UnknownAs};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::errors::{InternalError, SceneError, library};

/// A validated scene: targets (with their beliefs), occluders, lights, previous poses, factor
/// settings, the sensor and, when its JSON has one, a map. Immutable; one scene may be used by
/// several evaluators and threads at once.
///
/// Build one with ``Scene.load(path)``, ``Scene.from_json(text)`` or ``Scene.from_dict(d)``; a bad
/// scene raises ``permap.SceneError`` (a ``ValueError``) naming the source and the field, e.g.
/// ``<dict>: targets[0].position: has 3 components; a 2D scene expects 2``.
#[pyclass(module = "permap", name = "Scene", frozen)]
pub struct PyScene {
    pub inner: Arc<Scene>,
}

#[pymethods]
impl PyScene {
    /// Reads and validates a scene file (JSON); a map it names is read relative to the file.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
        let scene = library(py, || Scene::load(&path))?;
        Ok(PyScene { inner: Arc::new(scene) })
    }

    /// Parses and validates a scene from JSON text; ``source`` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, source = "<scene>"))]
    fn from_json(py: Python<'_>, text: &str, source: &str) -> PyResult<PyScene> {
        let scene = library(py, || Scene::from_json_str(text, source))?;
        Ok(PyScene { inner: Arc::new(scene) })
    }

    /// Validates a scene given as a dict with the JSON's structure (errors name ``<dict>``).
    #[staticmethod]
    fn from_dict(py: Python<'_>, d: &Bound<'_, PyAny>) -> PyResult<PyScene> {
        let json = py.import("json")?;
        let text: String = json
            .call_method1("dumps", (d,))
            .map_err(|e| SceneError::new_err(format!("<dict>: (root): cannot be written as JSON: {e}")))?
            .extract()?;
        PyScene::from_json(py, &text, "<dict>")
    }

    /// The scene as JSON text (every default spelt out); ``Scene.from_json`` reads it back.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// The scene as a dict (the parsed ``to_json()``); ``Scene.from_dict`` reads it back.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?.call_method1("loads", (self.inner.to_json(),))
    }

    /// 2 or 3.
    #[getter]
    fn dims(&self) -> usize {
        self.inner.dims
    }

    /// The number of targets.
    #[getter]
    fn n_targets(&self) -> usize {
        self.inner.targets.len()
    }

    /// The bounds as ``(min, max)``, each a tuple of ``dims`` numbers.
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let d = self.inner.dims;
        let b = self.inner.bounds;
        let min = PyTuple::new(py, b.min.iter().take(d).copied())?;
        let max = PyTuple::new(py, b.max.iter().take(d).copied())?;
        PyTuple::new(py, [min, max])
    }

    /// Whether the scene has a map (the ``"map"`` block of its JSON).
    #[getter]
    fn has_map(&self) -> bool {
        self.inner.map.is_some()
    }

    /// The map's cells and geometry, for every kind of map (``None`` without one): a dict with
    /// ``cells`` (``uint8``, shape ``(nz, ny, nx)`` in 3D and ``(ny, nx)`` in 2D, x fastest, row 0 at
    /// the smallest y; 0 free, 1 occupied, 255 unknown, the codes of a ``.npy`` voxel map),
    /// ``origin`` (the min corner of cell 0, ``dims`` numbers), ``resolution`` (metres per cell)
    /// and ``unknown`` (``"occupied"`` or ``"free"``: how unknown cells count). A map kept in
    /// blocks (an octomap) comes back dense: a byte per cell of its box.
    fn occupancy<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(map) = &self.inner.map else { return Ok(None) };
        let [nx, ny, nz] = map.size;
        let codes: Vec<u8> = py.detach(|| {
            map.cells
                .iter()
                .map(|c| match c {
                    Cell::Free => 0,
                    Cell::Occupied => 1,
                    Cell::Unknown => 255,
                })
                .collect()
        });
        let shape = if map.dims == 3 { vec![nz, ny, nx] } else { vec![ny, nx] };
        let cells = ArrayD::from_shape_vec(shape, codes).map_err(|e| InternalError::new_err(format!("occupancy: {e}")))?;
        let d = PyDict::new(py);
        d.set_item("cells", cells.into_pyarray(py))?;
        d.set_item("origin", map.origin.iter().take(map.dims).copied().collect::<Vec<f64>>())?;
        d.set_item("resolution", map.resolution)?;
        d.set_item("unknown", if map.unknown == UnknownAs::Occupied { "occupied" } else { "free" })?;
        Ok(Some(d))
    }

    fn __repr__(&self) -> String {
        let s = &self.inner;
        format!(
            "Scene(dims={}, targets={}, occluders={}, lights={}, previous_poses={}{})",
            s.dims,
            s.targets.len(),
            s.occluders.len(),
            s.lights.len(),
            s.previous_poses.len(),
            if s.map.is_some() { ", map" } else { "" }
        )
    }

    /// Pickled as its JSON (so scenes travel to Dask or multiprocessing workers); a scene with a
    /// map is refused, as its JSON does not carry the map's cells: load it in the worker.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let me = slf.get();
        if me.inner.map.is_some() {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "a Scene with a map cannot be pickled (its JSON does not carry the map); load it with Scene.load where it is used",
            ));
        }
        let from_json = slf.get_type().getattr("from_json")?;
        let args = PyTuple::new(py, [me.inner.to_json()])?;
        PyTuple::new(py, [from_json.into_any(), args.into_any()])
    }
}
