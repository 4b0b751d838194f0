// visibility.wgsl: the visibility factor of MAPS.md, f_v = 1 + delta_v * h, h the fraction of
// K rays from a point to the target's silhouette that an exact grid traversal (Amanatides & Woo)
// of the map finds blocked. Appended after masks.wgsl by every kernel; VISIBILITY (a constant of
// the pipeline) is false for scenes without a map, and then nothing here runs. Candidate sets get
// it from the visibility_pairs pass (psi_candidates.wgsl), grids from psi_grid itself. CPU twin:
// src/eval/cpu/visibility.rs.
//
// The map is its clearance field, a byte per cell (0: it blocks), four cells a word: in a texture
// where it fits one, else in a storage buffer. Positions are in cells relative to the map's min
// corner.

// Rust twin: layout::MapParams.
struct MapParams {
    origin: vec3<f32>, // + origin_lo: the map's min corner relative to the scene's origin
    inv_res: f32,
    origin_lo: vec3<f32>,
    delta: f32,
    size: vec3<u32>,
    rays: u32,
    outside_blocks: u32,
    range_cells: f32,
    reach_extra: f32,
    blocks: u32, // 1: the clearance field is in blocks (a table word per block, then the stored blocks)
}

// Rust twin: layout::MapTarget (cells, relative to the map's min corner).
struct MapTarget {
    position: vec3<f32>,
    radius: f32,
}

@group(0) @binding(9) var<uniform> map_params: MapParams;
@group(0) @binding(10) var<storage, read> map_targets: array<MapTarget>;
@group(0) @binding(11) var<storage, read> map_cells: array<u32>;
// The clearance words again, MAP_TEXTURE_WIDTH a row, where they fit a texture (MAP_TEXTURE, a
// constant of the pipeline; else a 1 x 1 placeholder): lavapipe fetches texels for all SIMD
// lanes at once, where it loads a storage word for each lane in turn.
@group(0) @binding(12) var map_texture: texture_2d<u32>;

const NO_CROSSING: f32 = 3.0e38;

// Word w of the clearance field, from the texture or the storage buffer.
fn map_word(w: u32) -> u32 {
    if (MAP_TEXTURE) {
        return textureLoad(map_texture, vec2<u32>(w % MAP_TEXTURE_WIDTH, w / MAP_TEXTURE_WIDTH), 0).x;
    }
    return map_cells[w];
}

// The clearance of cell c: its Chebyshev distance in cells to the nearest blocking cell (a lower
// bound of it in a blocked field), so 0 where it blocks; outside the map 0 where the outside
// blocks (as unknown cells do), else 1 (no jumps there). Dense: one load (lavapipe loads a storage
// word for each SIMD lane in turn); in blocks: the block's table word (a clearance for the whole
// block when its top bit is set), else a word of the block's stored bytes after the table.
fn cell_clearance(c: vec3<i32>) -> i32 {
    return cell_room(c).x;
}

// cell_clearance's value and, second, 1 where the cell lies in a block of the blocked field without
// a blocking cell (which a ray may cross whole), else 0.
fn cell_room(c: vec3<i32>) -> vec2<i32> {
    let size = vec3<i32>(map_params.size);
    let inside = all(c >= vec3<i32>(0)) && all(c < size);
    if (!inside) {
        return vec2<i32>(select(1, 0, map_params.outside_blocks != 0u), 0);
    }
    let u = vec3<u32>(c);
    var i: u32;
    if (map_params.blocks != 0u) {
        let nb = (map_params.size + vec3<u32>(7u)) >> vec3<u32>(3u);
        let b = u >> vec3<u32>(3u);
        let entry = map_word((b.z * nb.y + b.y) * nb.x + b.x);
        if ((entry & 0x80000000u) != 0u) {
            let clear = i32(entry & 0xffu);
            return vec2<i32>(clear, select(0, 1, clear > 0));
        }
        let local = ((u.z & 7u) << 6u) | ((u.y & 7u) << 3u) | (u.x & 7u);
        i = (nb.x * nb.y * nb.z + entry * 128u) * 4u + local;
    } else {
        i = (u.z * map_params.size.y + u.y) * map_params.size.x + u.x;
    }
    return vec2<i32>(i32((map_word(i >> 2u) >> (8u * (i & 3u))) & 0xffu), 0);
}

