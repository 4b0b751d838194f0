//! The paper's simulated experiments: random environments, the ground truth of measurement, the
//! next-best-view loop for every method, the metrics, and their CSV/JSON (and, with the `plots`
//! feature, PNG) outputs.
//!
//! The order of the data, bottom up: the floor plans' geometry (`building`) and the worlds
//! (`world`, drawn from circles or, by `floorplan`, from floor plans); the ground truth of a
//! measurement (`truth`); the configuration (`config`); the records and their summary (`records`);
//! the merge of runs split by environment (`sweep`); the robot's moves (`moves`); the horizon
//! planner's step (`horizon`); the runs (`experiment`) and the Calibrated method's training runs
//! (`training_views`); and the outputs (`output`, `plots`). Entry point: [`run_experiment`] (or [`simulate`] to keep the results in
//! memory; [`simulate_envs`] and [`merge`] split one experiment by environment).

mod building;
mod config;
mod config_check;
mod environments;
#[cfg(feature = "plots")]
mod estimator_plot;
mod experiment;
mod floorplan;
mod horizon;
mod moves;
mod output;
#[cfg(feature = "plots")]
mod plot_style;
#[cfg(feature = "plots")]
mod plots;
mod records;
mod sweep;
mod training_views;
mod truth;
mod world;

pub use crate::geometry::Rect;
pub use building::{FloorPlan, FloorPlanConfig};
pub use config::TrainingViews;
pub use config::{Calibration, ExperimentConfig, Method, TaskSelection, WorldKind};
pub use experiment::{Progress, calibrate_config, run_experiment, simulate, simulate_envs, simulate_envs_logged, training_log};
pub use output::write_all;
#[cfg(feature = "plots")]
pub use plot_style::{FONT_FAMILY, register_fonts};
pub use records::{ExperimentResults, MethodSummary, RunTrace, StepRecord, Summary, TaskSummary};
pub use sweep::{ExperimentPart, merge};
pub use truth::TruthModel;
pub use world::{TargetBelief, TrueTarget, World, WorldConfig};

/// What tests need beyond the public face (re-exported by the test kit).
#[cfg(any(test, feature = "testkit"))]
pub(crate) mod internals {
    #[cfg(feature = "plots")]
    pub use crate::sim::estimator_plot::estimators_nees_plot;
    pub use crate::sim::experiment::nees_2d;
    pub use crate::sim::floorplan::{generate, generate_many};
    pub use crate::sim::output::steps_csv;
    pub use crate::sim::truth::{Detection, conditions, occlusion_fractions};
}
