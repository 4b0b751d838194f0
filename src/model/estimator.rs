//! The metric task's measurement updates and how to choose one: the EKF (the paper's filter,
//! [`Ekf::update`]), the iterated EKF ([`crate::model::iekf`]) and the unscented update
//! ([`crate::model::ukf`]). All three fuse one range-bearing measurement with `R_Ψ = R·Ψ` into the
//! same Gaussian state, write the covariance in Joseph form, wrap angles, and on any numerical
//! failure return `Numerical` and keep the state.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};
use crate::model::ekf::{Ekf, RangeBearing};
use crate::model::iekf::{self, IterationLimits, IterationReport};
use crate::model::ukf::{self, SigmaParameters};
use crate::scene::{SensorConfig, Viewpoint};

/// Which measurement update an [`Ekf`] state is fused with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// The extended Kalman filter, linearised once at the prior mean: the paper's filter, bit for
    /// bit.
    Ekf,
    /// The iterated EKF: Gauss–Newton on the MAP objective, relinearised at each iterate. The
    /// default: fed the simulator's exact noise it is the one estimator whose final NEES is inside
    /// the 95% interval on every seed 0-3 for Basic and Complete (docs/experiments.md).
    #[default]
    Iekf,
    /// The unscented update (sigma points).
    Ukf,
}

impl EstimatorKind {
    /// Every kind.
    pub const ALL: [EstimatorKind; 3] = [EstimatorKind::Ekf, EstimatorKind::Iekf, EstimatorKind::Ukf];

    /// `ekf`, `iekf` or `ukf`: the name the command line, Python and `summary.json` use.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Ekf => "ekf",
            EstimatorKind::Iekf => "iekf",
            EstimatorKind::Ukf => "ukf",
        }
    }
}

impl fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for EstimatorKind {
    type Err = PermapError;
    /// Case-insensitive.
    fn from_str(s: &str) -> Result<EstimatorKind> {
        let key = s.trim().to_ascii_lowercase();
        EstimatorKind::ALL
            .into_iter()
            .find(|k| k.name() == key)
            .ok_or_else(|| PermapError::InvalidRequest(format!("unknown estimator {s:?}; expected ekf, iekf or ukf")))
    }
}

/// An update's kind and parameters. Defaults: the iterated EKF with at most 20 Gauss–Newton steps,
/// a step tolerance of 1e-6 prior standard deviations, and neither guard that replaces the mode by
/// the EKF's step ([`crate::model::iekf`]; why they are off: docs/experiments.md);
/// the unscented update with `α = 1`,
/// `β = 2` (optimal for a Gaussian prior) and `κ = 3 − n` (Julier's choice: the sigma points then
/// match the Gaussian's fourth moments; `None` here).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorSettings {
    pub kind: EstimatorKind,
    /// The iterated EKF's cap on Gauss–Newton steps (at least 1); reaching it unconverged is an
    /// error that keeps the state.
    pub iekf_max_iterations: usize,
    /// The iterated EKF's convergence threshold on a step's length `√(Δᵀ P₀⁻¹ Δ)` (≥ 0).
    pub iekf_step_tolerance: f64,
    /// The iterated EKF's consistency gate: the probability in (0, 1) of the `χ²_D` quantile above
    /// which `2 J` at the posterior mode makes the update the EKF's step; `None` (the default): no
    /// gate.
    pub iekf_consistency_gate: Option<f64>,
    /// Whether a posterior mode nearer the view than the sensor's minimum range makes the update the
    /// EKF's step (default false).
    pub iekf_min_range_guard: bool,
    pub ukf_alpha: f64,
    pub ukf_beta: f64,
    /// `None`: `3 − n` for an `n`-dimensional state.
    pub ukf_kappa: Option<f64>,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        EstimatorSettings::of(EstimatorKind::default())
    }
}

impl EstimatorSettings {
    /// `kind` with the default parameters.
    pub fn of(kind: EstimatorKind) -> EstimatorSettings {
        EstimatorSettings {
            kind,
            iekf_max_iterations: 20,
            iekf_step_tolerance: 1e-6,
            iekf_consistency_gate: None,
            iekf_min_range_guard: false,
            ukf_alpha: 1.0,
            ukf_beta: 2.0,
            ukf_kappa: None,
        }
    }