// Whether block b (block coordinates) lies in the blocked field and holds no blocking cell.
fn free_block(b: vec3<i32>) -> bool {
    let nb = (map_params.size + vec3<u32>(7u)) >> vec3<u32>(3u);
    if (any(b < vec3<i32>(0)) || any(b >= vec3<i32>(nb))) {
        return false;
    }
    let u = vec3<u32>(b);
    let entry = map_word((u.z * nb.y + u.y) * nb.x + u.x);
    return (entry & 0x80000000u) != 0u && (entry & 0xffu) != 0u;
}

// A block without a blocking cell whose clearance is below this is crossed with the run of such
// blocks the ray enters after it (a larger clearance jumps farther than a block).
const CROSS_BELOW: i32 = 10;

// The smallest clearance a ray jumps from (a jump from 2 would be under a cell of travel).
const JUMP_FROM: i32 = 3;

// Cells of f32 rounding kept between a clearance jump's landing and the room the field proves.
const JUMP_MARGIN: f32 = 0.05;

// The ray parameter at which the boundary after `cell` along one axis is crossed.
fn next_crossing(cell: i32, step: i32, p: f32, inv: f32) -> f32 {
    return select(NO_CROSSING, (f32(cell + select(0, 1, step > 0)) - p) * inv, step != 0);
}

// Cells of f32 rounding kept between a fan of rays and the room the clearance field proves.
const PREFIX_MARGIN: f32 = 0.01;

// A ray parameter up to which every ray from p to a point within `spread` cells of c is proven
// free by the clearance field (1: all of them, to their ends), found by jumping along the ray to c,
// from tau_start (proven already), while the fan of rays fits in the free room.
fn free_prefix(p: vec3<f32>, c: vec3<f32>, spread: f32, tau_start: f32) -> f32 {
    var d = c - p;
    if (PLANAR) {
        d.z = 0.0;
    }
    let d_max = max(abs(d.x), max(abs(d.y), abs(d.z)));
    var tau = tau_start;
    loop {
        var cell = vec3<i32>(floor(p + d * tau));
        if (PLANAR) {
            cell.z = 0;
        }
        // Every cell within `room` (max-norm) of this one is free; a ray's point at parameter
        // tau + delta is within (tau + delta) * spread + delta * d_max of this point.
        let room = f32(cell_clearance(cell) - 1) - PREFIX_MARGIN;
        let delta = (room - tau * spread) / (spread + d_max);
        if (delta * d_max < 2.0) {
            return tau;
        }
        tau = tau + delta;
        if (tau >= 1.0) {
            return 1.0;
        }
    }
    return tau; // not reached: the loop returns (naga wants a return here)
}

// A ray's position in the traversal: the cell of p + t·d (z 0 in a planar map) and the ray
// parameters at which the ray leaves that cell along each axis.
struct RayCell {
    cell: vec3<i32>,
    t_max: vec3<f32>,
}

fn ray_cell_at(p: vec3<f32>, d: vec3<f32>, step: vec3<i32>, inv: vec3<f32>, t: f32) -> RayCell {
    var cell = vec3<i32>(floor(p + d * t));
    if (PLANAR) {
        cell.z = 0;
    }
    let t_max = vec3<f32>(
        next_crossing(cell.x, step.x, p.x, inv.x),
        next_crossing(cell.y, step.y, p.y, inv.y),
        next_crossing(cell.z, step.z, p.z, inv.z),
    );
    return RayCell(cell, t_max);
}

