//! Twin of `shaders/utility.wgsl`: the utility of every candidate (the gains of the targets it
//! sees, under Ψ), and the best candidate without keeping every utility.

#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use super::factors::{add_visibility_log, marked_target_log_psi, redundancy_log_psi};
use super::lanes::{BLOCKS_PER_TASK, F, LANES, Lanes, candidate_lanes};
use super::maths::{exp_f32, ln_f32, log1p_f32, sin_cos_f32};
use super::visibility::hidden_lanes;
use crate::eval::culling::Reach;
use crate::eval::layout::{Params, TASK_METRIC, Target, task_code};
use crate::eval::packing::PackedScene;
use crate::geometry::wrap_yaw;
use crate::scene::Viewpoint;
use crate::vocab::{Best, Task, argmax, better};

/// Twin of `View`: a block of camera frames (forward, left, up), from the candidates' angles.
struct View {
    q: Lanes,
    q_lo: Lanes,
    forward: Lanes,
    left: Lanes,
    up: Lanes,
}

/// Twin of `candidate_view`.
#[inline(always)]
fn candidate_view(scene: &PackedScene, cands: &[Viewpoint]) -> View {
    let (q, q_lo) = candidate_lanes(scene, cands);
    let (mut forward, mut left, mut up) = (Lanes::default(), Lanes::default(), Lanes::default());
    let mut yaw = [0.0f32; LANES];
    let mut pitch = [0.0f32; LANES];
    for l in 0..LANES {
        let c = &cands[l.min(cands.len() - 1)];
        yaw[l] = wrap_yaw(c.yaw) as f32;
        pitch[l] = if scene.dims == 3 { c.pitch as f32 } else { 0.0 };
    }
    for l in 0..LANES {
        let (sy, cy) = sin_cos_f32(yaw[l]);
        let (sp, cp) = sin_cos_f32(pitch[l]);
        forward.x[l] = cp * cy;
        forward.y[l] = cp * sy;
        forward.z[l] = sp;
        left.x[l] = -sy;
        left.y[l] = cy;
        left.z[l] = 0.0;
        // up = forward x left
        up.x[l] = forward.y[l] * left.z[l] - forward.z[l] * left.y[l];
        up.y[l] = forward.z[l] * left.x[l] - forward.x[l] * left.z[l];
        up.z[l] = forward.x[l] * left.y[l] - forward.y[l] * left.x[l];
    }
    View { q, q_lo, forward, left, up }
}

/// Twin of `target_visible`: the visibility mask of target `t` from every lane of a block.
#[inline(always)]
fn target_visible(params: &Params, view: &View, t: &Target, visible: &mut [bool; LANES]) -> bool {
    let mut any = false;
    for l in 0..LANES {
        let dx = t.position[0] - view.q.x[l];
        let dy = t.position[1] - view.q.y[l];
        let dz = t.position[2] - view.q.z[l];
        let rr = (dx * dx + dy * dy + dz * dz).sqrt();
        let in_range = rr > 1e-9 && rr >= params.min_range && rr <= params.range;
        let xf = dx * view.forward.x[l] + dy * view.forward.y[l] + dz * view.forward.z[l];
        let v = if params.dims == 2 {
            xf >= rr * params.cos_half_fov
        } else {
            let yl = dx * view.left.x[l] + dy * view.left.y[l] + dz * view.left.z[l];
            let zu = dx * view.up.x[l] + dy * view.up.y[l] + dz * view.up.z[l];
            xf > 0.0 && yl.abs() <= xf * params.tan_half_hfov && zu.abs() <= xf * params.tan_half_vfov
        };
        visible[l] = in_range & v;
        any |= visible[l];
    }
    any
}

