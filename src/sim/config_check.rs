//! The checks of an experiment's configuration before it runs: counts, lengths, methods that the
//! worlds can run, the floor plans' parameters, the calibration's training environments, and the
//! memory every step's record takes until the files are written.

use crate::error::{PermapError, Result};
use crate::sim::config::{ExperimentConfig, Method, WorldKind};
use crate::sim::records::StepRecord;

impl ExperimentConfig {
    /// The metric update's kind and parameters: the default ones with the iterated EKF's guards.
    pub fn estimator_settings(&self) -> crate::model::EstimatorSettings {
        crate::model::EstimatorSettings {
            iekf_consistency_gate: self.iekf_consistency_gate,
            iekf_min_range_guard: self.iekf_min_range_guard,
            ..crate::model::EstimatorSettings::of(self.estimator)
        }
    }

    /// Rejects configurations that cannot run.
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(PermapError::InvalidRequest(m));
        self.estimator_settings().check()?;
        let guarded = self.iekf_consistency_gate.is_some() || self.iekf_min_range_guard;
        if guarded && self.estimator != crate::model::EstimatorKind::Iekf {
            return bad(format!(
                "--iekf-gate and --iekf-min-range-guard guard the iterated EKF; the estimator is {}: use --estimator iekf",
                self.estimator.name()
            ));
        }
        if guarded
            && self.methods.contains(&Method::Calibrated)
            && self.calibration.metric_objective == crate::calibrate::Objective::MetricFilter
        {
            return bad("--calibrate-metric filter replays the iterated EKF without its guards: leave out --iekf-gate and --iekf-min-range-guard, or fit with another objective".into());
        }
        if self.envs == 0 || self.steps == 0 || self.candidates == 0 {
            return bad("envs, steps and candidates must be at least 1".into());
        }
        if self.methods.is_empty() {
            return bad("no methods to run".into());
        }
        if !(self.budget.is_finite() && self.budget > 0.0) {
            return bad(format!("the budget {} is not a positive distance", self.budget));
        }
        let s = &self.sensor;
        if !(s.min_range.is_finite() && s.min_range >= 0.0 && s.min_range <= s.range) {
            return bad(format!("sensor.min_range {} is not a distance between 0 and sensor.range {}", s.min_range, s.range));
        }
        if !(self.prior_sigma.is_finite() && self.prior_sigma > 0.0) {
            return bad(format!("the prior sigma {} is not positive", self.prior_sigma));
        }
        self.planner.check()?;
        if self.world.targets == 0 {
            return bad("an environment needs at least one target".into());
        }
        if self.world_kind == WorldKind::Circles
            && let Some(m) = self.methods.iter().find(|m| m.uses_map())
        {
            return bad(format!(
                "method {m} uses the map's visibility factor, and the circle worlds have no map: run it with --world maps"
            ));
        }
        if self.world_kind == WorldKind::Maps {
            self.floorplan.check(&self.world)?;
        }
        if self.methods.contains(&Method::Calibrated)
            && self.calibration.train_envs == 0
            && self.task.tasks().iter().any(|&t| self.calibration.given(t).is_none())
        {
            return bad("the Calibrated method is fitted on training environments: --train-envs must be at least 1".into());
        }
        // Every step's record is kept until the files are written.
        let runs = self.task.tasks().len() as u128 * self.methods.len() as u128 * self.envs as u128;
        let records = runs * (self.steps as u128 + 1);
        let what = format!("an experiment of {runs} runs of {} steps", self.steps);
        crate::memory::check(records * std::mem::size_of::<StepRecord>() as u128, None, &what)?;
        Ok(())
    }
}
