//! PLY point clouds (MAPS.md): `x y z` float or double vertex properties, ASCII or binary, voxelised
//! at a resolution over a box; a voxel holding a point is occupied, every other free.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{ElementDef, Encoding, Header, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType};

use super::{cell_count, check_memory};
use crate::error::{PermapError, Result};
use crate::scene::{Bounds, Cell, MapSource, OccupancyMap, Vec3};

/// A voxelised point cloud and what became of its points.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelisedPoints {
    pub map: OccupancyMap,
    /// The vertices the file holds.
    pub points: u64,
    /// Those outside the box (or not finite), left out of the map.
    pub outside: u64,
}

/// Reads a PLY file and voxelises its vertices at `resolution` over `bounds` (3D).
pub fn load_points(ply: impl AsRef<Path>, bounds: &Bounds, resolution: f64) -> Result<VoxelisedPoints> {
    let ply = ply.as_ref();
    let meta = std::fs::metadata(ply).map_err(|e| PermapError::map(ply, "(file)", format!("cannot be read: {e}")))?;
    if !meta.is_file() {
        return Err(PermapError::map(ply, "(file)", "is not a regular file"));
    }
    let file = std::fs::File::open(ply).map_err(|e| PermapError::map(ply, "(file)", format!("cannot be read: {e}")))?;
    let mut out = points_from_reader(file, ply, bounds, resolution)?;
    out.map.source = MapSource::Points { ply: ply.to_path_buf() };
    Ok(out)
}

/// Voxelises the vertices of a PLY stream (`file` names it in errors); the stream is read once,
/// point by point, so a cloud of any size takes only the map's memory.
pub fn points_from_reader(input: impl Read, file: &Path, bounds: &Bounds, resolution: f64) -> Result<VoxelisedPoints> {
    let err = |key: &str, msg: String| PermapError::map(file, key, msg);
    let grid = VoxelGrid::new(bounds, resolution, file)?;

    let mut reader = Reader::new(BufReader::new(input));
    let header = Parser::<Ignored>::new()
        .read_header(&mut reader)
        .map_err(|e| err("(header)", format!("is not a readable PLY header: {}", one_line(&e.to_string()))))?;
    let vertex = header
        .elements
        .get("vertex")
        .ok_or_else(|| err("vertex", "is missing; expected an element vertex with x, y, z".into()))?;
    for axis in ["x", "y", "z"] {
        match vertex.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(ScalarType::Float | ScalarType::Double)) => {}
            Some(t) => return Err(err(&format!("vertex.{axis}"), format!("is {t:?}; expected float or double"))),
            None => return Err(err(&format!("vertex.{axis}"), "is missing; expected a float or double property".into())),
        }
    }

    check_memory(grid.cells as u128, file, "(file)", &format!("a {:?} voxel grid", grid.size))?;
    let mut cells = vec![Cell::Free; grid.cells];
    let (mut points, mut outside) = (0u64, 0u64);
    // Elements come in header order: those before the vertices are read and dropped, those after
    // are not read at all.
    for (name, def) in &header.elements {
        if name == "vertex" {
            let mut put = |p: Point| {
                points += 1;
                match grid.index(&Vec3::new(p.x, p.y, p.z)) {
                    Some(i) => cells[i] = Cell::Occupied,
                    None => outside += 1,
                }
            };
            read_element::<Point>(reader.get_mut(), &header, def, &mut put)
                .map_err(|e| err("vertex", format!("cannot be read: {}", one_line(&e))))?;
            break;
        }
        read_element::<Ignored>(reader.get_mut(), &header, def, &mut |_| {})
            .map_err(|e| err(name, format!("cannot be read: {}", one_line(&e))))?;
    }
    let map = OccupancyMap::new(3, grid.size, bounds.min, resolution, cells).map_err(|e| err("(file)", e.to_string()))?;
    Ok(VoxelisedPoints { map, points, outside })
}