// Whether the segment from p to s (cells), from the ray parameter t_start on (the cells before it
// are known to be free), passes through a blocking cell that does not belong to the target t (its
// centre within t.radius + reach_extra cells of the target). The cells are those of an exact
// traversal; runs of cells that the clearance field proves free are jumped over.
fn ray_blocked(p: vec3<f32>, s: vec3<f32>, t: MapTarget, t_start: f32) -> bool {
    var d = s - p;
    if (PLANAR) {
        d.z = 0.0;
    }
    var end = vec3<i32>(floor(s));
    if (PLANAR) {
        end.z = 0;
    }
    let step = vec3<i32>(d > vec3<f32>(0.0)) - vec3<i32>(d < vec3<f32>(0.0));
    let nonzero = d != vec3<f32>(0.0);
    let inv = select(vec3<f32>(0.0), vec3<f32>(1.0) / select(vec3<f32>(1.0), d, nonzero), nonzero);
    let d_max = max(abs(d.x), max(abs(d.y), abs(d.z)));
    let start = ray_cell_at(p, d, step, inv, t_start);
    var cell = start.cell;
    var t_max = start.t_max;
    let reach = t.radius + map_params.reach_extra;
    let reach2 = reach * reach;
    var t_cell = t_start; // the ray parameter at which the current cell was entered (or a point of it reached)
    // The block last crossed whole (a landing that rounds back into it steps on from there); -1:
    // none (a block without blocking cells lies inside the map).
    var crossed = vec3<i32>(-1);
    // The ray parameter of the last landing: a landing that rounds back into a block of the run
    // before it (whose crossing would land there again) steps on from there.
    var t_landed = -1.0;
    loop {
        let room = cell_room(cell);
        let clear = room.x;
        let block = cell >> vec3<u32>(3u);
        if (clear < CROSS_BELOW && room.y != 0 && any(block != crossed)) {
            // A run of blocks without a blocking cell (this one and those the ray enters next
            // while they have none): land half a cell of travel before the ray leaves the last
            // (in its last cell, unless the ray barely enters it or, far from the origin, f32
            // rounds a near-parallel ray's landing across the exit face: MAPS.md), and look at
            // that cell as any other.
            var run = block;
            var t_exit = NO_CROSSING;
            loop {
                let face = (run + select(vec3<i32>(0), vec3<i32>(1), step > vec3<i32>(0))) << vec3<u32>(3u);
                let t_face = select(vec3<f32>(NO_CROSSING), (vec3<f32>(face) - p) * inv, step != vec3<i32>(0));
                t_exit = min(t_face.x, min(t_face.y, t_face.z));
                if (t_exit >= 1.0) {
                    return false;
                }
                // The block entered next (ties: x, then y, then z, as for cells).
                var next = run;
                if (t_face.x <= t_face.y && t_face.x <= t_face.z) {
                    next.x = next.x + step.x;
                } else if (t_face.y <= t_face.z) {
                    next.y = next.y + step.y;
                } else {
                    next.z = next.z + step.z;
                }
                if (!free_block(next)) {
                    break;
                }
                run = next;
            }
            let t_land = t_exit - 0.5 / d_max;
            if (t_land > t_cell && t_land > t_landed) {
                crossed = run;
                t_landed = t_land;
                t_cell = t_land;
                let landed = ray_cell_at(p, d, step, inv, t_land);
                cell = landed.cell;
                t_max = landed.t_max;
                continue;
            }
        }
        // In a cell of clearance D every cell within D - 1 (max-norm) is free, and the point at
        // t_cell lies in this cell: jump D - 1 cells of travel on, less JUMP_MARGIN for rounding,
        // which lands within D - 1 of this cell.
        if (clear >= JUMP_FROM) {
            let t_jump = t_cell + (f32(clear) - 1.0 - JUMP_MARGIN) / d_max;
            if (t_jump >= 1.0) {
                return false;
            }
            let landed = ray_cell_at(p, d, step, inv, t_jump);
            cell = landed.cell;
            t_max = landed.t_max;
        } else if (clear == 0) {
            var off = vec3<f32>(cell) + 0.5 - t.position;
            if (PLANAR) {
                off.z = 0.0;
            }
            if (dot(off, off) > reach2) {
                return true;
            }
        }
        if (all(cell == end)) {
            return false;
        }
        // The axis crossed first (ties: x, then y, then z, as the reference).
        if (t_max.x <= t_max.y && t_max.x <= t_max.z) {
            t_cell = t_max.x;
            cell.x = cell.x + step.x;
            t_max.x = next_crossing(cell.x, step.x, p.x, inv.x);
        } else if (t_max.y <= t_max.z) {
            t_cell = t_max.y;
            cell.y = cell.y + step.y;
            t_max.y = next_crossing(cell.y, step.y, p.y, inv.y);
        } else {
            t_cell = t_max.z;
            cell.z = cell.z + step.z;
            t_max.z = next_crossing(cell.z, step.z, p.z, inv.z);
        }
        if (t_cell >= 1.0) {
            return false;
        }
    }
    return false; // not reached: the loop returns (naga wants a return here)
}

