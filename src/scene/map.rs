//! Occupancy maps (MAPS.md): the cells of a scene's map, which of them hide a target, and where a
//! robot may stand. The readers of map files live in `map_files`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use super::cells::Cell;
use super::cells::{BlockCells, CellStore};
use super::{Bounds, Vec3};
use crate::error::{PermapError, Result};

/// How unknown cells (and space outside the map) count: as walls (the default) or as free space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UnknownAs {
    #[default]
    Occupied,
    Free,
}

/// Where a map came from, kept so that a scene writes its `"map"` block back.
#[derive(Clone, Debug, PartialEq)]
pub enum MapSource {
    /// A ROS map_server YAML (2D).
    Occupancy { yaml: PathBuf },
    /// A `.npy` voxel grid (3D) with the origin and resolution the scene gave.
    Voxels { npy: PathBuf },
    /// A PLY point cloud (3D), voxelised at the map's resolution over the scene's bounds.
    Points { ply: PathBuf },
    /// An OctoMap file (3D, `.bt` or `.ot`), with the `occupied_thresh` the scene gave (`.ot` only).
    Octomap { file: PathBuf, occupied_thresh: Option<f64> },
    /// Built in code (the simulator's floor plans, tests); not written to JSON.
    Memory,
}

/// A regular grid of cells: `size = [nx, ny, nz]` (`nz = 1` in 2D), cell `(i, j, k)` covering
/// `[origin + (i, j, k)·resolution, + resolution)`, stored x fastest (`(k·ny + j)·nx + i`), with
/// `j = 0` at the *bottom* (smallest y). The cells are kept densely or, for maps read from
/// sparse files, in blocks allocated only where the map holds more than one state.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyMap {
    pub dims: usize,
    pub size: [usize; 3],
    pub origin: Vec3,
    pub resolution: f64,
    pub cells: CellStore,
    pub unknown: UnknownAs,
    pub source: MapSource,
}

impl OccupancyMap {
    /// A map from its cells; `size[2]` must be 1 in 2D and `origin.z` 0.
    pub fn new(dims: usize, size: [usize; 3], origin: Vec3, resolution: f64, cells: Vec<Cell>) -> Result<Self> {
        Self::checked(dims, size, origin, resolution, cells.len())?;
        Ok(OccupancyMap {
            dims,
            size,
            origin,
            resolution,
            cells: CellStore::Dense(cells),
            unknown: UnknownAs::Occupied,
            source: MapSource::Memory,
        })
    }

    /// A 3D map whose cells are kept in blocks (`cells` must cover `size`).
    pub fn from_blocks(size: [usize; 3], origin: Vec3, resolution: f64, cells: BlockCells) -> Result<Self> {
        let n = if cells.covers(size) { size.iter().product() } else { usize::MAX };
        Self::checked(3, size, origin, resolution, n)?;
        Ok(OccupancyMap {
            dims: 3,
            size,
            origin,
            resolution,
            cells: CellStore::Blocks(cells),
            unknown: UnknownAs::Occupied,
            source: MapSource::Memory,
        })
    }

    /// The same map with its cells kept densely (a byte per cell of its box).
    pub fn to_dense(&self) -> OccupancyMap {
        OccupancyMap { cells: CellStore::Dense(self.cells.to_dense()), ..self.clone() }
    }

    fn checked(dims: usize, size: [usize; 3], origin: Vec3, resolution: f64, cells: usize) -> Result<()> {
        let bad = |m: String| PermapError::InvalidRequest(format!("occupancy map: {m}"));
        if dims != 2 && dims != 3 {
            return Err(bad(format!("dims is {dims}; expected 2 or 3")));
        }
        if dims == 2 && (size[2] != 1 || origin.z != 0.0) {
            return Err(bad("a 2D map has one layer (nz = 1) at z = 0".into()));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(bad(format!("resolution {resolution} must be a finite number > 0")));
        }
        if !origin.iter().all(|x| x.is_finite()) {
            return Err(bad("the origin must be finite".into()));
        }
        let n = size.iter().try_fold(1usize, |acc, &s| acc.checked_mul(s));
        if size.contains(&0) || n != Some(cells) {
            return Err(bad(format!("size {size:?} does not match {cells} cells")));
        }
        Ok(())
    }