/// Reads the `def.count` elements of one kind, handing each to `each`.
fn read_element<E: PropertyAccess>(
    input: &mut impl BufRead,
    header: &Header,
    def: &ElementDef,
    each: &mut impl FnMut(E),
) -> std::result::Result<(), String> {
    // A binary element without properties takes no bytes: any count of them reads as nothing.
    if def.properties.is_empty() && header.encoding != Encoding::Ascii {
        return Ok(());
    }
    let parser = Parser::<E>::new();
    let mut line = String::new();
    for i in 0..def.count {
        let e = match header.encoding {
            Encoding::Ascii => {
                line.clear();
                if input.read_line(&mut line).map_err(|e| format!("element {i}: {e}"))? == 0 {
                    return Err(format!("the file ends after {i} of {} elements", def.count));
                }
                parser.read_ascii_element(&line, def)
            }
            Encoding::BinaryLittleEndian => parser.read_little_endian_element(input, def),
            Encoding::BinaryBigEndian => parser.read_big_endian_element(input, def),
        };
        each(e.map_err(|e| format!("element {i}: {e}"))?);
    }
    Ok(())
}

/// The PLY parser's multi-line message on one line.
fn one_line(message: &str) -> String {
    message.split(['\n', '\t']).map(str::trim).filter(|s| !s.is_empty()).collect::<Vec<_>>().join("; ")
}

/// The voxels of a box: `size` cells from `bounds.min`, the last one holding `bounds.max`.
struct VoxelGrid {
    min: Vec3,
    max: Vec3,
    resolution: f64,
    size: [usize; 3],
    cells: usize,
}

impl VoxelGrid {
    fn new(bounds: &Bounds, resolution: f64, file: &Path) -> Result<Self> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(PermapError::map(file, "(file)", format!("the resolution {resolution} is not a finite number > 0")));
        }
        let mut size = [0u64; 3];
        for (a, n) in size.iter_mut().enumerate() {
            let span = (bounds.max[a] - bounds.min[a]) / resolution;
            if !(span.is_finite() && span > 0.0) {
                return Err(PermapError::map(
                    file,
                    "(file)",
                    format!("the bounds {:?} .. {:?} are not a box", bounds.min.as_slice(), bounds.max.as_slice()),
                ));
            }
            // A span a hair above a whole number of voxels is that number (rounding in the division).
            *n = ((span - 1e-9 * span.max(1.0)).ceil().max(1.0)).min(u64::MAX as f64) as u64;
        }
        let cells = cell_count(&size, file, "(file)")?;
        Ok(VoxelGrid {
            min: bounds.min,
            max: bounds.max,
            resolution,
            size: [size[0] as usize, size[1] as usize, size[2] as usize],
            cells,
        })
    }

    /// The flat index of the voxel holding `p`, or `None` outside the box (inclusive) or not finite.
    fn index(&self, p: &Vec3) -> Option<usize> {
        let mut c = [0usize; 3];
        for a in 0..3 {
            if !(p[a] >= self.min[a] && p[a] <= self.max[a]) {
                return None;
            }
            c[a] = (((p[a] - self.min[a]) / self.resolution).floor() as usize).min(self.size[a] - 1);
        }
        Some((c[2] * self.size[1] + c[1]) * self.size[0] + c[0])
    }
}

/// A vertex's position.
#[derive(Default)]
struct Point {
    x: f64,
    y: f64,
    z: f64,
}

impl PropertyAccess for Point {
    fn new() -> Self {
        Point::default()
    }

    fn set_float(&mut self, name: &str, value: f32) -> PropertyAccessResult {
        self.set_double(name, value as f64)
    }

    fn set_double(&mut self, name: &str, value: f64) -> PropertyAccessResult {
        match name {
            "x" => self.x = value,
            "y" => self.y = value,
            "z" => self.z = value,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }
}

/// An element whose properties are all dropped.
struct Ignored;

impl PropertyAccess for Ignored {
    fn new() -> Self {
        Ignored
    }
}
