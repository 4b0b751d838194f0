//! The (candidate, target) pairs the GPU casts visibility rays for: those whose target is within
//! the sensor's range (a test with a little slack; the kernel then applies the exact one), listed
//! target by target in the kernel's row order, so that neighbouring invocations cast rays of
//! similar length through nearby cells.

use rayon::prelude::*;

use crate::eval::layout::MapParams;
use crate::eval::packing::PackedScene;
use crate::scene::Viewpoint;

/// Appends to `out` the output place `row · n_targets + k` of every pair of `cands` within range,
/// candidate `i` being the chunk's row `rows[i] − first_row`; target by target, rows ascending.
/// Nothing for a scene without a map.
pub fn visible_pairs(scene: &PackedScene, cands: &[Viewpoint], rows: &[u32], first_row: u32, out: &mut Vec<u32>) {
    let Some(map) = &scene.map else {
        return;
    };
    let mp = &map.params;
    let planar = scene.dims == 2;
    // Each candidate's point in cells, by row (as the kernel computes it, in f64).
    let mut points = vec![[0.0f64; 3]; cands.len()];
    for (c, &row) in cands.iter().zip(rows) {
        let q = c.position - scene.origin;
        points[(row - first_row) as usize] = std::array::from_fn(|a| {
            let v = (q[a] - (mp.origin[a] as f64 + mp.origin_lo[a] as f64)) * mp.inv_res as f64;
            if planar && a == 2 { 0.0 } else { v }
        });
    }
    let n_targets = map.targets.len() as u32;
    for (k, t) in map.targets.iter().enumerate() {
        let centre = t.position.map(|v| v as f64);
        let (radius, range) = (t.radius as f64, mp.range_cells as f64);
        let listed: Vec<u32> = (0..points.len() as u32)
            .into_par_iter()
            .filter(|&r| {
                let p = &points[r as usize];
                let dz = if planar { 0.0 } else { centre[2] - p[2] };
                let l = ((centre[0] - p[0]).powi(2) + (centre[1] - p[1]).powi(2) + dz * dz).sqrt();
                // The kernel's f32 point and length are off by a few ulps of the coordinates.
                let slack = 0.01 + 1e-5 * (p[0].abs() + p[1].abs() + p[2].abs() + range);
                l > radius - slack && l <= range + slack
            })
            .map(|r| r * n_targets + k as u32)
            .collect();
        out.extend_from_slice(&listed);
    }
}

/// Loop iterations one `visibility_pairs` invocation can take: the shared prefix (at least two
/// cells of travel each) and `K` exact traversals (a cell boundary each) of rays no longer than
/// the range plus the target's radius.
pub fn pair_loop_bound(mp: &MapParams, largest_radius: f32, dims: usize) -> u64 {
    let length = (mp.range_cells + largest_radius) as f64 + 2.0;
    let prefix = length / 2.0 + 2.0;
    let ray = dims as f64 * (length + 2.0) + 2.0;
    (prefix + mp.rays as f64 * ray).ceil() as u64
}
