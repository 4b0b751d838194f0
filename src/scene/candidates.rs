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
    let mut reader = CandidateReader::open(path, dims)?;
    let mut out = Vec::new();
    while reader.read_into(usize::MAX, &mut out)? > 0 {}
    Ok(out)
}

/// Parses candidate CSV text; `source_name` names it in errors.
pub fn parse(text: &str, dims: usize, source_name: &str) -> Result<Vec<Viewpoint>> {
    let mut reader = CandidateReader::new(text.as_bytes(), dims, source_name)?;
    let mut out = Vec::new();
    while reader.read_into(usize::MAX, &mut out)? > 0 {}
    Ok(out)
}

/// Reads a candidate file part by part, so that a file of any size takes constant memory; errors
/// name the row as counted from the start of the file.
pub struct CandidateReader<R> {
    reader: csv::Reader<R>,
    dims: usize,
    source_name: String,
    /// Data rows read so far.
    rows: usize,
}

impl CandidateReader<std::io::BufReader<std::fs::File>> {
    /// Opens a candidate file and checks its header.
    pub fn open(path: impl AsRef<Path>, dims: usize) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| PermapError::io(path, e))?;
        CandidateReader::new(std::io::BufReader::new(file), dims, &path.display().to_string())
    }
}

impl<R: std::io::Read> CandidateReader<R> {
    /// A reader of candidate CSV from `input` (named `source_name` in errors); checks the header.
    pub fn new(input: R, dims: usize, source_name: &str) -> Result<Self> {
        let reader = csv::ReaderBuilder::new().has_headers(true).flexible(true).trim(csv::Trim::All).from_reader(input);
        let mut this = CandidateReader { reader, dims, source_name: source_name.to_string(), rows: 0 };
        let cols = columns(dims);
        let header = match this.reader.headers() {
            Ok(h) => h.clone(),
            Err(e) => return Err(this.err(0, "header", e.to_string())),
        };
        let names: Vec<&str> = header.iter().collect();
        if names != cols {
            return Err(this.err(
                0,
                "header",
                format!("is `{}`; a {dims}D candidate file has the header `{}`", names.join(","), cols.join(",")),
            ));
        }
        Ok(this)
    }

    /// Data rows read so far.
    pub fn rows_read(&self) -> usize {
        self.rows
    }

    fn err(&self, row: usize, column: &str, message: String) -> PermapError {
        PermapError::Candidates { source_name: self.source_name.clone(), row, column: column.to_string(), message }
    }

    /// Appends up to `most` more candidates to `out`; returns how many (0 at the end of the file).
    pub fn read_into(&mut self, most: usize, out: &mut Vec<Viewpoint>) -> Result<usize> {
        let (dims, cols) = (self.dims, columns(self.dims));
        let mut record = csv::StringRecord::new();
        let mut n = 0;
        while n < most {
            let row = self.rows + 1;
            match self.reader.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => return Err(self.err(row, "-", e.to_string())),
            }
            if record.len() > cols.len() {
                let column = format!("{} (extra)", cols.len() + 1);
                return Err(self.err(
                    row,
                    &column,
                    format!("has {} cells; expected {} ({})", record.len(), cols.len(), cols.join(",")),
                ));
            }
            if record.len() < cols.len() {
                return Err(self.err(
                    row,
                    cols[record.len()],
                    format!("is missing: the row has {} cells; expected {} ({})", record.len(), cols.len(), cols.join(",")),
                ));
            }
            let mut v = [0.0f64; 5];
            for (c, cell) in record.iter().enumerate() {
                let x: f64 = cell.parse().map_err(|_| self.err(row, cols[c], format!("`{cell}` is not a number")))?;
                if !x.is_finite() {
                    return Err(self.err(row, cols[c], format!("`{cell}` is not a finite number")));
                }
                v[c] = x;
            }
            out.push(if dims == 2 {
                Viewpoint::planar(v[0], v[1], v[2])
            } else {
                Viewpoint { position: Vec3::new(v[0], v[1], v[2]), yaw: v[3], pitch: v[4] }
            });
            self.rows = row;
            n += 1;
        }
        Ok(n)
    }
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
