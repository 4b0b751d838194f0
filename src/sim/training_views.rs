//! The `Calibrated` method's fit without given factors: on which runs in the training environments
//! ([`TrainingViews`], MODEL.md "Calibrated factors"). A fit on Complete's runs alone sees only the
//! views Complete's planner chose with the paper's factors; a planner using the fitted factors
//! goes elsewhere, where the fit was never tested.

use crate::calibrate::{FitOptions, MeasurementLog, fit_log_with};
use crate::error::Result;
use crate::scene::FactorConfig;
use crate::sim::config::{Calibration, ExperimentConfig, Method, TaskSelection};
use crate::sim::experiment::simulate_envs_logged;
use crate::vocab::Task;

/// Which runs in the training environments the `Calibrated` method's factors are fitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainingViews {
    /// Complete's.
    Complete,
    /// The paper's five methods' (Basic, Occlusions, Light, PreviousPoses, Complete): views that
    /// ignore each factor or weigh it, Basic's among them close to previous poses and inside the
    /// parabolas.
    Methods,
    /// Complete's, then this many rounds of: plan with the current fit (the `Calibrated` method)
    /// in the training environments, add its runs to the log, and fit again.
    Refit(usize),
}

impl TrainingViews {
    pub fn describe(self) -> String {
        match self {
            TrainingViews::Complete => "Complete".into(),
            TrainingViews::Methods => "Basic, Occlusions, Light, PreviousPoses, Complete".into(),
            TrainingViews::Refit(n) => format!("Complete, then {n} round(s) of Calibrated with the current fit, refitted on all"),
        }
    }
}

/// The paper's five methods.
const PAPER_METHODS: [Method; 5] = [Method::Basic, Method::Occlusions, Method::Light, Method::PreviousPoses, Method::Complete];

/// The log of `methods`' runs of `task` in the training environments, `Calibrated` running with
/// `factors`; the runs (and scene ids) of refit round `round` carry it in their names, so that the
/// rounds' runs stay apart (the hold-out groups, a replayed filter's sequences).
fn training_runs(
    config: &ExperimentConfig,
    task: Task,
    methods: &[Method],
    factors: Option<FactorConfig>,
    round: usize,
) -> Result<MeasurementLog> {
    let mut calibration = config.calibration.clone();
    match task {
        Task::Metric => calibration.metric = factors,
        Task::Semantic => calibration.semantic = factors,
    }
    let envs = config.calibration.train_envs;
    let train = ExperimentConfig {
        task: match task {
            Task::Metric => TaskSelection::Metric,
            Task::Semantic => TaskSelection::Semantic,
        },
        envs,
        seed: Calibration::training_seed(config.seed),
        methods: methods.to_vec(),
        plots: false,
        calibration,
        ..config.clone()
    };
    let mut log = simulate_envs_logged(&train, 0..envs, None, true)?.1;
    if round > 0 {
        for m in &mut log.measurements {
            m.run = format!("{}/round{round}", m.run);
            m.scene_id = format!("{}/round{round}", m.scene_id);
        }
    }
    Ok(log)
}

/// The factors the `Calibrated` method runs `task` with when none are given: fitted (by the
/// calibration's objective, without intervals) on the training runs its [`TrainingViews`] name.
pub(crate) fn fitted_factors(config: &ExperimentConfig, task: Task) -> Result<FactorConfig> {
    let options = FitOptions { intervals: false, seed: Calibration::training_seed(config.seed), ..FitOptions::default() };
    let objective = match task {
        Task::Metric => config.calibration.metric_objective,
        Task::Semantic => config.calibration.semantic_objective,
    };
    let fit = |log: &MeasurementLog| fit_log_with(log, task, objective, &options).map(|f| f.factors);
    match config.calibration.views {
        TrainingViews::Complete => fit(&training_runs(config, task, &[Method::Complete], None, 0)?),
        TrainingViews::Methods => fit(&training_runs(config, task, &PAPER_METHODS, None, 0)?),
        TrainingViews::Refit(rounds) => {
            let mut log = training_runs(config, task, &[Method::Complete], None, 0)?;
            let mut factors = fit(&log)?;
            for round in 1..=rounds {
                let more = training_runs(config, task, &[Method::Calibrated], Some(factors), round)?;
                log.measurements.extend(more.measurements);
                factors = fit(&log)?;
            }
            Ok(factors)
        }
    }
}
