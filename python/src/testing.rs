//! `permap._permap._testing`: hooks for the package's own tests, in a private submodule (neither
//! `permap` nor its stub exports it): `panic` raises through the guard of every call as a Rust
//! panic would.

use pyo3::prelude::*;

use crate::errors;

/// Panics inside the guard of every call (with the GIL released), for the tests that check that a
/// Rust panic reaches Python as ``permap.InternalError``.
#[pyfunction]
fn panic(py: Python<'_>) -> PyResult<()> {
    errors::detached(py, || -> PyResult<()> { panic!("a deliberate panic (permap._testing.panic)") })
}

/// The submodule `_testing` of `parent`.
pub fn submodule<'py>(parent: &Bound<'py, PyModule>) -> PyResult<Bound<'py, PyModule>> {
    let m = PyModule::new(parent.py(), "_testing")?;
    m.add_function(wrap_pyfunction!(panic, &m)?)?;
    Ok(m)
}