// h of target k from the point q + q_lo (relative to the scene's origin): 0 inside the target or
// beyond the sensor's range.
fn hidden_fraction(q: vec3<f32>, q_lo: vec3<f32>, k: u32) -> f32 {
    let t = map_targets[k];
    var p = ((q - map_params.origin) + (q_lo - map_params.origin_lo)) * map_params.inv_res;
    var d = t.position - p;
    if (PLANAR) {
        p.z = 0.0;
        d.z = 0.0;
    }
    let l = length(d);
    if (!(l > t.radius && l <= map_params.range_cells)) {
        return 0.0;
    }
    let u = d / l;
    let rays = map_params.rays;
    // The rays share their start: jump along the middle one while all of them are in free room.
    // Their ends lie within `spread` (max-norm) of the target's centre: in 2D on the segment
    // along n of half-length radius * (1 - 1/K).
    var spread = t.radius;
    if (PLANAR) {
        spread = t.radius * (1.0 - 1.0 / f32(rays)) * max(abs(u.x), abs(u.y));
    }
    let t0 = free_prefix(p, t.position, spread, 0.0);
    if (t0 >= 1.0) {
        return 0.0;
    }
    var blocked = 0u;
    if (PLANAR) {
        let n = vec3<f32>(-u.y, u.x, 0.0);
        for (var i = 0u; i < rays; i = i + 1u) {
            let o = f32(2u * i + 1u) / f32(rays) - 1.0;
            let s = vec3<f32>(t.position.xy + n.xy * (t.radius * o), 0.0);
            blocked = blocked + select(0u, 1u, ray_blocked(p, s, t, t0));
        }
    } else {
        // n1 = normalize(u x z), or x itself for a vertical view; n2 = u x n1.
        let c = vec3<f32>(u.y, -u.x, 0.0);
        let cl = length(c);
        let n1 = select(c / max(cl, 1e-30), vec3<f32>(1.0, 0.0, 0.0), cl < 1e-6);
        let n2 = cross(u, n1);
        blocked = select(0u, 1u, ray_blocked(p, t.position, t, t0));
        let rim = 0.7 * t.radius;
        for (var i = 1u; i < rays; i = i + 1u) {
            let phi = 6.283185307179586 * f32(i - 1u) / f32(rays - 1u);
            let s = t.position + (n1 * cos(phi) + n2 * sin(phi)) * rim;
            blocked = blocked + select(0u, 1u, ray_blocked(p, s, t, t0));
        }
    }
    return f32(blocked) / f32(rays);
}

// h of target k at four points (0 where `want` is false: no rays are cast there).
fn hidden4(q: Points, k: u32, want: vec4<bool>) -> vec4<f32> {
    var h = vec4<f32>(0.0);
    if (want.x) {
        h.x = hidden_fraction(vec3<f32>(q.x.x, q.y.x, q.z.x), vec3<f32>(q.x_lo.x, q.y_lo.x, q.z_lo.x), k);
    }
    if (want.y) {
        h.y = hidden_fraction(vec3<f32>(q.x.y, q.y.y, q.z.y), vec3<f32>(q.x_lo.y, q.y_lo.y, q.z_lo.y), k);
    }
    if (want.z) {
        h.z = hidden_fraction(vec3<f32>(q.x.z, q.y.z, q.z.z), vec3<f32>(q.x_lo.z, q.y_lo.z, q.z_lo.z), k);
    }
    if (want.w) {
        h.w = hidden_fraction(vec3<f32>(q.x.w, q.y.w, q.z.w), vec3<f32>(q.x_lo.w, q.y_lo.w, q.z_lo.w), k);
    }
    return h;
}

// ln f_v = ln(1 + delta_v * h) (exactly 0 where h = 0).
fn visibility_log(h: vec4<f32>) -> vec4<f32> {
    return select(vec4<f32>(0.0), log(1.0 + map_params.delta * h), h > vec4<f32>(0.0));
}

// ln Psi_k at eight points: the marked factors (masks.wgsl) and, with a map, the visibility factor.
fn target_log_psi8(qa: Points, qb: Points, k: u32, group_at: u32, redundancy_log: Halves) -> Halves {
    let l = marked_target_log_psi8(qa, qb, k, group_at, redundancy_log);
    if (!VISIBILITY) {
        return l;
    }
    let all = vec4<bool>(true);
    return Halves(l.a + visibility_log(hidden4(qa, k, all)), l.b + visibility_log(hidden4(qb, k, all)));
}
