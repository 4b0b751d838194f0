//! The metric task's estimator: an EKF for a static target observed by a range-bearing sensor (2D)
//! or a range-azimuth-elevation sensor (3D), with the measurement covariance inflated by `Ψ`.
//!
//! Measurement model at a viewpoint `(q, yaw, pitch)`, `δ = t − q`, `ρ = |δ_xy|`:
//! `h = [r, wrap(atan2(δy, δx) − yaw)]` in 2D, and `h = [r, wrap(atan2(δy, δx) − yaw),
//! atan2(δz, ρ) − pitch]` in 3D. `R_Ψ = diag(σ_d², σ_b²[, σ_b²])·Ψ`, `S = H P Hᵀ + R_Ψ`,
//! `K = P Hᵀ S⁻¹`, `x ← x + K ν` (angles of `ν` wrapped to `(−π, π]`) and the Joseph form
//! `P ← (I − K H) P (I − K H)ᵀ + K R_Ψ Kᵀ`.

use nalgebra::{Matrix3, SMatrix, SVector};

use crate::error::{PermapError, Result};
use crate::geometry::wrap_angle;
use crate::model::sensor::MIN_RANGE;
use crate::scene::{SensorConfig, Vec3, Viewpoint};

/// A measurement: range, azimuth relative to the yaw and elevation relative to the pitch
/// (elevation 0 in 2D).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeBearing {
    pub range: f64,
    pub azimuth: f64,
    pub elevation: f64,
}

/// A Gaussian estimate of a static target; only the top-left `dims × dims` block of `covariance`
/// and the first `dims` components of `mean` are used (the rest is kept at 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Ekf {
    pub dims: usize,
    pub mean: Vec3,
    pub covariance: Matrix3<f64>,
}

/// The noiseless measurement `h(point)` from `view` (see the module doc).
pub fn measure(view: &Viewpoint, point: &Vec3, dims: usize) -> RangeBearing {
    let d = point - view.position;
    if dims == 2 {
        RangeBearing { range: (d.x * d.x + d.y * d.y).sqrt(), azimuth: wrap_angle(d.y.atan2(d.x) - view.yaw), elevation: 0.0 }
    } else {
        let rho = (d.x * d.x + d.y * d.y).sqrt();
        RangeBearing {
            range: d.norm(),
            azimuth: wrap_angle(d.y.atan2(d.x) - view.yaw),
            elevation: wrap_angle(d.z.atan2(rho) - view.pitch),
        }
    }
}

/// The Jacobian `H = ∂h/∂t` at `point` (rows: range, azimuth[, elevation]) in the top-left
/// `dims × dims` block, or `None` when the point is at the sensor (`r ≤ 1e-9`, or in 3D `ρ ≤ 1e-9`,
/// where the bearing is undefined).
pub fn jacobian(view: &Viewpoint, point: &Vec3, dims: usize) -> Option<Matrix3<f64>> {
    let d = point - view.position;
    let rho2 = d.x * d.x + d.y * d.y;
    let rho = rho2.sqrt();
    if rho.is_nan() || rho <= MIN_RANGE {
        return None;
    }
    let mut h = Matrix3::zeros();
    if dims == 2 {
        let r = rho;
        h[(0, 0)] = d.x / r;
        h[(0, 1)] = d.y / r;
        h[(1, 0)] = -d.y / rho2;
        h[(1, 1)] = d.x / rho2;
    } else {
        let r2 = rho2 + d.z * d.z;
        let r = r2.sqrt();
        h[(0, 0)] = d.x / r;
        h[(0, 1)] = d.y / r;
        h[(0, 2)] = d.z / r;
        h[(1, 0)] = -d.y / rho2;
        h[(1, 1)] = d.x / rho2;
        h[(2, 0)] = -d.z * d.x / (r2 * rho);
        h[(2, 1)] = -d.z * d.y / (r2 * rho);
        h[(2, 2)] = rho / r2;
    }
    Some(h)
}

