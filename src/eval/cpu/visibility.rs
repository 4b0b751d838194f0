//! Twin of `shaders/visibility.wgsl`: the hidden fraction `h` of a target from a block of points,
//! by an exact grid traversal (Amanatides & Woo) of the map's clearance field (0: a blocking cell), in `f32` cell units.

#![allow(clippy::needless_range_loop)]

use super::lanes::{F, LANES, Lanes};
use super::maths::sin_cos_f32;
use crate::eval::block_packing::UNIFORM_CLEARANCE;
use crate::eval::layout::{MapParams, MapTarget};
use crate::eval::packing::PackedMap;

/// Twin of `cell_clearance`: the clearance of cell `c` (0 where it blocks; outside the map 0 where
/// the outside blocks, else 1: no jumps there), from the dense field or the blocked one.
#[inline(always)]
fn cell_clearance(map: &PackedMap, c: [i32; 3]) -> i32 {
    FieldReader::new(map).room(c).0
}

/// Twin of `cell_room`, as a traversal reads it: the clearance of a cell and whether the cell lies
/// in a block of the blocked field without a blocking cell (which a ray may cross whole), keeping
/// where the block last read lies in the field (a ray visits several cells of a block in a row).
struct FieldReader<'a> {
    words: &'a [u32],
    size: [u32; 3],
    blocks: bool,
    /// The clearance outside the map.
    outside: i32,
    /// Blocks along x and y.
    grid: [u32; 2],
    /// The block last read (`i32::MIN`: none yet), and its word of the table.
    block: [i32; 3],
    entry: u32,
}

impl<'a> FieldReader<'a> {
    #[inline(always)]
    fn new(map: &'a PackedMap) -> FieldReader<'a> {
        let s = map.params.size;
        FieldReader {
            words: &map.clearance,
            size: s,
            blocks: map.params.blocks != 0,
            outside: if map.params.outside_blocks != 0 { 0 } else { 1 },
            grid: [(s[0] + 7) >> 3, (s[1] + 7) >> 3],
            block: [i32::MIN; 3],
            entry: 0,
        }
    }

    #[inline(always)]
    fn room(&mut self, c: [i32; 3]) -> (i32, bool) {
        let s = self.size;
        let inside = (0..3).all(|a| c[a] >= 0 && (c[a] as u32) < s[a]);
        if !inside {
            return (self.outside, false);
        }
        let u = c.map(|x| x as u32);
        let i = if self.blocks {
            let block = c.map(|x| x >> 3);
            if block != self.block {
                let [bx, by] = self.grid;
                self.block = block;
                self.entry = self.words[(((u[2] >> 3) * by + (u[1] >> 3)) * bx + (u[0] >> 3)) as usize];
            }
            let entry = self.entry;
            if entry & UNIFORM_CLEARANCE != 0 {
                let clear = (entry & 0xff) as i32;
                return (clear, clear > 0);
            }
            let table = (self.grid[0] * self.grid[1] * ((s[2] + 7) >> 3)) as usize;
            let local = (((u[2] & 7) << 6) | ((u[1] & 7) << 3) | (u[0] & 7)) as usize;
            (table + entry as usize * 128) * 4 + local
        } else {
            ((u[2] * s[1] + u[1]) * s[0] + u[0]) as usize
        };
        (((self.words[i >> 2] >> (8 * (i & 3))) & 0xff) as i32, false)
    }

    /// Twin of `free_block`: whether block `b` (block coordinates) lies in the blocked field and
    /// holds no blocking cell.
    #[inline(always)]
    fn free_block(&self, b: [i32; 3]) -> bool {
        let grid = [self.grid[0], self.grid[1], (self.size[2] + 7) >> 3];
        if !(0..3).all(|a| b[a] >= 0 && (b[a] as u32) < grid[a]) {
            return false;
        }
        let entry = self.words[((b[2] as u32 * grid[1] + b[1] as u32) * grid[0] + b[0] as u32) as usize];
        entry & UNIFORM_CLEARANCE != 0 && entry & 0xff != 0
    }
}

/// The next boundary crossed along one axis, as a ray parameter (`BIG` for an axis it never crosses).
#[inline(always)]
fn next_crossing(cell: i32, step: i32, p: f32, inv: f32) -> f32 {
    if step == 0 { BIG } else { ((cell + (step > 0) as i32) as f32 - p) * inv }
}

const BIG: f32 = 3.0e38;

/// A block without a blocking cell whose clearance is below this is crossed with the run of such
/// blocks the ray enters after it (a larger clearance jumps farther than a block).
const CROSS_BELOW: i32 = 10;

/// The smallest clearance a ray jumps from (a jump from 2 would be under a cell of travel).
const JUMP_FROM: i32 = 3;

/// Cells of `f32` rounding kept between a clearance jump's landing and the room the field proves.
const JUMP_MARGIN: f32 = 0.05;

/// Twin of `ray_cell_at`: puts the traversal at the ray parameter `t`, `cell` the cell of
/// `p + t·d` and `t_max` the ray parameters at which the ray leaves it along each axis.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ray_cell_at(
    axes: usize,
    p: &[f32; 3],
    d: &[f32; 3],
    step: &[i32; 3],
    inv: &[f32; 3],
    t: f32,
    cell: &mut [i32; 3],
    t_max: &mut [f32; 3],
) {
    for a in 0..axes {
        cell[a] = (p[a] + d[a] * t).floor() as i32;
        t_max[a] = next_crossing(cell[a], step[a], p[a], inv[a]);
    }
}

