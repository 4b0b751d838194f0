//! `.npy` voxel grids (MAPS.md): shape `(nz, ny, nx)`, `bool` (true occupied) or `uint8` (0 free,
//! 255 unknown, anything else occupied), C order; origin and resolution come from the scene.

use std::path::Path;

use npyz::{DType, NpyFile, NpyHeader, Order, TypeChar};

use super::{cell_count, check_memory, read_file};
use crate::error::{PermapError, Result};
use crate::scene::{Cell, MapSource, OccupancyMap, Vec3};

/// Reads a voxel grid whose min corner is `origin` and whose voxels are `resolution` wide.
pub fn load_voxels(npy: impl AsRef<Path>, origin: Vec3, resolution: f64) -> Result<OccupancyMap> {
    let npy = npy.as_ref();
    let bytes = read_file(npy, "(file)")?;
    let mut map = voxels_from_bytes(&bytes, npy, origin, resolution)?;
    map.source = MapSource::Voxels { npy: npy.to_path_buf() };
    Ok(map)
}

/// Reads a voxel grid from the bytes of a `.npy` file (`file` names it in errors).
pub fn voxels_from_bytes(bytes: &[u8], file: &Path, origin: Vec3, resolution: f64) -> Result<OccupancyMap> {
    let err = |key: &str, msg: String| PermapError::map(file, key, msg);
    // The preamble: where the header starts and how long it says it is.
    let header = match *bytes {
        [0x93, b'N', b'U', b'M', b'P', b'Y', 1, _, a, b, ..] => Some((10, u16::from_le_bytes([a, b]) as usize)),
        [0x93, b'N', b'U', b'M', b'P', b'Y', 2 | 3, _, a, b, c, d, ..] => Some((12, u32::from_le_bytes([a, b, c, d]) as usize)),
        _ => None,
    };
    if let Some((at, len)) = header {
        // npyz allocates the header length it reads (up to 4 GiB in versions 2 and 3) before
        // reading the header: a length beyond the file is refused first.
        if at == 12 && len > bytes.len() - 12 {
            return Err(err("(header)", format!("claims a header of {len} bytes; the file holds {}", bytes.len())));
        }
        // npyz's parser of the header's Python literal backtracks exponentially in the depth of
        // nested brackets (a header of `{{{{{{{{{{{` took minutes); a voxel header nests three at
        // most (the dict, the shape's tuple), so deeper ones are refused first.
        let (mut depth, mut deepest) = (0i64, 0i64);
        for &b in &bytes[at..(at + len).min(bytes.len())] {
            match b {
                b'{' | b'[' | b'(' => depth += 1,
                b'}' | b']' | b')' => depth -= 1,
                _ => {}
            }
            deepest = deepest.max(depth);
        }
        if deepest > MAX_HEADER_NESTING {
            return Err(err(
                "(header)",
                format!(
                    "nests brackets {deepest} deep; a voxel header is a dict with a shape tuple (at most {MAX_HEADER_NESTING})"
                ),
            ));
        }
    }
    // Reading the header advances `data` to the first value.
    let mut data: &[u8] = bytes;
    let header = NpyHeader::from_reader(&mut data).map_err(|e| err("(header)", format!("is not a readable .npy header: {e}")))?;
    let shape = header.shape().to_vec();
    if shape.len() != 3 {
        return Err(err("shape", format!("{shape:?} has {} axes; expected 3, (nz, ny, nx)", shape.len())));
    }
    if header.order() == Order::Fortran {
        return Err(err("fortran_order", "is True; expected a C-order array (np.ascontiguousarray)".into()));
    }
    let kind = match header.dtype() {
        DType::Plain(t) if t.size_field() == 1 && t.type_char() == TypeChar::Bool => Kind::Bool,
        DType::Plain(t) if t.size_field() == 1 && t.type_char() == TypeChar::Uint => Kind::U8,
        other => return Err(err("descr", format!("{} is not a voxel type; expected bool or uint8", other.descr()))),
    };
    let n = cell_count(&shape, file, "shape")?;
    check_memory(n as u128, file, "shape", &format!("a {shape:?} voxel grid"))?;
    // The header's shape must match the data before anything is allocated for it.
    if data.len() != n {
        let why = if data.len() < n { "the file is truncated" } else { "the header's shape is wrong" };
        return Err(err("(data)", format!("holds {} bytes; the shape {shape:?} needs {n} ({why})", data.len())));
    }
    let npy = NpyFile::with_header(header, data);
    let cells: Vec<Cell> = match kind {
        Kind::Bool => npy
            .into_vec::<bool>()
            .map_err(|e| err("(data)", format!("cannot be read: {e}")))?
            .into_iter()
            .map(|b| if b { Cell::Occupied } else { Cell::Free })
            .collect(),
        Kind::U8 => npy
            .into_vec::<u8>()
            .map_err(|e| err("(data)", format!("cannot be read: {e}")))?
            .into_iter()
            .map(|v| match v {
                0 => Cell::Free,
                255 => Cell::Unknown,
                _ => Cell::Occupied,
            })
            .collect(),
    };
    let size = [shape[2] as usize, shape[1] as usize, shape[0] as usize];
    OccupancyMap::new(3, size, origin, resolution, cells).map_err(|e| err("(file)", e.to_string()))
}

/// The deepest nesting of brackets a voxel header may have: a structured dtype's list of tuples
/// inside the dict (which is refused later, naming its `descr`).
const MAX_HEADER_NESTING: i64 = 3;

#[derive(Clone, Copy)]
enum Kind {
    Bool,
    U8,
}
