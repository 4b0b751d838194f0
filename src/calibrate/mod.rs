//! Calibrated perceptual factors: the measurement log (`log`, LOG.md) that a robot or the simulator
//! writes, and the maximum-likelihood fit of the factor parameters to it (`fit`, MODEL.md
//! "Calibrated factors").

pub mod evaluate;
pub mod fit;
pub mod log;

pub use fit::{Fit, FitOptions, Objective, fit_log};
pub use log::{Estimate, LogMeasurement, MeasurementLog, Observation, Truth};
