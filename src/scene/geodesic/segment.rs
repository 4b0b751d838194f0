//! Whether a straight segment touches only cells a robot may pass: the box of cells between its
//! ends (one cell wider) all passable, read from prefix counts, and otherwise the traversal of
//! the cells the segment touches (closed boxes: where it crosses a cell's edge or corner exactly,
//! every cell there). Shared by the geodesic field's paths and the straight moves of
//! [`super::StraightMoves`].

use super::grid_cells::{BlockedRows, Window};
use crate::scene::{OccupancyMap, Vec3};

/// Where a map's cells lie: cell `i` along axis `a` covers `origin[a] + [i, i + 1)·resolution`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lattice {
    pub dims: usize,
    pub origin: Vec3,
    pub resolution: f64,
}

impl Lattice {
    pub(super) fn of(map: &OccupancyMap) -> Lattice {
        Lattice { dims: map.dims, origin: map.origin, resolution: map.resolution }
    }
}

/// Whether the box of `window`'s cells between the cells of `a` and `b`, one cell wider on every
/// axis, is all passable (`blocked` the window's prefix counts): then so is every cell the
/// segment touches, since they lie in that box. `false` says only that the box is not clear.
pub(super) fn box_is_clear(map: &Lattice, blocked: &BlockedRows, window: &Window, a: &Vec3, b: &Vec3) -> bool {
    let lo = window.lo.map(|x| x as i64);
    let mut box_lo = [0i64; 3];
    let mut box_hi = [0i64; 3];
    for x in 0..map.dims {
        let ca = floor((a[x] - map.origin[x]) / map.resolution);
        let cb = floor((b[x] - map.origin[x]) / map.resolution);
        box_lo[x] = ca.min(cb).saturating_sub(1).saturating_sub(lo[x]);
        box_hi[x] = ca.max(cb).saturating_add(1).saturating_sub(lo[x]);
    }
    blocked.range_is_clear(box_lo, box_hi)
}

/// Whether `ok` holds for every cell (map coordinates, possibly outside the map) that the closed
/// segment from `a` to `b` touches. `room` may skip cells: where it gives a cell `D >= 3`, every
/// cell within `D − 1` cells of it (Chebyshev) must pass `ok` (a distance to the nearest cell that
/// does not, [`super::grid_cells::room_cells`]); the traversal then jumps to where the segment
/// leaves the box of cells within `D − 2`, whose touched cells are all within `D − 1`. A `room`
/// of 0 everywhere visits every cell.
pub(super) fn traversal_is_clear(
    map: &Lattice,
    a: &Vec3,
    b: &Vec3,
    ok: impl Fn([i64; 3]) -> bool,
    room: impl Fn([i64; 3]) -> u32,
) -> bool {
    let dims = map.dims;
    let res = map.resolution;
    let mut pa = [0.0f64; 3];
    let mut d = [0.0f64; 3];
    let mut end = [0i64; 3];
    for x in 0..dims {
        pa[x] = (a[x] - map.origin[x]) / res;
        let pb = (b[x] - map.origin[x]) / res;
        end[x] = floor(pb);
        d[x] = pb - pa[x];
    }
    let mut cell = [0i64; 3];
    for x in 0..dims {
        cell[x] = floor(pa[x]);
    }
    if !ok(cell) || !ok(end) {
        return false;
    }
    // The parameter the traversal (re)starts from: 0, or where a jump landed.
    let mut t0 = 0.0f64;
    'restart: loop {
        let mut step = [0i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for x in 0..dims {
            let p = pa[x] + t0 * d[x];
            cell[x] = floor(p);
            if d[x] > 0.0 {
                step[x] = 1;
                t_max[x] = t0 + ((cell[x] + 1) as f64 - p) / d[x];
                t_delta[x] = 1.0 / d[x];
            } else if d[x] < 0.0 {
                step[x] = -1;
                t_max[x] = t0 + (p - cell[x] as f64) / -d[x];
                t_delta[x] = -1.0 / d[x];
            }
        }
        let limit = (0..dims).map(|x| (end[x] - cell[x]).abs()).sum::<i64>() + 3;
        for _ in 0..limit {
            let t = t_max.iter().take(dims).copied().fold(f64::INFINITY, f64::min);
            if t > 1.0 + 1e-12 || cell == end {
                return true;
            }
            let r = room(cell);
            if r >= 3 {
                // Where the segment leaves the box of the cells within k = D − 2 of this one.
                let k = (r - 2) as f64;
                let mut exit = f64::INFINITY;
                for x in 0..dims {
                    if d[x] > 0.0 {
                        exit = exit.min((cell[x] as f64 + k + 1.0 - pa[x]) / d[x]);
                    } else if d[x] < 0.0 {
                        exit = exit.min((pa[x] - (cell[x] as f64 - k)) / -d[x]);
                    }
                }
                if exit >= 1.0 {
                    return true;
                }
                t0 = exit;
                continue 'restart;
            }
            let mut tied = [0usize; 3];
            let mut n_tied = 0;
            for x in (0..dims).filter(|&x| t_max[x] <= t + 1e-9) {
                tied[n_tied] = x;
                n_tied += 1;
            }
            let tied = &tied[..n_tied];
            // Every cell reached by stepping a non-empty subset of the tied axes.
            for mask in 1u32..(1 << tied.len()) {
                let mut c = cell;
                for (bit, &x) in tied.iter().enumerate() {
                    if mask & (1 << bit) != 0 {
                        c[x] += step[x];
                    }
                }
                if !ok(c) {
                    return false;
                }
            }
            for &x in tied {
                cell[x] += step[x];
                t_max[x] += t_delta[x];
            }
        }
        // More steps than the segment has cells (not reached): not shown clear.
        return false;
    }
}

/// `x.floor() as i64` (saturating, NaN to 0) without a call to libm's `floor`, which the baseline
/// x86-64 target makes for every `f64::floor`.
#[inline(always)]
pub(super) fn floor(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t.saturating_sub(1) } else { t }
}
