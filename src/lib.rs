//! permap: perceptual maps for robotic active perception.
//!
//! Perceptual factors (occlusion, back-lighting, redundant nearby viewpoints) are functions
//! `f(p) ≥ 1` of a viewpoint; their product `Ψ(p)` inflates an EKF's measurement covariance
//! (`R·Ψ`) or tempers a categorical fusion (`α = 1/Ψ`), and a next-best-view planner uses it.
//! The maths is in `MODEL.md` of the design.
//!
//! The data path, one folder each: a [`Scene`] (JSON, candidates, grids) → the [`model`] (the
//! `f64` contract: factors, sensor, gains, estimators) → the [`Evaluator`] (the fast CPU path or
//! the GPU, checked against the model) → the [`planner`] → the simulated experiments ([`sim`]).
//!
//! ```
//! use permap::{BackendChoice, Evaluator, Scene, Task, Viewpoint};
//!
//! let scene = Scene::from_json_str(
//!     r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [10, 10]},
//!         "targets": [{"position": [5, 5], "radius": 0.3, "covariance": [[0.5, 0], [0, 0.5]]}],
//!         "occluders": [{"position": [3, 5], "radius": 0.5}]}"#,
//!     "<example>",
//! )?;
//! let mut ev = Evaluator::new(BackendChoice::Cpu)?;
//! let candidates = [Viewpoint::planar(1.0, 5.0, 0.0), Viewpoint::planar(5.0, 1.0, std::f64::consts::FRAC_PI_2)];
//! let log_psi = ev.log_psi_candidates(&scene, &candidates)?;
//! // Behind the occluder, Ψ is larger than from the side.
//! assert!(log_psi[0] > log_psi[1]);
//! let best = ev.best(&scene, &candidates, Task::Metric)?;
//! assert_eq!(best.index, 1);
//! # Ok::<(), permap::PermapError>(())
//! ```

pub mod calibrate;
pub mod error;
pub(crate) mod geometry;
pub(crate) mod memory;
pub mod model;
pub mod planner;
pub mod scene;
pub(crate) mod seeds;
pub mod sim;
pub(crate) mod stats;
pub mod vocab;

pub(crate) mod eval;

#[cfg(any(test, feature = "testkit"))]
pub mod testkit;

pub use error::{PermapError, Result};
pub use eval::gpu::{AdapterSummary, GpuOptions, list_adapters};
pub use eval::{AUTO_GPU_MIN_CANDIDATES, Evaluator};
pub use memory::{process_memory_limit, set_process_memory_limit};
pub use planner::{Plan, PlanOptions};
pub use scene::{Bounds, Grid, Scene, Vec3, Viewpoint};
pub use vocab::{BackendChoice, Best, Reduction, TargetSelection, Task};