/// Twin of `ray_blocked`: whether the segment from `p` to `s` (cells), from the ray parameter
/// `t_start` on (the cells before it are known to be free), passes through a blocking cell that
/// does not belong to the target `t`. The cells are those of an exact traversal; runs of cells
/// that the clearance field proves free are jumped over.
#[inline(always)]
fn ray_blocked<const D3: bool>(map: &PackedMap, p: [f32; 3], s: [f32; 3], t: &MapTarget, t_start: f32) -> bool {
    let axes = if D3 { 3 } else { 2 };
    let mut cell = [0i32; 3];
    let mut end = [0i32; 3];
    let mut step = [0i32; 3];
    let mut d = [0.0f32; 3];
    let mut inv = [0.0f32; 3];
    let mut t_max = [BIG; 3];
    let mut d_max = 0.0f32;
    for a in 0..axes {
        end[a] = s[a].floor() as i32;
        d[a] = s[a] - p[a];
        d_max = d_max.max(d[a].abs());
        step[a] = (d[a] > 0.0) as i32 - (d[a] < 0.0) as i32;
        inv[a] = if d[a] != 0.0 { 1.0 / d[a] } else { 0.0 };
    }
    ray_cell_at(axes, &p, &d, &step, &inv, t_start, &mut cell, &mut t_max);
    let reach = t.radius + map.params.reach_extra;
    let reach2 = reach * reach;
    // The ray parameter at which the current cell was entered (or a point of it reached).
    let mut t_cell = t_start;
    // The block last crossed whole (a landing that rounds back into it steps on from there); -1:
    // none (a block without blocking cells lies inside the map).
    let mut crossed = [-1i32; 3];
    // The ray parameter of the last landing: a landing that rounds back into a block of the run
    // before it (whose crossing would land there again) steps on from there.
    let mut t_landed = -1.0f32;
    let mut field = FieldReader::new(map);
    loop {
        let (clear, free_block) = field.room(cell);
        let block = cell.map(|x| x >> 3);
        if clear < CROSS_BELOW && free_block && block != crossed {
            // A run of blocks without a blocking cell (this one and those the ray enters next
            // while they have none): land half a cell of travel before the ray leaves the last
            // (in its last cell, unless the ray barely enters it or, far from the origin, f32
            // rounds a near-parallel ray's landing across the exit face: MAPS.md), and look at
            // that cell as any other.
            let mut run = block;
            let t_exit = loop {
                let mut t_face = [BIG; 3];
                for a in 0..axes {
                    if step[a] != 0 {
                        let face = (run[a] + (step[a] > 0) as i32) << 3;
                        t_face[a] = (face as f32 - p[a]) * inv[a];
                    }
                }
                let t_exit = t_face[0].min(t_face[1]).min(t_face[2]);
                if t_exit >= 1.0 {
                    return false;
                }
                // The block entered next (ties: x, then y, then z, as for cells).
                let x_first = t_face[0] <= t_face[1] && t_face[0] <= t_face[2];
                let y_first = !x_first && t_face[1] <= t_face[2];
                let first = [x_first, y_first, !x_first && !y_first];
                let next = std::array::from_fn(|a| run[a] + step[a] * first[a] as i32);
                if !field.free_block(next) {
                    break t_exit;
                }
                run = next;
            };
            let t_land = t_exit - 0.5 / d_max;
            if t_land > t_cell && t_land > t_landed {
                crossed = run;
                t_landed = t_land;
                t_cell = t_land;
                ray_cell_at(axes, &p, &d, &step, &inv, t_land, &mut cell, &mut t_max);
                continue;
            }
        }
        // In a cell of clearance D every cell within D - 1 (max-norm) is free, and the point at
        // t_cell lies in this cell: jump D - 1 cells of travel on, less JUMP_MARGIN for rounding,
        // which lands within D - 1 of this cell.
        if clear >= JUMP_FROM {
            let t_jump = t_cell + (clear as f32 - 1.0 - JUMP_MARGIN) / d_max;
            if t_jump >= 1.0 {
                return false;
            }
            ray_cell_at(axes, &p, &d, &step, &inv, t_jump, &mut cell, &mut t_max);
        } else if clear == 0 {
            let dx = cell[0] as f32 + 0.5 - t.position[0];
            let dy = cell[1] as f32 + 0.5 - t.position[1];
            let dz = if D3 { cell[2] as f32 + 0.5 - t.position[2] } else { 0.0 };
            if dx * dx + dy * dy + dz * dz > reach2 {
                return true;
            }
        }
        if (0..axes).all(|a| cell[a] == end[a]) {
            return false;
        }
        // The axis crossed first (ties: x, then y, then z, as the reference), chosen without a
        // branch and the state updated without indexing by it (which keeps it in registers).
        let x_first = t_max[0] <= t_max[1] && t_max[0] <= t_max[2];
        let y_first = !x_first && t_max[1] <= t_max[2];
        let first = [x_first, y_first, !x_first && !y_first];
        t_cell = t_max[0].min(t_max[1]).min(t_max[2]);
        if t_cell >= 1.0 {
            return false;
        }
        for a in 0..axes {
            cell[a] += step[a] * first[a] as i32;
            let next = next_crossing(cell[a], step[a], p[a], inv[a]);
            t_max[a] = if first[a] { next } else { t_max[a] };
        }
    }
}

