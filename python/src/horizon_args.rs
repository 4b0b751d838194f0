//! The horizon planner's keyword arguments (`horizon`, `planner`, `discount`, `travel_cost`,
//! `iterations`, `exploration`, `rollout`), read the same way by `permap.plan` and
//! `permap.experiment`.

use permap::planner::HorizonOptions;
use pyo3::prelude::*;

use crate::errors::value_error;
use crate::evaluator::parse;

/// The planner's keyword arguments as they come from Python.
pub(crate) struct HorizonArgs<'a> {
    pub horizon: usize,
    pub planner: &'a str,
    pub discount: f64,
    pub travel_cost: f64,
    pub iterations: usize,
    pub exploration: f64,
    pub rollout: &'a str,
}

impl HorizonArgs<'_> {
    /// The checked options with `seed`: a `ValueError` naming the argument for a bad name or value.
    pub(crate) fn options(&self, seed: u64) -> PyResult<HorizonOptions> {
        let o = HorizonOptions {
            horizon: self.horizon,
            search: parse(self.planner, "planner")?,
            discount: self.discount,
            travel_cost: self.travel_cost,
            iterations: self.iterations,
            exploration: self.exploration,
            rollout: parse(self.rollout, "rollout")?,
            seed,
        };
        o.check().map_err(|e| value_error(e.to_string().trim_start_matches("invalid request: ").to_string()))?;
        Ok(o)
    }
}
