//! The `f64` reference of the information gain and the utility of a candidate (MODEL.md "Utility of
//! a candidate"), written the long way and independently of the shaders; the closed forms the fast
//! paths use are here too, as separate functions, so that tests can show that both agree.
//!
//! Conventions: a target that is not visible ([`crate::model::sensor::is_visible`]) or is fully
//! hidden by the map ([`crate::model::visibility::fully_hidden`]) adds exactly 0 and costs no
//! factor evaluation; in 3D a visible target with `ρ = |δ_xy| ≤ 1e-9` (straight above or below
//! the sensor, azimuth undefined) adds 0 to the metric gain; a semantic gain of a target without
//! `class_probs` is 0 (the planner refuses such a request before it gets here). Beliefs are
//! normalised before use.

use nalgebra::{DMatrix, Matrix3};
use rayon::prelude::*;

use crate::model::categorical::{entropy, fuse, sum_p_ln_p};
use crate::model::ekf::{jacobian, noise_variances};
use crate::model::factors;
use crate::model::sensor::{is_visible, predicted_confidences, true_class_confidence};
use crate::model::visibility::fully_hidden;
use crate::scene::{Scene, SensorConfig, Vec3, Viewpoint};
pub use crate::vocab::Task;

/// The measurement information `J = Hᵀ diag(1/σ_d², 1/σ_b²[, 1/σ_b²]) H` of a target at `target`
/// seen from `view` (before the division by `Ψ`), or `None` where `H` is undefined.
pub fn measurement_information(sensor: &SensorConfig, view: &Viewpoint, target: &Vec3, dims: usize) -> Option<Matrix3<f64>> {
    let h = jacobian(view, target, dims)?;
    let v = noise_variances(sensor);
    let w = Matrix3::from_diagonal(&Vec3::new(1.0 / v[0], 1.0 / v[1], if dims == 3 { 1.0 / v[2] } else { 0.0 }));
    Some(h.transpose() * w * h)
}

fn top_block(m: &Matrix3<f64>, dims: usize) -> DMatrix<f64> {
    DMatrix::from_fn(dims, dims, |i, j| m[(i, j)])
}

/// The metric gain `½ ln(det P / det P′)`, `P′ = (P⁻¹ + Hᵀ R_Ψ⁻¹ H)⁻¹`, with general nalgebra
/// matrices: `P` the target's covariance, `R_Ψ⁻¹ = diag(1/σ²)/Ψ`. Returns 0 if the target is not
/// visible, if `H` is undefined, or if a matrix is singular.
pub fn metric_gain(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    if !sees(scene, view, k) {
        return 0.0;
    }
    metric_gain_visible(scene, k, view, psi)
}

fn metric_gain_visible(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    let dims = scene.dims;
    let t = &scene.targets[k];
    let Some(h) = jacobian(view, &t.position, dims) else {
        return 0.0;
    };
    let h = top_block(&h, dims);
    let v = noise_variances(&scene.sensor);
    let r_inv = DMatrix::from_fn(dims, dims, |i, j| if i == j { 1.0 / (v[i] * psi) } else { 0.0 });
    let p = top_block(&t.covariance, dims);
    let Some(p_inv) = p.clone().try_inverse() else {
        return 0.0;
    };
    let Some(p_post) = (p_inv + h.transpose() * r_inv * &h).try_inverse() else {
        return 0.0;
    };
    0.5 * (p.determinant() / p_post.determinant()).ln()
}

/// The closed form `½ ln det(I + A)`, `A = P·J/Ψ`, with `det(I + A) = 1 + tr A + det A` (2×2) or
/// `1 + tr A + ½(tr²A − tr A²) + det A` (3×3), through `log1p`. `P` and `J` are read in their
/// top-left `dims × dims` block.
pub fn metric_gain_closed_form(dims: usize, covariance: &Matrix3<f64>, information: &Matrix3<f64>, psi: f64) -> f64 {
    let a = covariance * information / psi;
    let tr = a[(0, 0)] + a[(1, 1)] + if dims == 3 { a[(2, 2)] } else { 0.0 };
    let x = if dims == 2 {
        tr + (a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)])
    } else {
        let tr_a2 = (a * a).trace();
        tr + 0.5 * (tr * tr - tr_a2) + a.determinant()
    };
    0.5 * x.ln_1p()
}

/// The semantic gain `H(x) − Σ_c x_c H(fuse(x, m^(c), 1/Ψ))`, computed the long way (a fused
/// vector per class). Returns 0 if the target is not visible or has no `class_probs`.
pub fn semantic_gain(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    if !sees(scene, view, k) {
        return 0.0;
    }
    semantic_gain_visible(scene, k, view, psi)
}

fn normalised(p: &[f64]) -> Vec<f64> {
    let s: f64 = p.iter().sum();
    p.iter().map(|v| v / s).collect()
}

fn semantic_gain_visible(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    let t = &scene.targets[k];
    let Some(probs) = &t.class_probs else {
        return 0.0;
    };
    let x = normalised(probs);
    let n = x.len();
    let distance = distance(scene, view, &t.position);
    let alpha = 1.0 / psi;
    let mut expected = 0.0;
    for (c, &xc) in x.iter().enumerate() {
        if xc == 0.0 {
            continue;
        }
        let m = predicted_confidences(&scene.sensor, distance, c, n);
        match fuse(&x, &m, alpha) {
            Ok(post) => expected += xc * entropy(&post),
            Err(_) => return 0.0,
        }
    }
    entropy(&x) - expected
}

