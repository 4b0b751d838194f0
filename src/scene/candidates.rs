//! Candidate viewpoints: the CSV format of SCENE.md (`x,y,heading` or `x,y,z,yaw,pitch`).

use std::path::Path;

use crate::error::{PermapError, Result};
use crate::scene::{Vec3, Viewpoint};

/// The header columns of a candidate file in `dims` dimensions.
pub fn columns(dims: usize) -> &'static [&'static str] {
    if dims == 2 { &["x", "y", "heading"] } else { &["x", "y", "z", "yaw", "pitch"] }
}

/// Reads a candidate file.
pub fn load(path: impl AsRef<Path>, dims: usize) -> Result<Vec<Viewpoint>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| PermapError::io(path, e))?;
    parse(&text, dims, &path.display().to_string())
}

/// Parses candidate CSV text; `source_name` names it in errors.
pub fn parse(text: &str, dims: usize, source_name: &str) -> Result<Vec<Viewpoint>> {
    let cols = columns(dims);
    let err = |row: usize, column: &str, message: String| PermapError::Candidates {
        source_name: source_name.to_string(),
        row,
        column: column.to_string(),
        message,
    };
    let mut reader = csv::ReaderBuilder::new().has_headers(true).flexible(true).trim(csv::Trim::All).from_reader(text.as_bytes());
    let header = reader.headers().map_err(|e| err(0, "header", e.to_string()))?.clone();
    let names: Vec<&str> = header.iter().collect();
    if names != cols {
        return Err(err(
            0,
            "header",
            format!("is `{}`; a {dims}D candidate file has the header `{}`", names.join(","), cols.join(",")),
        ));
    }
    let mut out = Vec::new();
    for (r, record) in reader.records().enumerate() {
        let row = r + 1;
        let record = record.map_err(|e| err(row, "-", e.to_string()))?;
        if record.len() > cols.len() {
            let column = format!("{} (extra)", cols.len() + 1);
            return Err(err(row, &column, format!("has {} cells; expected {} ({})", record.len(), cols.len(), cols.join(","))));
        }
        if record.len() < cols.len() {
            return Err(err(
                row,
                cols[record.len()],
                format!("is missing: the row has {} cells; expected {} ({})", record.len(), cols.len(), cols.join(",")),
            ));
        }
        let mut v = [0.0f64; 5];
        for (c, cell) in record.iter().enumerate() {
            let x: f64 = cell.parse().map_err(|_| err(row, cols[c], format!("`{cell}` is not a number")))?;
            if !x.is_finite() {
                return Err(err(row, cols[c], format!("`{cell}` is not a finite number")));
            }
            v[c] = x;
        }
        out.push(if dims == 2 {
            Viewpoint::planar(v[0], v[1], v[2])
        } else {
            Viewpoint { position: Vec3::new(v[0], v[1], v[2]), yaw: v[3], pitch: v[4] }
        });
    }
    Ok(out)
}

/// Writes candidates as CSV text in the format [`parse`] reads.
pub fn to_csv(candidates: &[Viewpoint], dims: usize) -> String {
    let mut s = columns(dims).join(",");
    s.push('\n');
    for c in candidates {
        let p = c.position;
        if dims == 2 {
            s.push_str(&format!("{},{},{}\n", p.x, p.y, c.yaw));
        } else {
            s.push_str(&format!("{},{},{},{},{}\n", p.x, p.y, p.z, c.yaw, c.pitch));
        }
    }
    s
}
