//! Calibrated perceptual factors: the measurement log (`log`, LOG.md) that a robot or the simulator
//! writes, and the maximum-likelihood fit of the factor parameters to it (MODEL.md "Calibrated
//! factors").
//!
//! The stages, bottom up: the parameter vector (`parameters`) and the objectives (`objective`);
//! each measurement reduced to its factors' geometry and the likelihood of a log (`likelihood`);
//! the optimiser (`optimiser`); the fit with its hold-out split and profile intervals (`fit`); its
//! JSON (`factors_json`); and the check of the fit through an Evaluator (`evaluate`).

mod evaluate;
mod factors_json;
mod fit;
mod likelihood;
mod log;
mod newton;
mod objective;
mod optimiser;
mod parameters;
mod terms;

pub use evaluate::check_with_evaluator;
pub use factors_json::{factors_block, parse_factors};
pub use fit::{Agreement, EvaluatorCheck, Fit, FitOptions, Fitted, fit_log, fit_log_with};
pub use log::{Estimate, LogMeasurement, MeasurementLog, Observation, Truth};
pub use objective::Objective;
pub use parameters::{BOUNDS, PARAMETERS};

/// What tests need beyond the public face (re-exported by the test kit).
#[cfg(any(test, feature = "testkit"))]
pub(crate) mod internals {
    pub use crate::calibrate::evaluate::evaluator_log_psi;
    pub use crate::calibrate::fit::split;
    pub use crate::calibrate::likelihood::{Reduced, log_likelihood, reduce};
    pub use crate::calibrate::optimiser::{best_light_width, exact_width, flat_log_likelihood, nelder_mead_maximum};
    pub use crate::calibrate::parameters::{LIGHT_WIDTH, factors_with, paper_theta, theta_of};
    pub use crate::stats::chi2_quantile;
}
