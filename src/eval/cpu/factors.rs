//! Twin of `shaders/common.wgsl`: the perceptual factors of a block of [`LANES`] points, and the
//! running log-product that keeps `Ψ` finite in `f32`.

#![allow(clippy::needless_range_loop)]

use super::lanes::{F, LANES, Lanes};
use super::maths::{exp_f32, exp_lanes, expm1_f32, ln_f32};
use super::visibility::hidden_lanes;
use crate::eval::culling::Reach;
use crate::eval::layout::{
    FOLD_THRESHOLD, Parabola, Params, REDUCE_MAX, REDUCE_MEAN, REDUCE_MIN, SELECT_REDUCE, SMALL_REDUNDANCY,
};
use crate::eval::packing::{PackedMap, PackedScene};

/// Twin of `LogAcc`: a product of factors whose binary exponent is moved into an integer sum when
/// it exceeds 2^60 (exact: the product becomes its mantissa in [1, 2)), per lane.
#[derive(Clone, Copy)]
struct LogAcc {
    product: F,
    exponent: [i32; LANES],
}

impl LogAcc {
    #[inline(always)]
    fn new() -> LogAcc {
        LogAcc { product: [1.0; LANES], exponent: [0; LANES] }
    }

    #[inline(always)]
    fn mul(&mut self, factor: &F) {
        let mut big = false;
        for l in 0..LANES {
            self.product[l] *= factor[l];
            big |= self.product[l] > FOLD_THRESHOLD;
        }
        if big {
            for l in 0..LANES {
                if self.product[l] > FOLD_THRESHOLD {
                    let bits = self.product[l].to_bits();
                    self.exponent[l] += (bits >> 23) as i32 - 127;
                    self.product[l] = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
                }
            }
        }
    }

    #[inline(always)]
    fn value(&self) -> F {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = self.exponent[l] as f32 * std::f32::consts::LN_2 + ln_f32(self.product[l]);
        }
        out
    }
}

/// Twin of `parabola_factor`: multiplies the factor of parabola `p` into `acc` for every lane
/// (exactly 1 outside; `exp` runs only when some lane is inside). The viewpoints are the
/// double-`f32` `q + q_lo`.
#[inline(always)]
fn parabola_factor<const D3: bool>(q: &Lanes, q_lo: &Lanes, p: &Parabola, acc: &mut LogAcc) {
    let mut arg = [0.0f32; LANES];
    let mut any = false;
    for l in 0..LANES {
        let dx = (q.x[l] - p.vertex[0]) + (q_lo.x[l] - p.vertex_lo[0]);
        let dy = (q.y[l] - p.vertex[1]) + (q_lo.y[l] - p.vertex_lo[1]);
        let cz = dx * p.axis[1] - dy * p.axis[0];
        let (a, c2) = if D3 {
            let dz = (q.z[l] - p.vertex[2]) + (q_lo.z[l] - p.vertex_lo[2]);
            let cx = dy * p.axis[2] - dz * p.axis[1];
            let cy = dz * p.axis[0] - dx * p.axis[2];
            (dx * p.axis[0] + dy * p.axis[1] + dz * p.axis[2], cx * cx + cy * cy + cz * cz)
        } else {
            (dx * p.axis[0] + dy * p.axis[1], cz * cz)
        };
        let inside = c2 * p.inv_w2 < a;
        any |= inside;
        arg[l] = if inside { c2 / a } else { 1000.0 };
    }
    if any {
        let mut f = [1.0f32; LANES];
        if p.is_smooth != 0 {
            for l in 0..LANES {
                f[l] = if arg[l] < 1000.0 { 1.0 + p.scale * expm1_f32(p.w2 - arg[l]).max(0.0) } else { 1.0 };
            }
        } else {
            let mut neg = [0.0f32; LANES];
            for l in 0..LANES {
                neg[l] = -arg[l];
            }
            let e = exp_lanes(&neg);
            for l in 0..LANES {
                f[l] = 1.0 + p.scale * e[l];
            }
        }
        acc.mul(&f);
    }
}