/// Twin of `free_prefix`: a ray parameter up to which every ray from `p` to a point within
/// `spread` cells of `c` is proven free by the clearance field (1: all of them, to their ends),
/// found by jumping along the ray to `c`, from `tau_start` (proven already), while the fan of rays
/// fits in the free room.
#[inline(always)]
fn free_prefix<const D3: bool>(map: &PackedMap, p: [f32; 3], c: [f32; 3], spread: f32, tau_start: f32) -> f32 {
    let axes = if D3 { 3 } else { 2 };
    let mut d = [0.0f32; 3];
    let mut d_max = 0.0f32;
    for a in 0..axes {
        d[a] = c[a] - p[a];
        d_max = d_max.max(d[a].abs());
    }
    let mut tau = tau_start;
    loop {
        let mut cell = [0i32; 3];
        for a in 0..axes {
            cell[a] = (p[a] + d[a] * tau).floor() as i32;
        }
        // Every cell within `room` (max-norm) of this one is free; a ray's point at parameter
        // tau + delta is within tau_end * spread + delta * d_max of this point.
        let room = (cell_clearance(map, cell) - 1) as f32 - PREFIX_MARGIN;
        let delta = (room - tau * spread) / (spread + d_max);
        if delta * d_max < 2.0 {
            return tau;
        }
        tau += delta;
        if tau >= 1.0 {
            return 1.0;
        }
    }
}

