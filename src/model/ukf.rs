//! The unscented update: the measurement's mean and covariance from sigma points of the prior.
//!
//! For the prior `N(x₀, P₀)` in `n = D` dimensions, with the spread `c = α²(n + κ)` and
//! `λ = c − n`: the `2n + 1` sigma points are `X₀ = x₀` and `x₀ ± (√(c P₀))ᵢ` (the columns of the
//! Cholesky factor), with mean weights `W₀ = λ/c`, `Wᵢ = 1/(2c)` and covariance weights
//! `W₀ᶜ = W₀ + 1 − α² + β`, `Wᵢᶜ = Wᵢ`. Each point is measured, `Zᵢ = h(Xᵢ)`; the predicted
//! range is `Σ Wᵢ Zᵢ`, and each predicted angle is the weighted circular mean
//! `atan2(Σ Wᵢ sin Zᵢ, Σ Wᵢ cos Zᵢ)`, so that bearings on both sides of `±π` average to `±π`
//! and not to 0. With the deviations `dZᵢ = Zᵢ − ẑ` (angles wrapped) and `dXᵢ = Xᵢ − x₀`:
//! `S = Σ Wᵢᶜ dZᵢ dZᵢᵀ + R_Ψ`, `P_xz = Σ Wᵢᶜ dXᵢ dZᵢᵀ`, `K = P_xz S⁻¹` and `x = x₀ + K ν`
//! (`ν = z − ẑ`, angles wrapped). The covariance is the Joseph form of the statistically
//! linearised measurement, `H = P_xzᵀ P₀⁻¹` and `R_eff = S − H P₀ Hᵀ` (the noise plus the spread
//! the linearisation leaves out), which equals `P₀ − K S Kᵀ` and keeps its symmetry.
//!
//! Every failure is `Numerical` and keeps the state: a spread `c ≤ 0`, a sigma-point covariance
//! `c P₀` that is not positive definite, a sigma point at the sensor (its bearing undefined),
//! bearings whose weighted circular mean is undefined, an `S` that is not positive definite, or a
//! result that is not finite or not positive definite.

use nalgebra::{Matrix3, SMatrix, SVector};

use crate::error::Result;
use crate::model::ekf::{RangeBearing, block, checked_result, innovation, jacobian, joseph, measure, numerical, spd_inverse};
use crate::scene::{Vec3, Viewpoint};

/// The sigma points' parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SigmaParameters {
    pub alpha: f64,
    pub beta: f64,
    pub kappa: f64,
}

/// The weighted circular mean of the angles `a` (weights `w`, summing to 1), or `None` when the
/// weighted resultant is too short for a direction (the angles spread around the circle).
pub fn circular_mean(a: &[f64], w: &[f64]) -> Option<f64> {
    let (s, c) = a.iter().zip(w).fold((0.0, 0.0), |(s, c), (a, w)| (s + w * a.sin(), c + w * a.cos()));
    let length = s.hypot(c);
    (length.is_finite() && length > 1e-9).then(|| s.atan2(c))
}

/// The unscented update in `D` dimensions from the prior `(mean, covariance)`; the measurement
/// noise is `diag(variances)·psi`.
pub(crate) fn update_fixed<const D: usize>(
    mean: &Vec3,
    covariance: &Matrix3<f64>,
    view: &Viewpoint,
    z: &RangeBearing,
    variances: &[f64; 3],
    psi: f64,
    sigma: &SigmaParameters,
) -> Result<(Vec3, Matrix3<f64>)> {
    let n = D as f64;
    let c = sigma.alpha * sigma.alpha * (n + sigma.kappa);
    if !(c.is_finite() && c > 0.0) {
        return Err(numerical(format!(
            "the sigma-point spread alpha^2 (n + kappa) = {c} is not positive (alpha {}, kappa {}, n {D})",
            sigma.alpha, sigma.kappa
        )));
    }
    let p0 = block::<D>(covariance);
    let x0 = SVector::<f64, D>::from_fn(|i, _| mean[i]);
    let scaled = p0 * c;
    let root = scaled
        .cholesky()
        .map(|ch| ch.l())
        .filter(|l| l.iter().all(|v| v.is_finite()))
        .ok_or_else(|| numerical(format!("the sigma-point covariance c·P = {scaled} is not positive definite")))?;
    let w_mean0 = (c - n) / c;
    let w_cov0 = w_mean0 + 1.0 - sigma.alpha * sigma.alpha + sigma.beta;
    let w_i = 0.5 / c;
    let mut points = Vec::with_capacity(2 * D + 1);
    points.push(x0);
    for i in 0..D {
        points.push(x0 + root.column(i));
        points.push(x0 - root.column(i));
    }
    let w_mean: Vec<f64> = (0..points.len()).map(|i| if i == 0 { w_mean0 } else { w_i }).collect();
    let w_cov: Vec<f64> = (0..points.len()).map(|i| if i == 0 { w_cov0 } else { w_i }).collect();
    let mut measured = Vec::with_capacity(points.len());
    for x in &points {
        let p = Vec3::from_fn(|i, _| if i < D { x[i] } else { 0.0 });
        if jacobian(view, &p, D).is_none() {
            return Err(numerical("a sigma point is at the sensor: its bearing is undefined"));
        }
        let m = measure(view, &p, D);
        measured.push([m.range, m.azimuth, m.elevation]);
    }
    let mut predicted = [0.0; 3];
    predicted[0] = measured.iter().zip(&w_mean).map(|(m, w)| w * m[0]).sum();
    for (a, slot) in predicted.iter_mut().enumerate().take(D).skip(1) {
        let angles: Vec<f64> = measured.iter().map(|m| m[a]).collect();
        *slot = circular_mean(&angles, &w_mean)
            .ok_or_else(|| numerical("the sigma points' bearings spread around the circle: their mean is undefined"))?;
    }
    let predicted = RangeBearing { range: predicted[0], azimuth: predicted[1], elevation: predicted[2] };
    let mut s = SMatrix::<f64, D, D>::from_fn(|i, j| if i == j { variances[i] * psi } else { 0.0 });
    let mut p_xz = SMatrix::<f64, D, D>::zeros();
    for ((x, m), w) in points.iter().zip(&measured).zip(&w_cov) {
        let dz = innovation(&RangeBearing { range: m[0], azimuth: m[1], elevation: m[2] }, &predicted);
        let dz = SVector::<f64, D>::from_fn(|i, _| dz[i]);
        s += dz * dz.transpose() * *w;
        p_xz += (x - x0) * dz.transpose() * *w;
    }
    let s = (s + s.transpose()) * 0.5;
    let s_inv = spd_inverse(&s, "the sigma points' innovation covariance S =")?;
    let k = p_xz * s_inv;
    let nu = innovation(z, &predicted);
    let x = x0 + k * SVector::<f64, D>::from_fn(|i, _| nu[i]);
    let p0_inv = spd_inverse(&p0, "the prior covariance")?;
    let h = p_xz.transpose() * p0_inv;
    let r_eff = s - h * p0 * h.transpose();
    let p = joseph(&p0, &k, &h, &r_eff);
    checked_result(&x, &p)
}
