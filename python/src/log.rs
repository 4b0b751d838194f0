//! The measurement log (docs/design/LOG.md) from Python: `read_log`, read and checked by the
//! library's reader; a bad log raises `permap.LogError`.

use std::path::Path;

use permap::calibrate::MeasurementLog;
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::errors::{self, log_to_py};

/// Where a log comes from: a file, or its text (read with `source` naming it in errors and map
/// files resolved from the working directory).
pub enum LogSource<'a> {
    File(&'a Path),
    Text { text: &'a str, source: &'a str },
}

impl LogSource<'_> {
    /// The log, read and checked by the library's reader (errors: `permap.LogError` for the log
    /// and its scene lines).
    pub fn read(&self) -> PyResult<MeasurementLog> {
        let log = match self {
            LogSource::File(path) => MeasurementLog::load(path),
            LogSource::Text { text, source } => MeasurementLog::read(text.as_bytes(), source, Path::new(".")),
        };
        log.map_err(log_to_py)
    }
}

/// Reads a measurement log (JSON Lines, docs/design/LOG.md) and returns its measurements as a
/// list of dicts in file order, each the measurement line with ``scene`` replaced by the scene it
/// names (a dict in SCENE.md's format, one object shared by its measurements). A bad line raises
/// ``permap.LogError`` naming the file, the line and the field.
#[pyfunction]
pub fn read_log<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyList>> {
    let text = errors::detached(py, || {
        let log = LogSource::File(&path).read()?;
        let mut scenes = serde_json::Map::new();
        let mut lines = Vec::with_capacity(log.measurements.len());
        for m in &log.measurements {
            if !scenes.contains_key(&m.scene_id) {
                let scene: serde_json::Value = serde_json::from_str(&m.scene.to_json()).expect("a scene writes valid JSON");
                scenes.insert(m.scene_id.clone(), scene);
            }
            lines.push(m.to_json());
        }
        Ok(serde_json::json!({ "scenes": scenes, "measurements": lines }).to_string())
    })?;
    let parsed = py.import("json")?.call_method1("loads", (text,))?;
    let scenes = parsed.get_item("scenes")?;
    let list = parsed.get_item("measurements")?.cast_into::<PyList>().map_err(PyErr::from)?;
    for item in list.iter() {
        let id = item.get_item("scene")?;
        item.set_item("scene", scenes.get_item(id)?)?;
    }
    Ok(list)
}
