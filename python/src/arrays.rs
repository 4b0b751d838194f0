//! NumPy inputs as a user passes them (any real dtype, views, lists) read into the library's types,
//! with errors naming the argument and the expected shape; and results out as new arrays.

use numpy::ndarray::{ArrayView2, ArrayViewD, Ix2};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn};
use permap::scene::{Vec3, Viewpoint};
use pyo3::prelude::*;
use pyo3::types::PyAnyMethods;
use rayon::prelude::*;

use crate::errors::value_error;

/// `obj` as a float64 array (converted from any real dtype; an f64 array or view is used as it
/// is, without a copy). `expected` describes the shape wanted, for errors.
pub fn float_array<'py>(obj: &Bound<'py, PyAny>, name: &str, expected: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let py = obj.py();
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(a.readonly());
    }
    let np = py.import("numpy")?;
    let array = np
        .call_method1("asarray", (obj,))
        .map_err(|e| value_error(format!("{name}: cannot be read as an array of numbers ({e}); expected {expected}")))?;
    let dtype = array.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        return Err(value_error(format!(
            "{name}: has dtype {}; expected real numbers (any float or integer dtype), {expected}",
            dtype.str()?
        )));
    }
    let converted = array.call_method1("astype", (np.getattr("float64")?,))?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>().map_err(PyErr::from)?.readonly())
}

/// The `(rows, columns)` of a 2D array, or an error naming `name` and the shape wanted.
pub fn shape_2d(a: &ArrayViewD<'_, f64>, name: &str, columns: usize, expected: &str) -> PyResult<usize> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != columns {
        return Err(value_error(format!("{name}: has shape {}; expected {expected}", shape_text(shape))));
    }
    if shape[0] == 0 {
        return Err(value_error(format!("{name}: is empty (shape {}); expected {expected} with N >= 1", shape_text(shape))));
    }
    Ok(shape[0])
}

/// A shape as NumPy prints it: `(4, 2)`, `(3,)`, `()`.
pub fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// The first non-finite entry of a `(N, C)` array, as (row, column, value).
fn first_non_finite(a: &ArrayView2<'_, f64>) -> Option<(usize, usize, f64)> {
    if let Some(flat) = a.as_slice() {
        let c = a.ncols();
        // Parts of the slice in parallel (a per-element parallel search costs more than the scan).
        const PART: usize = 1 << 15;
        let bad = |v: &f64| !v.is_finite();
        return flat.par_chunks(PART).position_first(|part| part.iter().any(bad)).map(|p| {
            let i = p * PART + flat[p * PART..].iter().position(bad).expect("the part holds one");
            (i / c, i % c, flat[i])
        });
    }
    a.outer_iter().enumerate().find_map(|(i, row)| row.iter().enumerate().find(|(_, v)| !v.is_finite()).map(|(j, v)| (i, j, *v)))
}

/// The columns of a viewpoint in a scene of `dims` dimensions.
pub fn pose_columns(dims: usize) -> (usize, &'static str) {
    if dims == 2 { (3, "x, y, heading") } else { (5, "x, y, z, yaw, pitch") }
}

/// A viewpoint from one row of `(N, 3)` (2D) or `(N, 5)` (3D) numbers.
fn viewpoint(r: &[f64]) -> Viewpoint {
    match *r {
        [x, y, heading] => Viewpoint::planar(x, y, heading),
        [x, y, z, yaw, pitch] => Viewpoint { position: Vec3::new(x, y, z), yaw, pitch },
        _ => unreachable!("rows have 3 or 5 columns"),
    }
}

/// Candidate viewpoints from a `(N, 3)` (2D: x, y, heading) or `(N, 5)` (3D: x, y, z, yaw,
/// pitch) array of finite numbers, into `out` (which keeps its memory: a loop that passes the same
/// vector touches no new pages). Runs without the GIL (the view is borrowed read-only); a
/// C-contiguous array is read as one slice.
pub fn viewpoints_into(a: &ArrayViewD<'_, f64>, dims: usize, name: &str, out: &mut Vec<Viewpoint>) -> PyResult<()> {
    out.clear();
    let (columns, names) = pose_columns(dims);
    let expected = format!("shape (N, {columns}) for a {dims}D scene ({names} per row)");
    shape_2d(a, name, columns, &expected)?;
    let a = a.view().into_dimensionality::<Ix2>().expect("checked to be 2D");
    if let Some((i, j, v)) = first_non_finite(&a) {
        return Err(value_error(format!(
            "{name}: row {i}, column {j} ({}) is {v}; expected finite numbers, {expected}",
            names.split(", ").nth(j).unwrap_or("?")
        )));
    }
    match a.as_slice() {
        Some(flat) => out.par_extend(flat.par_chunks_exact(columns).map(viewpoint)),
        None => out.extend(a.outer_iter().map(|r| viewpoint(&r.to_vec()))),
    }
    Ok(())
}

/// A finite vector of exactly `len` numbers (`what` describes them, for errors).
pub fn vector(obj: &Bound<'_, PyAny>, name: &str, len: usize, what: &str) -> PyResult<Vec<f64>> {
    let expected = format!("{len} numbers ({what})");
    let a = float_array(obj, name, &expected)?;
    let a = a.as_array();
    if a.shape() != [len] {
        return Err(value_error(format!("{name}: has shape {}; expected shape ({len},): {expected}", shape_text(a.shape()))));
    }
    if let Some(v) = a.iter().find(|v| !v.is_finite()) {
        return Err(value_error(format!("{name}: holds {v}; expected finite numbers, {expected}")));
    }
    Ok(a.iter().copied().collect())
}

/// One pose of a scene of `dims` dimensions: 3 numbers (2D) or 5 (3D).
pub fn pose(obj: &Bound<'_, PyAny>, dims: usize, name: &str) -> PyResult<Viewpoint> {
    let (columns, names) = pose_columns(dims);
    let v = vector(obj, name, columns, &format!("{names} of a {dims}D pose"))?;
    Ok(if dims == 2 {
        Viewpoint::planar(v[0], v[1], v[2])
    } else {
        Viewpoint { position: Vec3::new(v[0], v[1], v[2]), yaw: v[3], pitch: v[4] }
    })
}

/// Viewpoints as a `(N, 3)` or `(N, 5)` float64 array (the layout [`viewpoints`] reads).
pub fn viewpoint_rows(cands: &[Viewpoint], dims: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(cands.len() * if dims == 2 { 3 } else { 5 });
    for c in cands {
        if dims == 2 {
            out.extend([c.position.x, c.position.y, c.yaw]);
        } else {
            out.extend([c.position.x, c.position.y, c.position.z, c.yaw, c.pitch]);
        }
    }
    out
}