/// The measurement noise variances `[σ_d², σ_b², σ_b²]` (before the factor `Ψ`).
pub fn noise_variances(sensor: &SensorConfig) -> [f64; 3] {
    let (d, b) = (sensor.sigma_range * sensor.sigma_range, sensor.sigma_bearing * sensor.sigma_bearing);
    [d, b, b]
}

pub(crate) fn numerical(msg: impl Into<String>) -> PermapError {
    PermapError::Numerical(msg.into())
}

pub(crate) fn block<const D: usize>(m: &Matrix3<f64>) -> SMatrix<f64, D, D> {
    SMatrix::<f64, D, D>::from_fn(|i, j| m[(i, j)])
}

pub(crate) fn unblock<const D: usize>(m: &SMatrix<f64, D, D>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| if i < D && j < D { m[(i, j)] } else { 0.0 })
}

/// The innovation `z − predicted`, its angles wrapped to `(−π, π]`.
pub fn innovation(z: &RangeBearing, predicted: &RangeBearing) -> [f64; 3] {
    [z.range - predicted.range, wrap_angle(z.azimuth - predicted.azimuth), wrap_angle(z.elevation - predicted.elevation)]
}

/// The Joseph form `(I − K H) P (I − K H)ᵀ + K R Kᵀ`, symmetrised.
pub(crate) fn joseph<const D: usize>(
    p: &SMatrix<f64, D, D>,
    k: &SMatrix<f64, D, D>,
    h: &SMatrix<f64, D, D>,
    r: &SMatrix<f64, D, D>,
) -> SMatrix<f64, D, D> {
    let i_kh = SMatrix::<f64, D, D>::identity() - k * h;
    let p_new = i_kh * p * i_kh.transpose() + k * r * k.transpose();
    (p_new + p_new.transpose()) * 0.5
}

/// The inverse of the symmetric positive definite `s` (by Cholesky), or `Numerical` naming `what`.
pub(crate) fn spd_inverse<const D: usize>(s: &SMatrix<f64, D, D>, what: &str) -> Result<SMatrix<f64, D, D>> {
    if !s.iter().all(|v| v.is_finite()) {
        return Err(numerical(format!("{what} {s} is not finite")));
    }
    s.cholesky()
        .map(|c| c.inverse())
        .filter(|inv| inv.iter().all(|v| v.is_finite()))
        .ok_or_else(|| numerical(format!("{what} {s} is singular or not positive definite")))
}

/// An update's result as the `Ekf`'s `Vec3` and `Matrix3`, once checked: the mean finite and the
/// covariance symmetric positive definite (`Numerical` otherwise).
pub(crate) fn checked_result<const D: usize>(x: &SVector<f64, D>, p: &SMatrix<f64, D, D>) -> Result<(Vec3, Matrix3<f64>)> {
    let mut mean = Vec3::zeros();
    for i in 0..D {
        mean[i] = x[i];
    }
    let covariance = unblock::<D>(p);
    if !mean.iter().all(|v| v.is_finite()) {
        return Err(numerical(format!("the updated mean {mean} is not finite")));
    }
    if !is_spd(&covariance, D) {
        return Err(numerical(format!("the updated covariance {covariance} is not symmetric positive definite")));
    }
    Ok((mean, covariance))
}

/// Whether the top-left `dims × dims` block is finite, symmetric (to 1e-9 relative) and positive
/// definite.
pub fn is_spd(m: &Matrix3<f64>, dims: usize) -> bool {
    let n = dims;
    let scale = (0..n).map(|i| m[(i, i)].abs()).fold(0.0, f64::max);
    for i in 0..n {
        for j in 0..n {
            if !m[(i, j)].is_finite() || (m[(i, j)] - m[(j, i)]).abs() > 1e-9 * scale.max(f64::MIN_POSITIVE) {
                return false;
            }
        }
    }
    match dims {
        2 => block::<2>(m).cholesky().is_some(),
        3 => block::<3>(m).cholesky().is_some(),
        _ => false,
    }
}

