//! Dense evaluation grids over a scene's bounds, and which target(s) a grid shows.

use crate::error::{PermapError, Result};
use crate::scene::{Bounds, Scene, Vec3};

/// A regular grid of `nx × ny × nz` cells over a box; values sit at the cell centres, x fastest.
/// A 2D grid has `nz = 1` and `z = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub dims: usize,
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    pub bounds: Bounds,
}

impl Grid {
    /// A grid over `bounds` with the given cell counts (`nz` is ignored and 1 in 2D).
    pub fn new(dims: usize, bounds: Bounds, nx: usize, ny: usize, nz: usize) -> Result<Grid> {
        let nz = if dims == 2 { 1 } else { nz };
        if nx == 0 || ny == 0 || nz == 0 {
            return Err(PermapError::InvalidRequest(format!("grid of {nx} x {ny} x {nz} cells: every count must be at least 1")));
        }
        if nx.checked_mul(ny).and_then(|n| n.checked_mul(nz)).is_none() {
            return Err(PermapError::InvalidRequest(format!("grid of {nx} x {ny} x {nz} cells: too many cells to count")));
        }
        Ok(Grid { dims, nx, ny, nz, bounds })
    }

    /// A grid over the scene's bounds with `resolution` cells along its longest side and square
    /// (cubic) cells.
    pub fn for_scene(scene: &Scene, resolution: usize) -> Result<Grid> {
        if resolution == 0 {
            return Err(PermapError::InvalidRequest("resolution must be at least 1".into()));
        }
        let size = scene.bounds.max - scene.bounds.min;
        let longest = (0..scene.dims).map(|i| size[i]).fold(0.0, f64::max);
        let cells = |i: usize| ((size[i] / longest * resolution as f64).round() as usize).max(1);
        Grid::new(scene.dims, scene.bounds, cells(0), cells(1), if scene.dims == 3 { cells(2) } else { 1 })
    }

    /// The number of cells.
    pub fn cell_count(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// The size of one cell along each axis (z is 0 in 2D).
    pub fn spacing(&self) -> Vec3 {
        let s = self.bounds.max - self.bounds.min;
        Vec3::new(s.x / self.nx as f64, s.y / self.ny as f64, if self.dims == 3 { s.z / self.nz as f64 } else { 0.0 })
    }

    /// The centre of cell `index` (x fastest, then y, then z).
    pub fn cell_centre(&self, index: usize) -> Vec3 {
        let i = index % self.nx;
        let j = (index / self.nx) % self.ny;
        let k = index / (self.nx * self.ny);
        let h = self.spacing();
        let mut p = self.bounds.min + Vec3::new((i as f64 + 0.5) * h.x, (j as f64 + 0.5) * h.y, (k as f64 + 0.5) * h.z);
        if self.dims == 2 {
            p.z = 0.0;
        }
        p
    }
}
