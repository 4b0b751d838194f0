//! permap: perceptual maps for robotic active perception.
//!
//! Perceptual factors (occlusion, back-lighting, redundant nearby viewpoints) are functions
//! `f(p) ≥ 1` of a viewpoint; their product `Ψ(p)` inflates an EKF's measurement covariance
//! (`R·Ψ`) or tempers a categorical fusion (`α = 1/Ψ`), and a next-best-view planner uses it.
//! The maths is in `MODEL.md` of the design; this crate evaluates it three ways:
//! [`mod@reference`] (`f64`, the truth), [`fast`] (all CPU cores, `f32`) and [`gpu`] (WGSL compute).

pub mod backend;
pub mod bench;
pub mod bigvec;
pub mod candidates;
pub mod categorical;
pub mod ekf;
pub mod error;
pub mod fast;
pub mod gain;
pub mod gpu;
pub mod grid;
pub mod nbv;
pub mod packed;
#[cfg(feature = "cli")]
pub mod plot_style;
pub mod reach;
pub mod reference;
pub mod scatter;
pub mod scene;
pub mod sensor;
pub mod sim;
pub mod verify;

pub use backend::Task;
pub use backend::{BackendChoice, Evaluator};
pub use error::{PermapError, Result};
pub use grid::{Grid, Reduction, TargetSelection};
pub use scene::{Scene, Viewpoint};