    /// The flat index of cell `(i, j, k)`.
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.size[1] + j) * self.size[0] + i
    }

    /// The cell `(i, j, k)` (which must be inside the map).
    pub fn cell(&self, i: usize, j: usize, k: usize) -> Cell {
        match &self.cells {
            CellStore::Dense(v) => v[self.index(i, j, k)],
            CellStore::Blocks(b) => *b.get(i, j, k),
        }
    }

    /// The cell holding `p`, or `None` outside the map (in 2D, z is ignored).
    pub fn cell_of(&self, p: &Vec3) -> Option<[usize; 3]> {
        let mut c = [0usize; 3];
        for a in 0..self.dims {
            let f = ((p[a] - self.origin[a]) / self.resolution).floor();
            if !(f >= 0.0 && f < self.size[a] as f64) {
                return None;
            }
            c[a] = f as usize;
        }
        Some(c)
    }

    /// The centre of cell `(i, j, k)` (z = 0 in 2D).
    pub fn cell_center(&self, i: usize, j: usize, k: usize) -> Vec3 {
        let r = self.resolution;
        let z = if self.dims == 3 { self.origin.z + (k as f64 + 0.5) * r } else { 0.0 };
        Vec3::new(self.origin.x + (i as f64 + 0.5) * r, self.origin.y + (j as f64 + 0.5) * r, z)
    }

    /// Whether a cell in this state hides what is behind it (occupied, or unknown counted as occupied).
    pub fn blocks(&self, cell: Cell) -> bool {
        match cell {
            Cell::Free => false,
            Cell::Occupied => true,
            Cell::Unknown => self.unknown == UnknownAs::Occupied,
        }
    }

    /// Whether `p` lies in a free cell (space outside the map is unknown, so never free).
    pub fn is_free_at(&self, p: &Vec3) -> bool {
        self.cell_of(p).is_some_and(|[i, j, k]| self.cell(i, j, k) == Cell::Free)
    }

    /// Whether every cell within `clearance` of `p` (and the one holding it) is free.
    pub fn is_free_within(&self, p: &Vec3, clearance: f64) -> bool {
        if !self.is_free_at(p) {
            return false;
        }
        if clearance <= 0.0 {
            return true;
        }
        let r = self.resolution;
        let mut lo = [0i64; 3];
        let mut hi = [0i64; 3];
        for a in 0..self.dims {
            lo[a] = ((p[a] - clearance - self.origin[a]) / r).floor() as i64;
            hi[a] = ((p[a] + clearance - self.origin[a]) / r).floor() as i64;
        }
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    let c = [i, j, k];
                    // The distance from p to the cell's box.
                    let mut d2 = 0.0;
                    for a in 0..self.dims {
                        let min = self.origin[a] + c[a] as f64 * r;
                        let gap = (min - p[a]).max(p[a] - (min + r)).max(0.0);
                        d2 += gap * gap;
                    }
                    if d2 >= clearance * clearance {
                        continue;
                    }
                    let inside = (0..self.dims).all(|a| c[a] >= 0 && (c[a] as usize) < self.size[a]);
                    if !inside || self.cell(i as usize, j as usize, k as usize) != Cell::Free {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// The box the map covers.
    pub fn extent(&self) -> Bounds {
        let mut max = self.origin;
        for a in 0..self.dims {
            max[a] += self.size[a] as f64 * self.resolution;
        }
        Bounds { min: self.origin, max }
    }

    /// The number of cells of the map's box.
    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }

    /// The bytes the cells take in memory (less than [`OccupancyMap::cell_count`] where they are
    /// kept in blocks).
    pub fn stored_bytes(&self) -> usize {
        self.cells.bytes()
    }
}