/// `P e` for the target's covariance (twin of `cov_mul`).
#[inline(always)]
fn cov_mul(t: &Target, e: [f32; 3]) -> [f32; 3] {
    let [p00, p01, p02, p11] = t.cov_a;
    let [p12, p22, _, _] = t.cov_b;
    [p00 * e[0] + p01 * e[1] + p02 * e[2], p01 * e[0] + p11 * e[1] + p12 * e[2], p02 * e[0] + p12 * e[1] + p22 * e[2]]
}

#[inline(always)]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Twin of `metric_gain`, per lane (branch-free): `delta` = target − viewpoint, `r = |delta|`.
#[inline(always)]
fn metric_gain(params: &Params, t: &Target, delta: &Lanes, r: &F, inv_psi: &F) -> F {
    let det_p = t.cov_b[2];
    let w0 = params.inv_var_range;
    let mut out = [0.0f32; LANES];
    if params.dims == 2 {
        for l in 0..LANES {
            let e0 = [delta.x[l] / r[l], delta.y[l] / r[l], 0.0];
            let e1 = [-e0[1], e0[0], 0.0];
            let w1 = params.inv_var_bearing / (r[l] * r[l]);
            let m00 = dot3(e0, cov_mul(t, e0));
            let m11 = dot3(e1, cov_mul(t, e1));
            let ip = inv_psi[l];
            let trace = (w0 * m00 + w1 * m11) * ip;
            let det = det_p * w0 * w1 * ip * ip;
            out[l] = 0.5 * log1p_f32((trace + det).max(0.0));
        }
        return out;
    }
    for l in 0..LANES {
        let d = [delta.x[l], delta.y[l], delta.z[l]];
        let rho_raw = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let valid = rho_raw >= 1e-9;
        let rho = if valid { rho_raw } else { 1.0 };
        let r = r[l];
        let e0 = [d[0] / r, d[1] / r, d[2] / r];
        let e1 = [-d[1] / rho, d[0] / rho, 0.0];
        let e2 = [-d[0] * d[2] / (rho * r), -d[1] * d[2] / (rho * r), rho / r];
        let w1 = params.inv_var_bearing / (rho * rho);
        let w2 = params.inv_var_bearing / (r * r);
        let (pe0, pe1, pe2) = (cov_mul(t, e0), cov_mul(t, e1), cov_mul(t, e2));
        let (m00, m11, m22) = (dot3(e0, pe0), dot3(e1, pe1), dot3(e2, pe2));
        let (m01, m02, m12) = (dot3(e0, pe1), dot3(e0, pe2), dot3(e1, pe2));
        let ip = inv_psi[l];
        let i1 = (w0 * m00 + w1 * m11 + w2 * m22) * ip;
        let i2 =
            (w0 * w1 * (m00 * m11 - m01 * m01) + w0 * w2 * (m00 * m22 - m02 * m02) + w1 * w2 * (m11 * m22 - m12 * m12)) * ip * ip;
        let i3 = det_p * w0 * w1 * w2 * ip * ip * ip;
        let g = 0.5 * log1p_f32((i1 + i2 + i3).max(0.0));
        out[l] = if valid { g } else { 0.0 };
    }
    out
}

/// Twin of `semantic_gain`, per lane (the O(1)-per-class closed form).
#[inline(always)]
fn semantic_gain(scene: &PackedScene, t: &Target, r: &F, inv_psi: &F) -> F {
    let params = &scene.params;
    let n = params.n_classes as usize;
    let (mut ln_a, mut ln_b, mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    for l in 0..LANES {
        let p = params.confidence_near + (params.confidence_far - params.confidence_near) * (r[l] / params.range).min(1.0);
        let q = (1.0 - p) / (n - 1) as f32;
        ln_a[l] = inv_psi[l] * ln_f32(p);
        ln_b[l] = inv_psi[l] * ln_f32(q);
        a[l] = exp_f32(ln_a[l]);
        b[l] = exp_f32(ln_b[l]);
    }
    let entropy = t.cov_b[3];
    let s = -entropy;
    let mut expected = [0.0f32; LANES];
    let first = t.first_class as usize;
    for belief in &scene.classes[first..first + n] {
        let x = belief.x;
        for l in 0..LANES {
            let z = b[l] + (a[l] - b[l]) * x;
            let h =
                ln_f32(z) - (b[l] * (s - belief.x_ln_x) + b[l] * (1.0 - x) * ln_b[l] + a[l] * (belief.x_ln_x + x * ln_a[l])) / z;
            expected[l] += x * h;
        }
    }
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        out[l] = entropy - expected[l];
    }
    out
}

