//! The experiment's planner above horizon 1 ([`crate::planner::tree`]): the tree's children at
//! every node are the experiment's candidate moves from that node's pose (beyond the sensor's
//! minimum range of every target estimate; in a floor plan along the map's paths), and the robot
//! executes the first move.

use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::planner::tree::{self, Reachable, ViewSource};
use crate::scene::{Scene, Viewpoint};
use crate::seeds::mix_seed;
use crate::sim::config::ExperimentConfig;
use crate::vocab::Task;

/// The candidates of one step at a node of the tree: `(scene, pose, node)` to views (the runs'
/// candidate draw, given by the caller so that this file does not reach back into the runs).
pub(crate) type StepCandidates<'a> = dyn Fn(&Scene, &Viewpoint, u64) -> Vec<Reachable> + 'a;

/// The candidates of one step, at every node of the tree.
struct StepViews<'a> {
    config: &'a ExperimentConfig,
    candidates: &'a StepCandidates<'a>,
}

impl ViewSource for StepViews<'_> {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>> {
        Ok((self.candidates)(scene, pose, node))
    }

    fn most_views(&self) -> usize {
        self.config.candidates
    }
}

/// The first move of the horizon plan from `pose` at step `step` of environment `env` (its view and
/// the path there), and its utility, or `None` when no candidate can be taken (the robot then
/// stays and looks again, as at horizon 1).
#[allow(clippy::too_many_arguments)]
pub(crate) fn next_view(
    config: &ExperimentConfig,
    candidates: &StepCandidates<'_>,
    scene: &Scene,
    pose: &Viewpoint,
    env: usize,
    step: usize,
    evaluator: &mut Evaluator,
    task: Task,
) -> Result<Option<(Reachable, f64)>> {
    let source = StepViews { config, candidates };
    let options = tree::HorizonOptions { seed: mix_seed(config.seed, &[ROLLOUTS, env as u64, step as u64]), ..config.planner };
    match tree::plan_horizon(evaluator, scene, pose, &source, &options, task) {
        Ok(plan) => Ok(Some((plan.steps[0].reach.clone(), plan.steps[0].utility))),
        Err(PermapError::Numerical(_)) => Ok(None),
        Err(PermapError::InvalidRequest(m)) if m == "no candidates to choose from" => Ok(None),
        Err(e) => Err(e),
    }
}

const ROLLOUTS: u64 = 0x524f_4c4c;