/// The closed form of the semantic gain for a belief `x` (normalised here), the predicted
/// confidence `p` of the true class (the `C − 1` others get `(1 − p)/(C − 1)`) and `α`: with
/// `S = Σ x ln x`, `a = p^α`, `b = ((1−p)/(C−1))^α` and `Z = a x_c + b (1 − x_c)`,
/// `H(fuse) = ln Z − (a x_c ln a + b (1 − x_c) ln b)/Z − (a x_c ln x_c + b (S − x_c ln x_c))/Z`
/// (evaluated with `a, b` scaled by `max(a, b)`).
pub fn semantic_gain_closed_form(belief: &[f64], confidence: f64, alpha: f64) -> f64 {
    let x = normalised(belief);
    let n = x.len();
    if n < 2 {
        return 0.0;
    }
    let s = sum_p_ln_p(&x);
    let la = alpha * confidence.ln();
    let lb = alpha * ((1.0 - confidence) / (n - 1) as f64).ln();
    let m = la.max(lb);
    let (a, b) = ((la - m).exp(), (lb - m).exp());
    let mut expected = 0.0;
    for &xc in &x {
        if xc == 0.0 {
            continue;
        }
        let xlx = xc * xc.ln();
        let rest = 1.0 - xc;
        let z = a * xc + b * rest;
        let h = m + z.ln() - (a * xc * la + b * rest * lb) / z - (a * xlx + b * (s - xlx)) / z;
        expected += xc * h;
    }
    -s - expected
}

/// Whether `view` measures target `k`: in range and field of view, and not fully hidden by the map.
pub fn sees(scene: &Scene, view: &Viewpoint, k: usize) -> bool {
    is_visible(scene, view, &scene.targets[k].position) && !fully_hidden(scene, k, &view.position)
}

fn distance(scene: &Scene, view: &Viewpoint, target: &Vec3) -> f64 {
    let d = target - view.position;
    if scene.dims == 2 { (d.x * d.x + d.y * d.y).sqrt() } else { d.norm() }
}

/// The gain of every target from `view` for `task`, with `Ψ` from [`factors::psi`] (evaluated only
/// for visible targets).
pub fn target_gains(scene: &Scene, view: &Viewpoint, task: Task) -> Vec<f64> {
    (0..scene.targets.len())
        .map(|k| {
            if !sees(scene, view, k) {
                return 0.0;
            }
            let psi = factors::psi(scene, k, &view.position);
            match task {
                Task::Metric => metric_gain_visible(scene, k, view, psi),
                Task::Semantic => semantic_gain_visible(scene, k, view, psi),
            }
        })
        .collect()
}

/// `U(q) = Σ_k IG_k(q)`.
pub fn utility(scene: &Scene, view: &Viewpoint, task: Task) -> f64 {
    target_gains(scene, view, task).iter().sum()
}

/// The utility of every candidate, in order (parallel over candidates).
pub fn utilities(scene: &Scene, cands: &[Viewpoint], task: Task) -> Vec<f64> {
    cands.par_iter().map(|c| utility(scene, c, task)).collect()
}

/// The index and value of the largest utility (ties: the lowest index; NaN is skipped), or `None`
/// for an empty (or all-NaN) slice: [`crate::vocab::argmax`], the rule of every path.
pub fn best(utilities: &[f64]) -> Option<(usize, f64)> {
    crate::vocab::argmax(utilities).map(|b| (b.index, b.utility))
}

/// The closed-form semantic gain of target `k` from `view` (0 if not visible), for comparisons
/// with [`semantic_gain`].
pub fn semantic_gain_closed_form_at(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    let t = &scene.targets[k];
    let Some(probs) = &t.class_probs else {
        return 0.0;
    };
    if !sees(scene, view, k) {
        return 0.0;
    }
    let p = true_class_confidence(&scene.sensor, distance(scene, view, &t.position));
    semantic_gain_closed_form(probs, p, 1.0 / psi)
}

/// The closed-form metric gain of target `k` from `view` (0 if not visible), for comparisons with
/// [`metric_gain`].
pub fn metric_gain_closed_form_at(scene: &Scene, k: usize, view: &Viewpoint, psi: f64) -> f64 {
    let t = &scene.targets[k];
    if !sees(scene, view, k) {
        return 0.0;
    }
    match measurement_information(&scene.sensor, view, &t.position, scene.dims) {
        Some(j) => metric_gain_closed_form(scene.dims, &t.covariance, &j, psi),
        None => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_prefers_lowest_index_on_ties() {
        assert_eq!(best(&[1.0, 3.0, 3.0, 2.0]), Some((1, 3.0)));
        assert_eq!(best(&[]), None);
        assert_eq!(best(&[f64::NAN, 0.0]), Some((1, 0.0)));
    }

    #[test]
    fn semantic_closed_form_matches_long_way() {
        let x = [0.5, 0.2, 0.2, 0.1];
        let p = 0.8;
        for alpha in [1.0, 0.5, 0.1, 1e-3] {
            let long = {
                let n = x.len();
                let mut e = 0.0;
                for c in 0..n {
                    let m: Vec<f64> = (0..n).map(|i| if i == c { p } else { (1.0 - p) / (n - 1) as f64 }).collect();
                    e += x[c] * entropy(&fuse(&x, &m, alpha).unwrap());
                }
                entropy(&x) - e
            };
            let closed = semantic_gain_closed_form(&x, p, alpha);
            assert!((long - closed).abs() < 1e-12, "alpha {alpha}: {long} vs {closed}");
        }
    }
}