/// Cells of `f32` rounding kept between a fan of rays and the room the clearance field proves.
const PREFIX_MARGIN: f32 = 0.01;

/// Twin of `hidden_fraction`: `h` of target `k` from the point `q + q_lo` (relative to the scene's
/// origin): 0 inside the target or beyond the sensor's range.
#[inline(always)]
fn hidden_fraction<const D3: bool>(map: &PackedMap, k: usize, q: [f32; 3], q_lo: [f32; 3]) -> f32 {
    let mp: &MapParams = &map.params;
    let t = &map.targets[k];
    let mut p = [0.0f32; 3];
    for a in 0..3 {
        p[a] = ((q[a] - mp.origin[a]) + (q_lo[a] - mp.origin_lo[a])) * mp.inv_res;
    }
    let d = [t.position[0] - p[0], t.position[1] - p[1], if D3 { t.position[2] - p[2] } else { 0.0 }];
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if !(l > t.radius && l <= mp.range_cells) {
        return 0.0;
    }
    let u = [d[0] / l, d[1] / l, d[2] / l];
    let rays = mp.rays;
    // The rays share their start: jump along the middle one while all of them are in free room.
    // Their ends lie within `spread` (max-norm) of the target's centre: in 2D on the segment
    // along n of half-length radius * (1 - 1/K).
    let spread = if D3 { t.radius } else { t.radius * (1.0 - 1.0 / rays as f32) * u[0].abs().max(u[1].abs()) };
    let t0 = free_prefix::<D3>(map, p, t.position, spread, 0.0);
    if t0 >= 1.0 {
        return 0.0;
    }
    let mut blocked = 0u32;
    if !D3 {
        let n = [-u[1], u[0]];
        for i in 0..rays {
            let o = (2 * i + 1) as f32 / rays as f32 - 1.0;
            let s = [t.position[0] + n[0] * (t.radius * o), t.position[1] + n[1] * (t.radius * o), 0.0];
            blocked += ray_blocked::<false>(map, p, s, t, t0) as u32;
        }
    } else {
        // n1 = normalize(u × ẑ), or x̂ for a vertical view; n2 = u × n1.
        let c = [u[1], -u[0], 0.0];
        let cl = (c[0] * c[0] + c[1] * c[1]).sqrt();
        let n1 = if cl < 1e-6 { [1.0, 0.0, 0.0] } else { [c[0] / cl, c[1] / cl, 0.0] };
        let n2 = [u[1] * n1[2] - u[2] * n1[1], u[2] * n1[0] - u[0] * n1[2], u[0] * n1[1] - u[1] * n1[0]];
        blocked += ray_blocked::<true>(map, p, t.position, t, t0) as u32;
        let rim = 0.7 * t.radius;
        for i in 1..rays {
            let phi = std::f32::consts::TAU * (i - 1) as f32 / (rays - 1) as f32;
            let (sp, cp) = sin_cos_f32(phi);
            let s: [f32; 3] = std::array::from_fn(|a| t.position[a] + (n1[a] * cp + n2[a] * sp) * rim);
            blocked += ray_blocked::<true>(map, p, s, t, t0) as u32;
        }
    }
    blocked as f32 / rays as f32
}

/// `h` of target `k` at every lane of `q + q_lo` where `want` is set (0 elsewhere).
#[inline(always)]
pub(super) fn hidden_lanes<const D3: bool>(map: &PackedMap, k: usize, q: &Lanes, q_lo: &Lanes, want: &[bool; LANES]) -> F {
    let mut h = [0.0f32; LANES];
    for l in 0..LANES {
        if want[l] {
            h[l] = hidden_fraction::<D3>(map, k, [q.x[l], q.y[l], q.z[l]], [q_lo.x[l], q_lo.y[l], q_lo.z[l]]);
        }
    }
    h
}