/// Candidates per parallel task of the utility.
const UTILITY_TASK: usize = LANES * BLOCKS_PER_TASK;

/// Twin of the `utility` kernel: `U(q)` of every candidate.
pub fn utility(scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Vec<f32> {
    let params = Params { task: task_code(task), ..scene.params };
    let reach = Reach::all(scene);
    let mut out = crate::eval::bigvec::zeroed_f32(cands.len());
    out.par_chunks_mut(UTILITY_TASK)
        .zip(cands.par_chunks(UTILITY_TASK))
        .for_each(|(out, cands)| with_dims!(scene, D3, with_best_isa!(utility_chunk::<D3>(scene, &reach, &params, cands, out))));
    out
}

/// [`utility`] of several requests, each in its own scene, in one parallel loop over the requests
/// (a request of up to [`UTILITY_TASK`] candidates is one task of [`utility`], so many small
/// requests, the horizon planner's nodes, would otherwise each run on one core). Each request's
/// values are [`utility`]'s, bit for bit (the same chunks).
pub fn utility_many(requests: &[(&PackedScene, &[Viewpoint])], task: Task) -> Vec<Vec<f32>> {
    requests
        .par_iter()
        .map(|&(scene, cands)| {
            let params = Params { task: task_code(task), ..scene.params };
            let reach = Reach::all(scene);
            let mut out = vec![0.0f32; cands.len()];
            for (out, cands) in out.chunks_mut(UTILITY_TASK).zip(cands.chunks(UTILITY_TASK)) {
                with_dims!(scene, D3, with_best_isa!(utility_chunk::<D3>(scene, &reach, &params, cands, out)));
            }
            out
        })
        .collect()
}

/// Twin of `candidate_utilities` for up to [`UTILITY_TASK`] candidates. Where the shader skips an
/// invisible target per invocation, this gathers the visible (candidate, target) pairs of the
/// chunk by target first, so that every lane of a block evaluates a visible pair.
#[inline(always)]
fn utility_chunk<const D3: bool>(scene: &PackedScene, reach: &Reach, params: &Params, cands: &[Viewpoint], out: &mut [f32]) {
    let n = cands.len();
    let nt = scene.targets.len();
    let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
    let mut pos = [[0.0f32; UTILITY_TASK]; 3];
    let mut pos_lo = [[0.0f32; UTILITY_TASK]; 3];
    let mut redundancy = [0.0f32; UTILITY_TASK];
    let mut any_visible = [false; UTILITY_TASK];
    let mut pairs = vec![0u16; nt * UTILITY_TASK];
    let mut counts = vec![0usize; nt];
    let mut visible = [false; LANES];
    // Visibility of every (candidate, target), gathered by target.
    for (b, block) in cands.chunks(LANES).enumerate() {
        let view = candidate_view(scene, block);
        let base = b * LANES;
        for l in 0..block.len() {
            pos[0][base + l] = view.q.x[l];
            pos[1][base + l] = view.q.y[l];
            pos[2][base + l] = view.q.z[l];
            pos_lo[0][base + l] = view.q_lo.x[l];
            pos_lo[1][base + l] = view.q_lo.y[l];
            pos_lo[2][base + l] = view.q_lo.z[l];
        }
        for (k, t) in scene.targets.iter().enumerate() {
            if !target_visible(params, &view, t, &mut visible) {
                continue;
            }
            for l in 0..block.len() {
                if visible[l] {
                    pairs[k * UTILITY_TASK + counts[k]] = (base + l) as u16;
                    counts[k] += 1;
                    any_visible[base + l] = true;
                }
            }
        }
    }
    // The redundancy term of every candidate that sees some target.
    if !scene.poses.is_empty() {
        for b in 0..n.div_ceil(LANES) {
            let base = b * LANES;
            let len = LANES.min(n - base);
            if !any_visible[base..base + len].iter().any(|&v| v) {
                continue;
            }
            for l in 0..LANES {
                let i = base + l.min(len - 1);
                q.x[l] = pos[0][i];
                q.y[l] = pos[1][i];
                q.z[l] = pos[2][i];
            }
            let red = redundancy_log_psi::<D3>(scene, reach, &q);
            redundancy[base..base + len].copy_from_slice(&red[..len]);
        }
    }
    // Ψ and the gain of every visible pair, target by target, in dense blocks.
    let mut u = [0.0f32; UTILITY_TASK];
    let mut red = [0.0f32; LANES];
    let mut delta = Lanes::default();
    let mut r = [0.0f32; LANES];
    for (k, t) in scene.targets.iter().enumerate() {
        let list = &pairs[k * UTILITY_TASK..k * UTILITY_TASK + counts[k]];
        for block in list.chunks(LANES) {
            for l in 0..LANES {
                let i = block[l.min(block.len() - 1)] as usize;
                q.x[l] = pos[0][i];
                q.y[l] = pos[1][i];
                q.z[l] = pos[2][i];
                q_lo.x[l] = pos_lo[0][i];
                q_lo.y[l] = pos_lo[1][i];
                q_lo.z[l] = pos_lo[2][i];
                red[l] = redundancy[i];
            }
            let mut log_psi = marked_target_log_psi::<D3>(scene, reach, &q, &q_lo, k, &red);
            // A target the map hides completely gives no gain (MAPS.md).
            let mut seen = [true; LANES];
            if let Some(map) = &scene.map {
                let h = hidden_lanes::<D3>(map, k, &q, &q_lo, &[true; LANES]);
                add_visibility_log(map, &h, &mut log_psi);
                for l in 0..LANES {
                    seen[l] = h[l] < 1.0;
                }
            }
            // 1 / Ψ^p: the scene's psi_power scales ln Ψ (MODEL.md).
            let mut inv_psi = [0.0f32; LANES];
            for l in 0..LANES {
                inv_psi[l] = exp_f32(-log_psi[l] * params.psi_power);
                delta.x[l] = t.position[0] - q.x[l];
                delta.y[l] = t.position[1] - q.y[l];
                delta.z[l] = t.position[2] - q.z[l];
                r[l] = (delta.x[l] * delta.x[l] + delta.y[l] * delta.y[l] + delta.z[l] * delta.z[l]).sqrt();
            }
            let gain = if params.task == TASK_METRIC {
                metric_gain(params, t, &delta, &r, &inv_psi)
            } else {
                semantic_gain(scene, t, &r, &inv_psi)
            };
            for l in 0..block.len() {
                if seen[l] {
                    u[block[l] as usize] += gain[l];
                }
            }
        }
    }
    out.copy_from_slice(&u[..n]);
}

/// The best candidate without keeping every utility: per-task argmax, then a reduction.
pub fn best(scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Option<Best> {
    let params = Params { task: task_code(task), ..scene.params };
    let reach = Reach::all(scene);
    let task = UTILITY_TASK;
    cands
        .par_chunks(task)
        .enumerate()
        .filter_map(|(t, cands)| {
            let mut u = [0.0f32; UTILITY_TASK];
            let u = &mut u[..cands.len()];
            with_dims!(scene, D3, with_best_isa!(utility_chunk::<D3>(scene, &reach, &params, cands, u)));
            argmax(u).map(|b| Best { index: b.index + t * task, ..b })
        })
        .reduce_with(|a, b| if better(b.utility as f32, b.index, a.utility as f32, a.index) { b } else { a })
}
