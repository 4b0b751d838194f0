//! The grid under the geodesic field: the moves between cell centres and the cells they touch,
//! the clearance mask of passable cells, and the window of cells a field covers.

use crate::scene::OccupancyMap;

/// A move between cell centres: its offset, its length in cells, and the cells (offsets) other than
/// its two ends that its segment touches.
#[derive(Clone, Debug)]
pub(super) struct Move {
    pub offset: [i64; 3],
    pub length: f64,
    pub touches: Vec<[i64; 3]>,
}

/// The moves of the graph in `dims` dimensions: 2D the 8 neighbours and 8 knight moves, 3D the 26
/// neighbours (made once per process).
pub(super) fn moves(dims: usize) -> &'static [Move] {
    static PLANAR: std::sync::OnceLock<Vec<Move>> = std::sync::OnceLock::new();
    static SPATIAL: std::sync::OnceLock<Vec<Move>> = std::sync::OnceLock::new();
    let cell = if dims == 3 { &SPATIAL } else { &PLANAR };
    cell.get_or_init(|| make_moves(dims))
}

fn make_moves(dims: usize) -> Vec<Move> {
    let mut out = Vec::new();
    let range = |a: usize| if a < dims { -2i64..=2 } else { 0..=0 };
    for dk in range(2) {
        for dj in range(1) {
            for di in range(0) {
                let o = [di, dj, dk];
                let big = o.iter().filter(|x| x.abs() == 2).count();
                let small = o.iter().filter(|x| x.abs() == 1).count();
                let keep = if dims == 2 { (big == 0 && small > 0) || (big == 1 && small == 1) } else { big == 0 && small > 0 };
                if !keep {
                    continue;
                }
                out.push(Move { offset: o, length: ((di * di + dj * dj + dk * dk) as f64).sqrt(), touches: touched(dims, o) });
            }
        }
    }
    out
}

/// The cells (offsets, other than `0` and `o`) whose closed box the segment between the centres of
/// cell `0` and cell `o` touches.
pub(super) fn touched(dims: usize, o: [i64; 3]) -> Vec<[i64; 3]> {
    let mut out = Vec::new();
    let lo = |a: usize| o[a].min(0);
    let hi = |a: usize| o[a].max(0);
    for k in lo(2)..=hi(2) {
        for j in lo(1)..=hi(1) {
            for i in lo(0)..=hi(0) {
                let c = [i, j, k];
                if c == [0, 0, 0] || c == o {
                    continue;
                }
                // The segment 0.5 + t·o (cell units) against the closed box [c, c + 1] (slabs).
                let (mut t0, mut t1) = (0.0f64, 1.0f64);
                for a in 0..dims {
                    let (min, max) = (c[a] as f64, c[a] as f64 + 1.0);
                    let d = o[a] as f64;
                    if d == 0.0 {
                        if 0.5 < min || 0.5 > max {
                            t0 = 2.0;
                        }
                        continue;
                    }
                    let (ta, tb) = ((min - 0.5) / d, (max - 0.5) / d);
                    t0 = t0.max(ta.min(tb));
                    t1 = t1.min(ta.max(tb));
                }
                if t0 <= t1 + 1e-12 {
                    out.push(c);
                }
            }
        }
    }
    out
}

/// How many cells the clearance stencil of [`passable_cells`] reaches from a cell's centre.
pub(super) fn stencil_radius(clearance: f64, resolution: f64) -> usize {
    if clearance <= 0.0 { 0 } else { (clearance / resolution + 0.5).ceil() as usize + 1 }
}

/// The cells of `window` a robot may pass through with `clearance`: free, with every cell whose
/// box lies within `clearance` of its centre free (and inside the window, so a cell within the
/// stencil's radius of the window's edge may be wrongly impassable: the window is cut wide enough
/// for those cells to be beyond the budget). Indexed as the window's own cells (x fastest).
pub(super) fn passable_cells(map: &OccupancyMap, clearance: f64, window: &Window) -> Vec<bool> {
    let [nx, ny, nz] = window.size;
    let mut free = vec![false; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            let row = map.index(window.lo[0], window.lo[1] + j, window.lo[2] + k);
            for i in 0..nx {
                free[(k * ny + j) * nx + i] = map.cells[row + i] == crate::scene::Cell::Free;
            }
        }
    }
    if clearance <= 0.0 {
        return free;
    }
    // The stencil, row by row: for each (dj, dk), the largest |di| whose box is within the clearance.
    let reach = |d: i64| (d.abs() as f64 - 0.5).max(0.0) * map.resolution;
    let r = stencil_radius(clearance, map.resolution) as i64;
    let layers = if map.dims == 3 { r } else { 0 };
    let mut rows: Vec<(i64, i64, i64)> = Vec::new();
    for dk in -layers..=layers {
        for dj in -r..=r {
            let base = reach(dj).powi(2) + reach(dk).powi(2);
            if base >= clearance * clearance {
                continue;
            }
            let mut w = 0;
            while reach(w + 1).powi(2) + base < clearance * clearance {
                w += 1;
            }
            rows.push((dj, dk, w));
        }
    }
    // Prefix counts of the cells that are not free, per row (x fastest).
    let mut prefix = vec![0u32; (nx + 1) * ny * nz];
    for row in 0..ny * nz {
        let p = &mut prefix[row * (nx + 1)..(row + 1) * (nx + 1)];
        for i in 0..nx {
            p[i + 1] = p[i] + u32::from(!free[row * nx + i]);
        }
    }
    let mut out = vec![false; free.len()];
    for k in 0..nz as i64 {
        for j in 0..ny as i64 {
            for i in 0..nx as i64 {
                let idx = ((k as usize * ny) + j as usize) * nx + i as usize;
                if !free[idx] {
                    continue;
                }
                out[idx] = rows.iter().all(|&(dj, dk, w)| {
                    let (jj, kk) = (j + dj, k + dk);
                    if jj < 0 || jj >= ny as i64 || kk < 0 || kk >= nz as i64 || i - w < 0 || i + w >= nx as i64 {
                        return false;
                    }
                    let p = &prefix[(kk as usize * ny + jj as usize) * (nx + 1)..];
                    p[(i + w + 1) as usize] == p[(i - w) as usize]
                });
            }
        }
    }
    out
}

