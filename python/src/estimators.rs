//! The estimators of MODEL.md with NumPy-visible state: `permap.Ekf` (the metric task's EKF with
//! `R·Ψ`) and `permap.CategoricalFusion` (the semantic task's fusion tempered by `α = 1/Ψ`).

use nalgebra::Matrix3;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use permap::model::ekf::{Ekf, RangeBearing};
use permap::model::{EstimatorKind, categorical};
use permap::scene::{SensorConfig, Vec3};
use pyo3::prelude::*;

use crate::arrays::{float_array, pose as read_pose, shape_text, vector};
use crate::errors::{guarded, to_py, value_error};
use crate::scene::PyScene;

/// Target `k` of `scene`, or an error naming `target`.
fn target_of(scene: &PyScene, k: usize) -> PyResult<&permap::scene::Target> {
    let n = scene.inner.targets.len();
    scene.inner.targets.get(k).ok_or_else(|| value_error(format!("target: {k} does not exist; the scene has {n} targets")))
}

/// A measurement with `dims` components (2D: range, azimuth; 3D: range, azimuth, elevation).
fn measurement(obj: &Bound<'_, PyAny>, dims: usize) -> PyResult<RangeBearing> {
    let what = if dims == 2 { "range, azimuth" } else { "range, azimuth, elevation" };
    let v = vector(obj, "z", dims, what)?;
    Ok(RangeBearing { range: v[0], azimuth: v[1], elevation: if dims == 3 { v[2] } else { 0.0 } })
}

/// An EKF for a static target seen by a range-bearing sensor (2D) or range-azimuth-elevation
/// sensor (3D), its measurement covariance inflated by Ψ (``R·Ψ``, Joseph-form update).
///
/// ``mean`` has 2 or 3 numbers (the dimension), ``covariance`` is ``(d, d)`` symmetric positive
/// definite; ``sigma_range`` (m) and ``sigma_bearing`` (rad) are the sensor's noise (defaults: the
/// paper's 0.3 and 0.1). ``update`` is the measurement update every ``update()`` call makes:
/// ``"iekf"`` (the iterated EKF, the default, as ``permap experiment``'s), ``"ekf"`` (the paper's
/// filter) or ``"ukf"`` (the unscented update). ``mean`` and ``covariance`` read as new NumPy arrays.
#[pyclass(module = "permap", name = "Ekf")]
pub struct PyEkf {
    ekf: Ekf,
    sensor: SensorConfig,
    kind: EstimatorKind,
}

/// The update named `update`, or a ValueError listing the valid names.
fn update_kind(update: &str) -> PyResult<EstimatorKind> {
    update.parse::<EstimatorKind>().map_err(|e| value_error(format!("update: {e}")))
}

#[pymethods]
impl PyEkf {
    #[new]
    #[pyo3(signature = (mean, covariance, sigma_range = 0.3, sigma_bearing = 0.1, update = "iekf"))]
    fn new(
        mean: &Bound<'_, PyAny>,
        covariance: &Bound<'_, PyAny>,
        sigma_range: f64,
        sigma_bearing: f64,
        update: &str,
    ) -> PyResult<PyEkf> {
        let kind = update_kind(update)?;
        let m = float_array(mean, "mean", "2 or 3 numbers")?;
        let m = m.as_array();
        let dims = match m.shape() {
            [2] => 2,
            [3] => 3,
            s => return Err(value_error(format!("mean: has shape {}; expected (2,) or (3,)", shape_text(s)))),
        };
        let c = float_array(covariance, "covariance", &format!("shape ({dims}, {dims})"))?;
        let c = c.as_array();
        if c.shape() != [dims, dims] {
            return Err(value_error(format!("covariance: has shape {}; expected ({dims}, {dims})", shape_text(c.shape()))));
        }
        let mut mean3 = Vec3::zeros();
        for i in 0..dims {
            mean3[i] = m[[i]];
        }
        let cov = Matrix3::from_fn(|i, j| if i < dims && j < dims { c[[i, j]] } else { 0.0 });
        let sensor = sensor_with(sigma_range, sigma_bearing)?;
        let ekf = Ekf::new(dims, mean3, cov).map_err(|e| match e {
            permap::PermapError::InvalidRequest(m) => value_error(m),
            other => to_py(other),
        })?;
        Ok(PyEkf { ekf, sensor, kind })
    }

    /// The EKF of target ``target`` of ``scene``: its position and covariance as the prior, the
    /// scene's sensor noise; ``update`` as in the constructor.
    #[staticmethod]
    #[pyo3(signature = (scene, target, update = "iekf"))]
    fn from_target(scene: &PyScene, target: usize, update: &str) -> PyResult<PyEkf> {
        let kind = update_kind(update)?;
        let t = target_of(scene, target)?;
        let ekf = Ekf::new(scene.inner.dims, t.position, t.covariance).map_err(to_py)?;
        Ok(PyEkf { ekf, sensor: scene.inner.sensor, kind })
    }