/// One EKF update in `D` dimensions; returns the new mean and covariance, or an error.
fn update_fixed<const D: usize>(
    mean: &Vec3,
    covariance: &Matrix3<f64>,
    h: &Matrix3<f64>,
    innovation: &[f64; 3],
    variances: &[f64; 3],
    psi: f64,
) -> Result<(Vec3, Matrix3<f64>)> {
    let p = block::<D>(covariance);
    let h = block::<D>(h);
    let r = SMatrix::<f64, D, D>::from_fn(|i, j| if i == j { variances[i] * psi } else { 0.0 });
    let nu = SVector::<f64, D>::from_fn(|i, _| innovation[i]);
    let s = h * p * h.transpose() + r;
    if !s.iter().all(|v| v.is_finite()) {
        return Err(numerical(format!("the innovation covariance S = {s} is not finite")));
    }
    let s_inv = s
        .cholesky()
        .map(|c| c.inverse())
        .filter(|inv| inv.iter().all(|v| v.is_finite()))
        .ok_or_else(|| numerical(format!("the innovation covariance S = {s} is singular or not positive definite")))?;
    let k = p * h.transpose() * s_inv;
    let x = SVector::<f64, D>::from_fn(|i, _| mean[i]) + k * nu;
    let i_kh = SMatrix::<f64, D, D>::identity() - k * h;
    let p_new = i_kh * p * i_kh.transpose() + k * r * k.transpose();
    let p_new = (p_new + p_new.transpose()) * 0.5;
    let mut mean_new = Vec3::zeros();
    for i in 0..D {
        mean_new[i] = x[i];
    }
    let cov_new = unblock::<D>(&p_new);
    if !mean_new.iter().all(|v| v.is_finite()) {
        return Err(numerical(format!("the updated mean {mean_new} is not finite")));
    }
    if !is_spd(&cov_new, D) {
        return Err(numerical(format!("the updated covariance {cov_new} is not symmetric positive definite")));
    }
    Ok((mean_new, cov_new))
}

impl Ekf {
    /// A new estimate; `covariance`'s top-left block must be symmetric positive definite and
    /// everything finite (`InvalidRequest` otherwise). Entries outside the block are zeroed.
    pub fn new(dims: usize, mean: Vec3, covariance: Matrix3<f64>) -> Result<Ekf> {
        if dims != 2 && dims != 3 {
            return Err(PermapError::InvalidRequest(format!("an EKF has dims 2 or 3, not {dims}")));
        }
        if !mean.iter().take(dims).all(|v| v.is_finite()) {
            return Err(PermapError::InvalidRequest(format!("the EKF mean {mean} is not finite")));
        }
        if !is_spd(&covariance, dims) {
            return Err(PermapError::InvalidRequest(format!(
                "the EKF covariance {covariance} is not symmetric positive definite in its {dims}×{dims} block"
            )));
        }
        let mut m = Vec3::zeros();
        for i in 0..dims {
            m[i] = mean[i];
        }
        let covariance = Matrix3::from_fn(|i, j| if i < dims && j < dims { covariance[(i, j)] } else { 0.0 });
        Ok(Ekf { dims, mean: m, covariance })
    }

    /// The measurement the current mean predicts from `view`.
    pub fn predict_measurement(&self, view: &Viewpoint) -> RangeBearing {
        measure(view, &self.mean, self.dims)
    }

