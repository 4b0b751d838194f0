//! The `f64` model, the contract every fast path is checked against: the perceptual factors and
//! `Ψ` (MODEL.md), the sensor, the information gains, and the estimators they feed.

pub mod categorical;
pub mod ekf;
pub mod estimator;
pub mod factors;
pub mod gain;
pub mod iekf;
pub mod sensor;
pub mod ukf;
pub mod visibility;

pub use estimator::{EstimatorKind, EstimatorSettings};