    /// Rejects parameters no update can run with (`InvalidRequest`, naming the field).
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(PermapError::InvalidRequest(m));
        if self.iekf_max_iterations == 0 {
            return bad("iekf_max_iterations: 0; expected at least 1".into());
        }
        if !(self.iekf_step_tolerance.is_finite() && self.iekf_step_tolerance >= 0.0) {
            return bad(format!("iekf_step_tolerance: {}; expected a finite number >= 0", self.iekf_step_tolerance));
        }
        if let Some(p) = self.iekf_consistency_gate.filter(|p| !(*p > 0.0 && *p < 1.0)) {
            return bad(format!("iekf_consistency_gate: {p}; expected a probability strictly between 0 and 1"));
        }
        if !(self.ukf_alpha.is_finite() && self.ukf_alpha > 0.0) {
            return bad(format!("ukf_alpha: {}; expected a finite number > 0", self.ukf_alpha));
        }
        if !self.ukf_beta.is_finite() {
            return bad(format!("ukf_beta: {}; expected a finite number", self.ukf_beta));
        }
        if let Some(k) = self.ukf_kappa.filter(|k| !k.is_finite()) {
            return bad(format!("ukf_kappa: {k}; expected a finite number"));
        }
        Ok(())
    }

    fn limits(&self) -> IterationLimits {
        IterationLimits { max_iterations: self.iekf_max_iterations, step_tolerance: self.iekf_step_tolerance }
    }

    fn sigma(&self, dims: usize) -> SigmaParameters {
        SigmaParameters { alpha: self.ukf_alpha, beta: self.ukf_beta, kappa: self.ukf_kappa.unwrap_or(3.0 - dims as f64) }
    }
}

impl Ekf {
    /// Fuses `z` from `view` with `R_Ψ = R·psi` by the update `kind` (default parameters). `Ekf`
    /// is exactly [`Ekf::update`]. On any failure it returns `Numerical` and keeps the state.
    pub fn update_with(
        &mut self,
        kind: EstimatorKind,
        view: &Viewpoint,
        z: &RangeBearing,
        sensor: &SensorConfig,
        psi: f64,
    ) -> Result<()> {
        self.update_with_settings(&EstimatorSettings::of(kind), view, z, sensor, psi).map(|_| ())
    }

    /// [`Ekf::update_with`] with explicit parameters; for the iterated EKF it also returns what
    /// the iteration did. Parameters that fail [`EstimatorSettings::check`] are `InvalidRequest`.
    pub fn update_with_settings(
        &mut self,
        settings: &EstimatorSettings,
        view: &Viewpoint,
        z: &RangeBearing,
        sensor: &SensorConfig,
        psi: f64,
    ) -> Result<Option<IterationReport>> {
        settings.check()?;
        if settings.kind == EstimatorKind::Ekf {
            return self.update(view, z, sensor, psi).map(|_| None);
        }
        let variances = self.checked_inputs(z, sensor, psi)?;
        if z.range <= 0.0 {
            // No position explains it: the iteration would walk onto the sensor, where the
            // bearing's information grows without bound (seen in the simulator, whose range noise
            // is Gaussian, when a target is closer than the noise).
            return Err(crate::model::ekf::numerical(format!(
                "the measured range {} is not positive: no target position explains it",
                z.range
            )));
        }
        let (mean, covariance, report) = match (settings.kind, self.dims) {
            (EstimatorKind::Iekf, dims) => {
                let (m, c, mut r) = if dims == 2 {
                    iekf::update_fixed::<2>(&self.mean, &self.covariance, view, z, &variances, psi, &settings.limits())?
                } else {
                    iekf::update_fixed::<3>(&self.mean, &self.covariance, view, z, &variances, psi, &settings.limits())?
                };
                let contradicts = settings.iekf_consistency_gate.is_some_and(|p| iekf::contradicts_prior(&r, dims, p));
                let too_near =
                    settings.iekf_min_range_guard && crate::model::ekf::measure(view, &m, dims).range < sensor.min_range;
                if contradicts || too_near {
                    // The measurement contradicts the prior, or the mode is where the sensor could
                    // not have detected the target: the EKF's step, not the mode.
                    self.update(view, z, sensor, psi)?;
                    r.fell_back_to_ekf = true;
                    return Ok(Some(r));
                }
                (m, c, Some(r))
            }
            (_, 2) => {
                let (m, c) = ukf::update_fixed::<2>(&self.mean, &self.covariance, view, z, &variances, psi, &settings.sigma(2))?;
                (m, c, None)
            }
            (_, _) => {
                let (m, c) = ukf::update_fixed::<3>(&self.mean, &self.covariance, view, z, &variances, psi, &settings.sigma(3))?;
                (m, c, None)
            }
        };
        self.mean = mean;
        self.covariance = covariance;
        Ok(report)
    }
}
