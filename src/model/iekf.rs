//! The iterated EKF update: Gauss–Newton on the MAP objective of one measurement.
//!
//! With the prior `N(x₀, P₀)` and the measurement `z = h(x) + N(0, R_Ψ)`, the posterior mode
//! minimises
//!
//! `J(x) = ½ (x − x₀)ᵀ P₀⁻¹ (x − x₀) + ½ ν(x)ᵀ R_Ψ⁻¹ ν(x)`,  `ν(x) = z − h(x)` (angles wrapped).
//!
//! A Gauss–Newton step from the iterate `xᵢ` relinearises `h` there (`Hᵢ = ∂h/∂x(xᵢ)`):
//! `Kᵢ = P₀ Hᵢᵀ (Hᵢ P₀ Hᵢᵀ + R_Ψ)⁻¹` and `x̃ = x₀ + Kᵢ (ν(xᵢ) + Hᵢ (xᵢ − x₀))`; the first step
//! from `x₀` is the EKF's. A step is taken only when it lowers `J`: the step `x̃ − xᵢ` is halved
//! up to [`MAX_HALVINGS`] times until it does, and when none does the iteration stops at the last
//! good iterate (the guard: `J` never rises). The iteration stops when a step's length in the
//! prior's metric, `√(Δᵀ P₀⁻¹ Δ)`, is at most the step tolerance; reaching the iteration cap
//! before that is a `Numerical` error ("did not converge") and the state is kept.
//!
//! A small step is not enough: the iteration must also have reached a stationary point of `J`,
//! its gradient `g = P₀⁻¹ (x − x₀) − Hᵀ R_Ψ⁻¹ ν(x)` of length `√(gᵀ P₀ g)` at most
//! [`STATIONARY_TOLERANCE`] (a Gauss–Newton fixed point is exactly `g = 0`). The range-bearing `J`
//! has a second kind of limit point: the sensor itself, where `h` is undefined. Along the measured
//! bearing's ray the bearing residual is 0 and `J` stays finite down to the sensor, so when the prior
//! lies behind or beside the sensor and the measurement contradicts it, the infimum of `J` is at the
//! sensor. Gauss–Newton walks there, halving its distance each step, while the bearing's curvature
//! `1/(ρ² σ_b²)` grows and the steps shrink below any tolerance; the Joseph covariance at such an
//! iterate has a width of `ρ σ_b` across the ray (a NEES of 1e13 and more). The gradient there is
//! the prior's pull, far from 0, so this ends in `Numerical` ("no stationary point") and the state
//! is kept, as any failure does. The covariance is the Joseph form with `K` and `H` at the final
//! iterate: `P = (I − K H) P₀ (I − K H)ᵀ + K R_Ψ Kᵀ`.
//!
//! Two optional guards replace the mode by the EKF's single step (`crate::model::estimator`,
//! `EstimatorSettings`; both off by default). The consistency gate: for a linear `h`,
//! `min J = ½ ν₀ᵀ S⁻¹ ν₀`, half the normalised innovation squared, so `2 J(x̂)` at the mode is `χ²`
//! with as many degrees of freedom as the measurement has components (`D`). Above the `χ²_D`
//! quantile at the gate's probability (0.999: one consistent measurement in a thousand) the
//! measurement contradicts the prior, and the iteration, which solves the wrong objective exactly,
//! follows it all the way to the mode. The minimum range guard: a mode nearer the view than the
//! sensor's minimum range is where the sensor could not have detected the target, and there the
//! range-bearing model is so curved that the covariance at the mode (`ρ σ_b` wide across the ray)
//! is far too narrow. The simulator's cases of both, and what each guard does to the experiments,
//! are in docs/experiments.md ("Estimators").

use nalgebra::{Matrix3, SMatrix, SVector};

use crate::error::Result;
use crate::model::ekf::{block, checked_result, innovation, jacobian, joseph, measure, numerical, spd_inverse};
use crate::scene::{Vec3, Viewpoint};
use crate::stats::chi2_quantile;

/// How many times a step that does not lower the objective is halved before the iteration stops
/// at the last good iterate.
pub const MAX_HALVINGS: usize = 30;

/// The largest gradient of `J`, in the prior's metric `√(gᵀ P₀ g)`, at which a converged
/// iteration counts as a stationary point. At a genuine minimum the step tolerance `ε` leaves a
/// gradient of at most `(1 + λ) ε`, `λ` the largest ratio of the measurement's information to the
/// prior's (below 10⁴ for any prior wider than a hundredth of the sensor's noise); at the sensor
/// it is the prior's pull, of order its distance in prior standard deviations.
pub const STATIONARY_TOLERANCE: f64 = 1e-2;

/// The iteration's limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationLimits {
    /// At least 1; with 1 the update is the EKF's.
    pub max_iterations: usize,
    /// The largest step, in the prior's standard deviations (`√(Δᵀ P₀⁻¹ Δ)`), that counts as
    /// converged.
    pub step_tolerance: f64,
}

/// What an iterated update did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationReport {
    /// Gauss–Newton steps taken (each a linearisation).
    pub iterations: usize,
    /// The objective `J` at the prior mean and at the result.
    pub objective_at_prior: f64,
    pub objective: f64,
    /// Whether the guard stopped the iteration (no halving of a step lowered `J`).
    pub stalled: bool,
    /// The length `√(gᵀ P₀ g)` of the objective's gradient at the result.
    pub gradient: f64,
    /// The gate's statistic `2 J(x̂)` at the mode (`χ²_D` for a consistent linear measurement).
    pub consistency: f64,
    /// Whether a guard (the consistency gate or the minimum range guard) replaced the mode by the
    /// EKF's step.
    pub fell_back_to_ekf: bool,
}

