//! The paper's simulated experiments: random environments, the ground truth of measurement, the
//! next-best-view loop for every method, the metrics, and their CSV/JSON (and, with the `plots`
//! feature, PNG) outputs.
//!
//! The order of the data: [`config`] → [`world`] and [`truth`] → [`experiment`] (the runs) →
//! [`records`] (with [`stats`]) → [`output`] and `plots`; [`floorplan`] draws the worlds of
//! `--world maps`. Entry point: [`run_experiment`] (or [`simulate`] to keep the results in memory;
//! [`simulate_envs`] and [`merge`] in [`sweep`] split one experiment by environment).

pub mod config;
#[cfg(feature = "plots")]
pub mod estimator_plot;
pub mod experiment;
pub mod floorplan;
pub mod output;
#[cfg(feature = "plots")]
pub mod plot_style;
#[cfg(feature = "plots")]
pub mod plots;
pub mod records;
pub mod stats;
pub mod sweep;
pub mod truth;
pub mod world;

pub use config::{Calibration, ExperimentConfig, Method, TaskSelection, WorldKind};
pub use experiment::{Progress, calibrate_config, run_experiment, simulate, simulate_envs, simulate_envs_logged, training_log};
pub use records::{ExperimentResults, MethodSummary, RunTrace, StepRecord, Summary, TaskSummary};
pub use sweep::{ExperimentPart, merge};
pub use world::{World, WorldConfig};
