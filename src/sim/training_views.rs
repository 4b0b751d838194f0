//! The `Calibrated` method's fit without given factors: on which runs in the training environments
//! ([`TrainingViews`], MODEL.md "Calibrated factors"). A fit on Complete's runs alone sees only the
//! views Complete's planner chose with the paper's factors; a planner using the fitted factors
//! goes elsewhere, where the fit was never tested.

use crate::calibrate::{FitOptions, MeasurementLog, fit_log_with};
use crate::error::Result;
use crate::scene::FactorConfig;
use crate::sim::config::{Calibration, ExperimentConfig, Method, TaskSelection, TrainingViews};
use crate::vocab::Task;

/// The paper's five methods.
const PAPER_METHODS: [Method; 5] = [Method::Basic, Method::Occlusions, Method::Light, Method::PreviousPoses, Method::Complete];

/// Runs an experiment with its measurement log: the simulator's, passed in by it (the fit runs
/// inside the simulator's set-up, and this file stays below it).
pub(crate) type RunLogged<'a> = &'a dyn Fn(&ExperimentConfig) -> Result<MeasurementLog>;

/// The log of `methods`' runs of `task` in the training environments, `Calibrated` running with
/// `factors`; the runs (and scene ids) of refit round `round` carry it in their names, so that the
/// rounds' runs stay apart (the hold-out groups, a replayed filter's sequences).
fn training_runs(
    run_logged: RunLogged<'_>,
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
    let mut log = run_logged(&train)?;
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
pub(crate) fn fitted_factors(run_logged: RunLogged<'_>, config: &ExperimentConfig, task: Task) -> Result<FactorConfig> {
    let options = FitOptions { intervals: false, seed: Calibration::training_seed(config.seed), ..FitOptions::default() };
    let objective = match task {
        Task::Metric => config.calibration.metric_objective,
        Task::Semantic => config.calibration.semantic_objective,
    };
    let fit = |log: &MeasurementLog| fit_log_with(log, task, objective, &options).map(|f| f.factors);
    match config.calibration.views {
        TrainingViews::Complete => fit(&training_runs(run_logged, config, task, &[Method::Complete], None, 0)?),
        TrainingViews::Methods => fit(&training_runs(run_logged, config, task, &PAPER_METHODS, None, 0)?),
        TrainingViews::Refit(rounds) => {
            let mut log = training_runs(run_logged, config, task, &[Method::Complete], None, 0)?;
            let mut factors = fit(&log)?;
            for round in 1..=rounds {
                let more = training_runs(run_logged, config, task, &[Method::Calibrated], Some(factors), round)?;
                log.measurements.extend(more.measurements);
                factors = fit(&log)?;
            }
            Ok(factors)
        }
    }
}