/// The box of a map's cells a field looks at: `size` cells from the cell `lo`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Window {
    pub lo: [usize; 3],
    pub size: [usize; 3],
}

impl Window {
    /// The cells within `half` cells of cell `c` on every axis, clipped to the map.
    pub(super) fn around(map: &OccupancyMap, c: [usize; 3], half: usize) -> Window {
        let lo = c.map(|x| x.saturating_sub(half));
        let size = std::array::from_fn(|a| c[a].saturating_add(half).saturating_add(1).min(map.size[a]) - lo[a]);
        Window { lo, size }
    }
}

/// Prefix counts of a window's cells that are not passable, row by row (x fastest), for asking
/// whether a box of cells is all passable in a few reads.
#[derive(Clone, Debug)]
pub(super) struct BlockedRows {
    size: [usize; 3],
    prefix: Vec<u32>,
}

impl BlockedRows {
    pub(super) fn of(passable: &[bool], size: [usize; 3]) -> BlockedRows {
        let nx = size[0];
        let rows = size[1] * size[2];
        let mut prefix = vec![0u32; (nx + 1) * rows];
        for row in 0..rows {
            let p = &mut prefix[row * (nx + 1)..(row + 1) * (nx + 1)];
            for i in 0..nx {
                p[i + 1] = p[i] + u32::from(!passable[row * nx + i]);
            }
        }
        BlockedRows { size, prefix }
    }

    /// Whether every cell from `lo` to `hi` (window coordinates, both included) is passable; a box
    /// reaching outside the window is not.
    pub(super) fn range_is_clear(&self, lo: [i64; 3], hi: [i64; 3]) -> bool {
        let [nx, ny, nz] = self.size;
        let size = [nx as i64, ny as i64, nz as i64];
        if (0..3).any(|a| lo[a] < 0 || hi[a] >= size[a] || lo[a] > hi[a]) {
            return false;
        }
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                let row = (k as usize * ny + j as usize) * (nx + 1);
                if self.prefix[row + hi[0] as usize + 1] != self.prefix[row + lo[0] as usize] {
                    return false;
                }
            }
        }
        true
    }
}

/// Per cell of a window (x fastest), the Chebyshev distance in cells to the nearest cell that is
/// not passable, cells outside the window counting as not passable (so 0 on those that are not,
/// 1 on the window's edge), at most 255: every cell within `D − 1` cells of a cell at `D` is
/// passable. Two raster passes over the 8 (2D) or 26 (3D) neighbours, exact for this metric.
pub(super) fn room_cells(passable: &[bool], size: [usize; 3]) -> Vec<u8> {
    let [nx, ny, nz] = size.map(|n| n as i64);
    let mut room: Vec<u8> = passable.iter().map(|&p| if p { u8::MAX } else { 0 }).collect();
    let index = |i: i64, j: i64, k: i64| ((k * ny + j) * nx + i) as usize;
    let layers = if nz > 1 { 1 } else { 0 };
    let before: Vec<[i64; 3]> = (-layers..=layers)
        .flat_map(|dk| (-1..=1).flat_map(move |dj| (-1..=1).map(move |di| [di, dj, dk])))
        .filter(|o| (o[2], o[1], o[0]) < (0, 0, 0))
        .collect();
    let mut pass = |order: &mut dyn Iterator<Item = (i64, i64, i64)>, sign: i64| {
        for (i, j, k) in order {
            let c = index(i, j, k);
            if room[c] == 0 {
                continue;
            }
            let mut best = room[c];
            for o in &before {
                let (ni, nj, nk) = (i + sign * o[0], j + sign * o[1], k + sign * o[2]);
                let n = if ni < 0 || nj < 0 || nk < 0 || ni >= nx || nj >= ny || nk >= nz { 0 } else { room[index(ni, nj, nk)] };
                best = best.min(n.saturating_add(1));
            }
            room[c] = best;
        }
    };
    let forward = (0..nz).flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| (i, j, k))));
    pass(&mut forward.into_iter(), 1);
    let backward = (0..nz).rev().flat_map(|k| (0..ny).rev().flat_map(move |j| (0..nx).rev().map(move |i| (i, j, k))));
    pass(&mut backward.into_iter(), -1);
    room
}