    /// The measurement update: ``"ekf"``, ``"iekf"`` or ``"ukf"``.
    #[getter]
    fn update_kind(&self) -> &'static str {
        self.kind.name()
    }

    /// 2 or 3.
    #[getter]
    fn dims(&self) -> usize {
        self.ekf.dims
    }

    /// The estimate, a new float64 array of shape ``(d,)``.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(self.ekf.mean.iter().take(self.ekf.dims).copied()).into_pyarray(py)
    }

    /// The covariance, a new float64 array of shape ``(d, d)``.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let d = self.ekf.dims;
        Array2::from_shape_fn((d, d), |(i, j)| self.ekf.covariance[(i, j)]).into_pyarray(py)
    }

    /// The measurement the estimate predicts from ``pose``: ``[range, azimuth]`` (2D) or
    /// ``[range, azimuth, elevation]`` (3D).
    fn predict<'py>(&self, py: Python<'py>, pose: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let view = read_pose(pose, self.ekf.dims, "pose")?;
        let z = self.ekf.predict_measurement(&view);
        Ok(Array1::from_iter([z.range, z.azimuth, z.elevation].into_iter().take(self.ekf.dims)).into_pyarray(py))
    }

    /// Fuses the measurement ``z`` (range, azimuth[, elevation]) taken from ``pose`` with the
    /// noise ``R·psi`` (``psi``: Ψ at the pose, finite and > 0), by the constructor's ``update``.
    /// On a numerical failure (the target at the sensor, a singular innovation covariance, an
    /// iteration that does not converge, sigma points without a positive definite covariance)
    /// raises ``permap.NumericalError`` and leaves the state as it was.
    #[pyo3(signature = (z, pose, psi = 1.0))]
    fn update(&mut self, z: &Bound<'_, PyAny>, pose: &Bound<'_, PyAny>, psi: f64) -> PyResult<()> {
        let dims = self.ekf.dims;
        let z = measurement(z, dims)?;
        let view = read_pose(pose, dims, "pose")?;
        if !(psi.is_finite() && psi > 0.0) {
            return Err(value_error(format!("psi: {psi}; expected a finite number > 0")));
        }
        guarded(|| self.ekf.update_with(self.kind, &view, &z, &self.sensor, psi).map_err(to_py))
    }

    fn __repr__(&self) -> String {
        let d = self.ekf.dims;
        format!("Ekf(mean={:?}, dims={d}, update={:?})", self.ekf.mean.iter().take(d).collect::<Vec<_>>(), self.kind.name())
    }
}

fn sensor_with(sigma_range: f64, sigma_bearing: f64) -> PyResult<SensorConfig> {
    for (name, v) in [("sigma_range", sigma_range), ("sigma_bearing", sigma_bearing)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(value_error(format!("{name}: {v}; expected a finite number > 0")));
        }
    }
    Ok(SensorConfig { sigma_range, sigma_bearing, ..SensorConfig::default() })
}

/// A class belief fused with detections tempered by Ψ: ``x_i ∝ x_i · z_i^(1/Ψ)`` (MODEL.md), in
/// log space so that it does not underflow.
///
/// ``belief`` is a vector of C >= 1 finite probabilities >= 0 (not all 0); it reads as a new NumPy
/// array.
#[pyclass(module = "permap", name = "CategoricalFusion")]
pub struct PyCategorical {
    belief: Vec<f64>,
}

fn check_belief(v: &[f64], name: &str) -> PyResult<()> {
    if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
        return Err(value_error(format!("{name}: holds {x}; expected finite probabilities >= 0")));
    }
    if !v.iter().any(|x| *x > 0.0) {
        return Err(value_error(format!("{name}: every class has probability 0")));
    }
    Ok(())
}

#[pymethods]
impl PyCategorical {
    #[new]
    fn new(belief: &Bound<'_, PyAny>) -> PyResult<PyCategorical> {
        let b = float_array(belief, "belief", "shape (C,)")?;
        let b = b.as_array();
        if b.ndim() != 1 || b.is_empty() {
            return Err(value_error(format!("belief: has shape {}; expected (C,) with C >= 1 classes", shape_text(b.shape()))));
        }
        let belief: Vec<f64> = b.iter().copied().collect();
        check_belief(&belief, "belief")?;
        Ok(PyCategorical { belief })
    }

    /// The fusion of target ``target``'s ``class_probs`` in ``scene``.
    #[staticmethod]
    fn from_target(scene: &PyScene, target: usize) -> PyResult<PyCategorical> {
        let t = target_of(scene, target)?;
        let belief = t.class_probs.clone().ok_or_else(|| value_error(format!("target: target {target} has no class_probs")))?;
        Ok(PyCategorical { belief })
    }

    /// The belief, a new float64 array of shape ``(C,)``.
    #[getter]
    fn belief<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.belief.clone().into_pyarray(py)
    }

    /// The Shannon entropy of the belief, in nats.
    #[getter]
    fn entropy(&self) -> f64 {
        categorical::entropy(&self.belief)
    }

    /// Fuses the detector's class probabilities ``z`` (shape ``(C,)``) with weight ``α = 1/psi``.
    /// ``pose`` (3 or 5 numbers) is checked but does not enter the fusion (MODEL.md's fusion
    /// depends on Ψ only); it is there so that both estimators are updated alike. On a numerical
    /// failure raises ``permap.NumericalError`` and leaves the belief as it was.
    #[pyo3(signature = (z, pose = None, psi = 1.0))]
    fn update(&mut self, z: &Bound<'_, PyAny>, pose: Option<&Bound<'_, PyAny>>, psi: f64) -> PyResult<()> {
        let c = self.belief.len();
        let z = vector(z, "z", c, &format!("the detector's probabilities of the {c} classes"))?;
        if let Some(p) = pose {
            let n = float_array(p, "pose", "3 or 5 numbers")?.as_array().len();
            read_pose(p, if n == 5 { 3 } else { 2 }, "pose")?;
        }
        if !(psi.is_finite() && psi > 0.0) {
            return Err(value_error(format!("psi: {psi}; expected a finite number > 0")));
        }
        self.belief = guarded(|| categorical::fuse(&self.belief, &z, 1.0 / psi).map_err(to_py))?;
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!("CategoricalFusion(belief={:?})", self.belief)
    }
}