/// Whether `2 J(x̂)` of an iteration in `dims` dimensions is above the `χ²_dims(p)` quantile: the
/// measurement contradicts the prior at the level `p`.
pub fn contradicts_prior(report: &IterationReport, dims: usize, p: f64) -> bool {
    !(report.consistency <= chi2_quantile(dims as f64, p))
}

/// The MAP objective `J(x)` of the module doc; `+∞` where `h` is undefined (the point at the
/// sensor).
pub fn map_objective<const D: usize>(
    x: &SVector<f64, D>,
    x0: &SVector<f64, D>,
    p0_inv: &SMatrix<f64, D, D>,
    view: &Viewpoint,
    z: &crate::model::ekf::RangeBearing,
    r_diag: &[f64; 3],
) -> f64 {
    let point = to_vec3(x);
    if jacobian(view, &point, D).is_none() {
        return f64::INFINITY;
    }
    let nu = innovation(z, &measure(view, &point, D));
    let d = x - x0;
    let prior = (d.transpose() * p0_inv * d)[(0, 0)];
    let likelihood: f64 = (0..D).map(|i| nu[i] * nu[i] / r_diag[i]).sum();
    let j = 0.5 * (prior + likelihood);
    if j.is_nan() { f64::INFINITY } else { j }
}

fn to_vec3<const D: usize>(x: &SVector<f64, D>) -> Vec3 {
    let mut v = Vec3::zeros();
    for i in 0..D {
        v[i] = x[i];
    }
    v
}

/// The iterated update in `D` dimensions from the prior `(mean, covariance)`; the measurement
/// noise is `diag(variances)·psi`. Returns the new mean and covariance and what the iteration did.
pub(crate) fn update_fixed<const D: usize>(
    mean: &Vec3,
    covariance: &Matrix3<f64>,
    view: &Viewpoint,
    z: &crate::model::ekf::RangeBearing,
    variances: &[f64; 3],
    psi: f64,
    limits: &IterationLimits,
) -> Result<(Vec3, Matrix3<f64>, IterationReport)> {
    let p0 = block::<D>(covariance);
    let x0 = SVector::<f64, D>::from_fn(|i, _| mean[i]);
    let r_diag = [variances[0] * psi, variances[1] * psi, variances[2] * psi];
    let r = SMatrix::<f64, D, D>::from_fn(|i, j| if i == j { r_diag[i] } else { 0.0 });
    let p0_inv = spd_inverse(&p0, "the prior covariance")?;
    let undefined = || numerical("the target estimate is at the sensor: the bearing is undefined");
    // The gain and Jacobian at an iterate.
    let linearise = |x: &SVector<f64, D>| -> Result<(SMatrix<f64, D, D>, SMatrix<f64, D, D>)> {
        let h = block::<D>(&jacobian(view, &to_vec3(x), D).ok_or_else(undefined)?);
        let s_inv = spd_inverse(&(h * p0 * h.transpose() + r), "the innovation covariance S =")?;
        Ok((p0 * h.transpose() * s_inv, h))
    };
    let objective = |x: &SVector<f64, D>| map_objective(x, &x0, &p0_inv, view, z, &r_diag);
    let mut x = x0;
    let objective_at_prior = objective(&x0);
    if !objective_at_prior.is_finite() {
        return Err(undefined());
    }
    let mut j = objective_at_prior;
    let mut report = IterationReport {
        iterations: 0,
        objective_at_prior,
        objective: j,
        stalled: false,
        gradient: f64::NAN,
        consistency: f64::NAN,
        fell_back_to_ekf: false,
    };
    let mut converged = false;
    while report.iterations < limits.max_iterations {
        let (k, h) = linearise(&x)?;
        let nu = innovation(z, &measure(view, &to_vec3(&x), D));
        let nu = SVector::<f64, D>::from_fn(|i, _| nu[i]);
        let full = x0 + k * (nu + h * (x - x0)) - x;
        if !full.iter().all(|v| v.is_finite()) {
            return Err(numerical(format!("an iterated update's step {full} is not finite")));
        }
        report.iterations += 1;
        let mut step = full;
        let mut accepted = None;
        for _ in 0..=MAX_HALVINGS {
            let candidate = x + step;
            let jc = objective(&candidate);
            if jc < j {
                accepted = Some((candidate, jc));
                break;
            }
            step *= 0.5;
        }
        let Some((candidate, jc)) = accepted else {
            report.stalled = true;
            converged = true;
            break;
        };
        x = candidate;
        j = jc;
        let length = (step.transpose() * p0_inv * step)[(0, 0)].max(0.0).sqrt();
        if length <= limits.step_tolerance {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(numerical(format!(
            "the iterated update did not converge in {} iterations (step tolerance {})",
            limits.max_iterations, limits.step_tolerance
        )));
    }
    report.objective = j;
    let (k, h) = linearise(&x)?;
    let nu = innovation(z, &measure(view, &to_vec3(&x), D));
    let nu = SVector::<f64, D>::from_fn(|i, _| nu[i] / r_diag[i]);
    let gradient = p0_inv * (x - x0) - h.transpose() * nu;
    report.gradient = (gradient.transpose() * p0 * gradient)[(0, 0)].max(0.0).sqrt();
    if !(report.gradient <= STATIONARY_TOLERANCE) {
        let rho = (to_vec3(&x) - view.position).xy().norm();
        return Err(numerical(format!(
            "the iterated update found no stationary point of its objective (gradient {:.3e} in prior units after {} \
             iterations, {rho:.3e} m from the sensor): the measurement contradicts the prior",
            report.gradient, report.iterations
        )));
    }
    report.consistency = 2.0 * j;
    let p = joseph(&p0, &k, &h, &r);
    let (mean, covariance) = checked_result(&x, &p)?;
    Ok((mean, covariance, report))
}