    /// The sensor's noise variances, once `psi`, `z` and the variances are checked finite (and
    /// `psi` and the variances `> 0`): the checks every update makes before it starts.
    pub(crate) fn checked_inputs(&self, z: &RangeBearing, sensor: &SensorConfig, psi: f64) -> Result<[f64; 3]> {
        if !(psi.is_finite() && psi > 0.0) {
            return Err(numerical(format!("the factor psi = {psi} is not finite and > 0")));
        }
        let zs = [z.range, z.azimuth, z.elevation];
        if !zs.iter().take(self.dims).all(|v| v.is_finite()) {
            return Err(numerical(format!("the measurement {z:?} is not finite")));
        }
        let variances = noise_variances(sensor);
        if !variances.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(numerical(format!("the sensor noise variances {variances:?} are not finite and > 0")));
        }
        Ok(variances)
    }

    /// Fuses the measurement `z` taken from `view` with `R_Ψ = R·psi`. On any numerical failure
    /// (the target at the sensor, a singular `S`, a non-finite input or result) it returns
    /// `Numerical` and leaves the state untouched; `psi` must be finite and `> 0`.
    pub fn update(&mut self, view: &Viewpoint, z: &RangeBearing, sensor: &SensorConfig, psi: f64) -> Result<()> {
        let variances = self.checked_inputs(z, sensor, psi)?;
        let h = jacobian(view, &self.mean, self.dims)
            .ok_or_else(|| numerical("the target estimate is at the sensor: the bearing is undefined"))?;
        let innovation = innovation(z, &self.predict_measurement(view));
        let (mean, covariance) = match self.dims {
            2 => update_fixed::<2>(&self.mean, &self.covariance, &h, &innovation, &variances, psi)?,
            _ => update_fixed::<3>(&self.mean, &self.covariance, &h, &innovation, &variances, psi)?,
        };
        self.mean = mean;
        self.covariance = covariance;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let view = Viewpoint { position: Vec3::new(0.3, -0.2, 0.1), yaw: 0.4, pitch: -0.2 };
        for dims in [2, 3] {
            let t = if dims == 2 { Vec3::new(2.0, 1.5, 0.0) } else { Vec3::new(2.0, 1.5, 0.7) };
            let h = jacobian(&view, &t, dims).unwrap();
            let eps = 1e-6;
            for j in 0..dims {
                let mut tp = t;
                tp[j] += eps;
                let mut tm = t;
                tm[j] -= eps;
                let (a, b) = (measure(&view, &tp, dims), measure(&view, &tm, dims));
                let fd = [
                    (a.range - b.range) / (2.0 * eps),
                    (a.azimuth - b.azimuth) / (2.0 * eps),
                    (a.elevation - b.elevation) / (2.0 * eps),
                ];
                for i in 0..dims {
                    assert!((h[(i, j)] - fd[i]).abs() < 1e-7, "dims {dims} H[{i},{j}] = {} vs {}", h[(i, j)], fd[i]);
                }
            }
        }
    }

    #[test]
    fn target_at_sensor_is_an_error_and_keeps_state() {
        let mut ekf = Ekf::new(2, Vec3::new(1.0, 1.0, 0.0), Matrix3::identity()).unwrap();
        let before = ekf.clone();
        let view = Viewpoint::planar(1.0, 1.0, 0.0);
        let z = RangeBearing { range: 0.1, azimuth: 0.0, elevation: 0.0 };
        assert!(matches!(ekf.update(&view, &z, &SensorConfig::default(), 1.0), Err(PermapError::Numerical(_))));
        assert_eq!(ekf, before);
        let view = Viewpoint::planar(0.0, 0.0, 0.0);
        let z = RangeBearing { range: f64::NAN, azimuth: 0.0, elevation: 0.0 };
        assert!(ekf.update(&view, &z, &SensorConfig::default(), 1.0).is_err());
        assert!(
            ekf.update(
                &view,
                &RangeBearing { range: 1.0, azimuth: 0.0, elevation: 0.0 },
                &SensorConfig::default(),
                f64::INFINITY
            )
            .is_err()
        );
        assert_eq!(ekf, before);
    }

    #[test]
    fn rejects_bad_covariance() {
        assert!(Ekf::new(2, Vec3::zeros(), Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0)).is_err());
        assert!(Ekf::new(3, Vec3::zeros(), Matrix3::from_diagonal(&Vec3::new(1.0, 1.0, 0.0))).is_err());
        assert!(Ekf::new(4, Vec3::zeros(), Matrix3::identity()).is_err());
    }
}
