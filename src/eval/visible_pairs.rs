//! The (candidate, target) pairs the GPU casts visibility rays for: those whose target is within
//! the sensor's range (and, for the utility, in the candidate's field of view), by tests with a
//! little slack (the kernels then apply the exact ones), listed target by target in the kernel's
//! row order, so that neighbouring invocations cast rays of similar length through nearby cells.

use rayon::prelude::*;

use crate::eval::packing::{PackedMap, PackedScene};
use crate::scene::Viewpoint;

/// A candidate as the pairs' tests see it: its position relative to the scene's origin, its yaw
/// and pitch.
#[derive(Clone, Copy, Debug, Default)]
pub struct RowView {
    position: [f64; 3],
    yaw: f64,
    pitch: f64,
}

/// The `n` rows' views from `(row, candidate)` pairs (read in their order, written in the rows').
pub fn views_by_row<'a>(n: usize, rows: impl Iterator<Item = (usize, &'a Viewpoint)>) -> Vec<RowView> {
    let mut views = vec![RowView::default(); n];
    for (row, c) in rows {
        views[row] = RowView { position: [c.position.x, c.position.y, c.position.z], yaw: c.yaw, pitch: c.pitch };
    }
    views
}

/// Appends to `out` the output place `row · n_targets + k` of every pair of `views` (by row)
/// whose target is within range and, with `in_view`, in the field of view; target by target,
/// rows ascending. Nothing for a scene without a map.
pub fn list_pairs(scene: &PackedScene, views: &[RowView], in_view: bool, out: &mut Vec<u32>) {
    let Some(map) = &scene.map else {
        return;
    };
    let mp = &map.params;
    let planar = scene.dims == 2;
    let origin = scene.origin;
    let n_targets = map.targets.len();
    // Per target: its centre in cells, the squared bounds of the distance in cells (the kernel's
    // f32 point and length are off by a few ulps of the coordinates), and its position relative
    // to the scene's origin (the field of view's test).
    let targets: Vec<([f64; 3], f64, f64, [f64; 3])> = map
        .targets
        .iter()
        .zip(&scene.targets)
        .map(|(t, st)| {
            let slack = 0.01 + 1e-5 * (t.position.iter().map(|v| v.abs() as f64).sum::<f64>() + mp.range_cells as f64);
            let (lo, hi) = ((t.radius as f64 - slack).max(0.0), mp.range_cells as f64 + slack);
            (t.position.map(|v| v as f64), lo * lo, hi * hi, st.position.map(|v| v as f64))
        })
        .collect();
    let p = &scene.params;
    let (cos_half, tan_h, tan_v) = (p.cos_half_fov as f64, p.tan_half_hfov as f64, p.tan_half_vfov as f64);
    // The candidate's forward, left and up (2D: forward alone, in the plane).
    let basis = |v: &RowView| {
        let (sy, cy) = v.yaw.sin_cos();
        let (sp, cp) = if planar { (0.0, 1.0) } else { v.pitch.sin_cos() };
        let f = [cp * cy, cp * sy, sp];
        let l = [-sy, cy, 0.0];
        [f, l, [f[1] * l[2] - f[2] * l[1], f[2] * l[0] - f[0] * l[2], f[0] * l[1] - f[1] * l[0]]]
    };
    // Whether a target at `d` from the candidate may be in its field of view (slack for the
    // kernel's f32).
    let sees = |[f, l, u]: &[[f64; 3]; 3], d: [f64; 3]| {
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let slack = 1e-4 * r + 1e-6;
        let dot = |a: &[f64; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        let xf = dot(f);
        if planar {
            return xf >= r * cos_half - slack;
        }
        xf > -slack && dot(l).abs() <= xf * tan_h + slack && dot(u).abs() <= xf * tan_v + slack
    };
    // Blocks of rows in parallel, each listing its pairs target by target; then target by target,
    // block by block.
    const BLOCK: usize = 16384;
    let lists: Vec<Vec<Vec<u32>>> = views
        .par_chunks(BLOCK)
        .enumerate()
        .map(|(b, block)| {
            let mut lists = vec![Vec::new(); n_targets];
            for (j, v) in block.iter().enumerate() {
                let row = (b * BLOCK + j) as u32;
                let q: [f64; 3] = std::array::from_fn(|a| v.position[a] - origin[a]);
                let view = if in_view { basis(v) } else { [[0.0; 3]; 3] };
                let cell = map.cells_of(q);
                for (k, (c, lo2, hi2, position)) in targets.iter().enumerate() {
                    let dz = if planar { 0.0 } else { c[2] - cell[2] };
                    let l2 = (c[0] - cell[0]).powi(2) + (c[1] - cell[1]).powi(2) + dz * dz;
                    if l2 > *lo2 && l2 <= *hi2 && (!in_view || sees(&view, std::array::from_fn(|a| position[a] - q[a]))) {
                        lists[k].push(row * n_targets as u32 + k as u32);
                    }
                }
            }
            lists
        })
        .collect();
    for k in 0..n_targets {
        for block in &lists {
            out.extend_from_slice(&block[k]);
        }
    }
}

/// Loop iterations the visibility factor of one (point, target) pair can take: the shared prefix
/// (at least two cells of travel an iteration) and `K` exact traversals, each iteration ending
/// with a step across a cell boundary, of which a ray of length `λ` (at most the range plus the
/// target's radius) crosses at most `Σ|Δ_a| ≤ √D·λ`.
pub fn pair_loop_bound(map: &PackedMap, dims: usize) -> u64 {
    let mp = &map.params;
    let length = (mp.range_cells + map.largest_radius()) as f64 + 2.0;
    let prefix = length / 2.0 + 2.0;
    let ray = (dims as f64).sqrt() * length + 2.0;
    (prefix + mp.rays as f64 * ray).ceil() as u64
}
