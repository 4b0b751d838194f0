//! The Python exceptions, the mapping of the library's errors onto them, and the guard that runs a
//! call without the GIL and turns a panic into an exception.

use std::panic::{AssertUnwindSafe, catch_unwind};

use permap::PermapError;
use pyo3::exceptions::{
    PyArithmeticError, PyFileNotFoundError, PyIsADirectoryError, PyMemoryError, PyOSError, PyPermissionError, PyRuntimeError,
    PyValueError,
};
use pyo3::prelude::*;

pyo3::create_exception!(
    permap,
    SceneError,
    PyValueError,
    "A scene (or its map) that is malformed or inconsistent; the message names the source and the field, as the CLI's does."
);
pyo3::create_exception!(
    permap,
    LogError,
    PyValueError,
    "A measurement log (docs/design/LOG.md) that is malformed, or a scene line in it; the message names the log, the line and the field."
);
pyo3::create_exception!(
    permap,
    GpuError,
    PyRuntimeError,
    "A failure on the GPU (a wgpu error, a lost device, a request the device cannot hold)."
);
pyo3::create_exception!(permap, NoAdapterError, GpuError, "backend=\"gpu\" with no GPU adapter.");
pyo3::create_exception!(
    permap,
    NumericalError,
    PyArithmeticError,
    "A numerical failure in an estimator (a singular innovation covariance, a belief with no mass left); the state is left as it was."
);
pyo3::create_exception!(
    permap,
    InternalError,
    PyRuntimeError,
    "A bug in permap (a Rust panic, caught before it reached Python); please report it with the message."
);

/// The Python exception for a library error.
pub fn to_py(e: PermapError) -> PyErr {
    let text = e.to_string();
    match e {
        PermapError::Scene { .. } | PermapError::Map { .. } | PermapError::Candidates { .. } => SceneError::new_err(text),
        PermapError::Log { .. } => LogError::new_err(text),
        PermapError::InvalidRequest(message) => PyValueError::new_err(message),
        PermapError::NoAdapter(_) => NoAdapterError::new_err(text),
        PermapError::Gpu(_) | PermapError::DoesNotFit(_) => GpuError::new_err(text),
        PermapError::OutOfMemory(_) => PyMemoryError::new_err(text),
        PermapError::Numerical(_) => NumericalError::new_err(text),
        PermapError::Io { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(text),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(text),
            std::io::ErrorKind::IsADirectory => PyIsADirectoryError::new_err(text),
            _ => PyOSError::new_err(text),
        },
        _ => PyRuntimeError::new_err(text),
    }
}

/// The Python exception for an error met while reading a measurement log: a bad scene line is a bad
/// log, so it raises [`LogError`] too (its message names the log and the line). A map file that a
/// scene line names keeps its own error ([`SceneError`], naming the map file).
pub fn log_to_py(e: PermapError) -> PyErr {
    match e {
        PermapError::Scene { .. } => LogError::new_err(e.to_string()),
        other => to_py(other),
    }
}

/// An error raised by the binding itself (bad arguments): the message names the argument.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// The exception for a panic's payload.
fn panic_error(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let message = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    InternalError::new_err(format!("internal error in permap (please report it): {message}"))
}

/// Runs `f` with the GIL released (other Python threads run meanwhile); a library error becomes
/// its exception and a panic an [`InternalError`], so that no panic reaches Python.
pub fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> PyResult<T> + Send) -> PyResult<T> {
    py.detach(|| catch_unwind(AssertUnwindSafe(f))).unwrap_or_else(|payload| Err(panic_error(payload)))
}

/// [`detached`] for a library call.
pub fn library<T: Send>(py: Python<'_>, f: impl FnOnce() -> permap::Result<T> + Send) -> PyResult<T> {
    detached(py, || f().map_err(to_py))
}

/// Runs `f` with the GIL held (short calls), a panic becoming an [`InternalError`].
pub fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| Err(panic_error(payload)))
}
