//! The extension module `permap._permap` behind the Python package `permap`: the library's public
//! API for NumPy users (no second implementation of any of its maths). One file per part:
//! [`errors`] (exceptions, the GIL-free and panic-free call guard), [`arrays`] (NumPy in and
//! out), [`scene`], [`evaluator`], [`planning`], [`estimators`], [`experiment`], [`log`] (the
//! measurement log) and [`calibrate`]; [`testing`] holds the hooks of the package's own tests.

mod arrays;
mod calibrate;
mod errors;
mod estimators;
mod evaluator;
mod experiment;
mod horizon_args;
mod log;
mod planning;
mod scene;
mod testing;

use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The GPU adapters wgpu sees, as dicts (``name``, ``backend``, ``device_type``, ``driver`` and
/// limits), as ``permap info`` lists them.
#[pyfunction]
fn adapters<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let list = errors::detached(py, || Ok(permap::list_adapters()))?;
    list.iter()
        .map(|a| {
            let d = PyDict::new(py);
            d.set_item("name", &a.name)?;
            d.set_item("backend", &a.backend)?;
            d.set_item("device_type", &a.device_type)?;
            d.set_item("driver", &a.driver)?;
            d.set_item("max_storage_buffer_binding_size", a.max_storage_buffer_binding_size)?;
            d.set_item("max_buffer_size", a.max_buffer_size)?;
            Ok(d)
        })
        .collect()
}

#[pymodule]
fn _permap(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SceneError", py.get_type::<errors::SceneError>())?;
    m.add("LogError", py.get_type::<errors::LogError>())?;
    m.add("GpuError", py.get_type::<errors::GpuError>())?;
    m.add("NoAdapterError", py.get_type::<errors::NoAdapterError>())?;
    m.add("NumericalError", py.get_type::<errors::NumericalError>())?;
    m.add("InternalError", py.get_type::<errors::InternalError>())?;
    m.add_class::<scene::PyScene>()?;
    m.add_class::<evaluator::PyEvaluator>()?;
    m.add_class::<estimators::PyEkf>()?;
    m.add_class::<estimators::PyCategorical>()?;
    m.add_class::<experiment::PyExperimentPart>()?;
    m.add_function(wrap_pyfunction!(planning::plan, m)?)?;
    m.add_function(wrap_pyfunction!(planning::sample_candidates, m)?)?;
    m.add_function(wrap_pyfunction!(planning::standard_workload, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::merge, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::_part_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(adapters, m)?)?;
    m.add_function(wrap_pyfunction!(log::read_log, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate::calibrate, m)?)?;
    m.add_submodule(&testing::submodule(m)?)?;
    Ok(())
}
