//! The measurement log (docs/design/LOG.md) from Python: `read_log`, read and checked by the
//! library's reader.

use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::errors;

/// Reads a measurement log (JSON Lines, docs/design/LOG.md) and returns its measurements as a
/// list of dicts in file order, each the measurement line with ``scene`` replaced by the scene it
/// names (a dict in SCENE.md's format, one object shared by its measurements). A bad line raises
/// ``permap.SceneError`` naming the file, the line and the field.
#[pyfunction]
pub fn read_log<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyList>> {
    let text = errors::library(py, || {
        let log = permap::calibrate::MeasurementLog::load(&path)?;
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