/// Twin of `redundancy_log_psi`: ln of the product of the redundancy factors at every lane; the
/// factors below `1 + SMALL_REDUNDANCY` are summed as logarithms instead, with Kahan's
/// compensation (a million poses' tails each fall below an ulp of their sum).
#[inline(always)]
pub(super) fn redundancy_log_psi<const D3: bool>(scene: &PackedScene, reach: &Reach, q: &Lanes) -> F {
    let params = &scene.params;
    let mut acc = LogAcc::new();
    let mut small = [0.0f32; LANES];
    let mut compensation = [0.0f32; LANES];
    for &i in reach.poses() {
        let pose = &scene.poses[i as usize];
        let mut e = [0.0f32; LANES];
        let mut any = false;
        for l in 0..LANES {
            let dx = q.x[l] - pose.position[0];
            let dy = q.y[l] - pose.position[1];
            let dz = if D3 { q.z[l] - pose.position[2] } else { 0.0 };
            e[l] = (dx * dx + dy * dy + dz * dz) * params.redundancy_inv_two_sigma2;
            any |= e[l] <= params.redundancy_cutoff;
        }
        if any {
            let mut f = [1.0f32; LANES];
            for l in 0..LANES {
                let y = if e[l] <= params.redundancy_cutoff { params.redundancy_scale * exp_f32(-e[l]) } else { 0.0 };
                let is_small = y < SMALL_REDUNDANCY;
                f[l] = if is_small { 1.0 } else { 1.0 + y };
                let term = (if is_small { y - 0.5 * y * y } else { 0.0 }) - compensation[l];
                let sum = small[l] + term;
                compensation[l] = (sum - small[l]) - term;
                small[l] = sum;
            }
            acc.mul(&f);
        }
    }
    let mut out = acc.value();
    for l in 0..LANES {
        out[l] += small[l];
    }
    out
}

/// Twin of `target_log_psi8` (visibility.wgsl): ln Ψ_k at every lane, given the redundancy term,
/// with the visibility factor when the scene has one.
#[inline(always)]
pub(super) fn target_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    q: &Lanes,
    q_lo: &Lanes,
    k: usize,
    redundancy_log: &F,
) -> F {
    let mut out = marked_target_log_psi::<D3>(scene, reach, q, q_lo, k, redundancy_log);
    if let Some(map) = &scene.map {
        let h = hidden_lanes::<D3>(map, k, q, q_lo, &[true; LANES]);
        add_visibility_log(map, &h, &mut out);
    }
    out
}

/// `ln f_v = ln(1 + δ_v·h)` added to `out` at every lane (twin of `visibility_log`).
#[inline(always)]
pub(super) fn add_visibility_log(map: &PackedMap, h: &F, out: &mut F) {
    for l in 0..LANES {
        if h[l] > 0.0 {
            out[l] += ln_f32(1.0 + map.params.delta * h[l]);
        }
    }
}

/// Twin of `marked_target_log_psi8` (masks.wgsl): ln Ψ_k of the paper's factors at every lane,
/// given the redundancy term.
#[inline(always)]
pub(super) fn marked_target_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    q: &Lanes,
    q_lo: &Lanes,
    k: usize,
    redundancy_log: &F,
) -> F {
    let mut acc = LogAcc::new();
    for &i in reach.parabolas(k) {
        parabola_factor::<D3>(q, q_lo, &scene.parabolas[i as usize], &mut acc);
    }
    let mut out = acc.value();
    for l in 0..LANES {
        out[l] += redundancy_log[l];
    }
    out
}

/// Twin of `powered_log_psi8` (psi_grid.wgsl): ln Ψ_k^p, the scene's psi_power scaling the
/// target's ln Ψ before any reduction (the mean is of Ψ^p).
#[inline(always)]
fn powered_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    params: &Params,
    q: &Lanes,
    q_lo: &Lanes,
    k: usize,
    redundancy_log: &F,
) -> F {
    let mut v = target_log_psi::<D3>(scene, reach, q, q_lo, k, redundancy_log);
    for x in &mut v {
        *x *= params.psi_power;
    }
    v
}

/// Twin of `reduced_log_psi` (psi_grid.wgsl).
#[inline(always)]
pub(super) fn reduced_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    params: &Params,
    q: &Lanes,
    q_lo: &Lanes,
    redundancy_log: &F,
) -> F {
    if params.selection != SELECT_REDUCE {
        return powered_log_psi::<D3>(scene, reach, params, q, q_lo, params.selection as usize, redundancy_log);
    }
    let mut best = powered_log_psi::<D3>(scene, reach, params, q, q_lo, 0, redundancy_log);
    let mut sum = [1.0f32; LANES];
    for k in 1..scene.targets.len() {
        let v = powered_log_psi::<D3>(scene, reach, params, q, q_lo, k, redundancy_log);
        for l in 0..LANES {
            match params.reduction {
                REDUCE_MIN => best[l] = best[l].min(v[l]),
                REDUCE_MAX => best[l] = best[l].max(v[l]),
                _ => {
                    if v[l] > best[l] {
                        sum[l] = sum[l] * exp_f32(best[l] - v[l]) + 1.0;
                        best[l] = v[l];
                    } else {
                        sum[l] += exp_f32(v[l] - best[l]);
                    }
                }
            }
        }
    }
    if params.reduction == REDUCE_MEAN {
        let n = scene.targets.len() as f32;
        for l in 0..LANES {
            best[l] += ln_f32(sum[l] / n);
        }
    }
    best
}
