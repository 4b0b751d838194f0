//! The horizon planner's rows of `permap bench` (workload `tree`): a horizon-3 MCTS plan with the
//! default settings from a pose of the office example, and beside it, in the same run and on the
//! same path, the flat utility (`Evaluator::best`) of as many views drawn around the same pose in
//! one request, so that the tree's cost per evaluated view reads against the flat one.

use std::path::Path;

use permap::planner::tree::{DiscViews, HorizonOptions, Search, plan_horizon};
use permap::planner::{PlanOptions, sample_candidates};
use permap::scene::Viewpoint;
use permap::{Evaluator, Result, Scene, Task};

use super::measure::median_seconds;

/// The scene and pose of the tree rows (the office example of the README).
pub const TREE_SCENE: &str = "examples/scenes/office.json";
const TREE_POSE: (f64, f64, f64) = (10.0, 6.0, 0.0);

/// The tree's and the flat request's median times on one path.
pub struct TreeTiming {
    /// The views the tree evaluated, and the seconds of its plan.
    pub views: usize,
    pub tree_seconds: f64,
    /// The views of the flat request (as many, drawn around the same pose), and its seconds.
    pub flat_views: usize,
    pub flat_seconds: f64,
    pub targets: usize,
    pub iterations: usize,
}

impl TreeTiming {
    /// The log line: the cost per view of both and their ratio.
    pub fn describe(&self, path: &str) -> String {
        let per_tree = self.tree_seconds / self.views as f64;
        let per_flat = self.flat_seconds / self.flat_views as f64;
        format!(
            "          {path}: horizon-3 MCTS ({} iterations) evaluated {} views in {:.3} s: {:.3} µs a view against {:.3} µs flat ({:.2}×)",
            self.iterations,
            self.views,
            self.tree_seconds,
            per_tree * 1e6,
            per_flat * 1e6,
            per_tree / per_flat
        )
    }
}

/// Times the tree and the flat utility on `ev`'s path.
pub fn time_tree(scene_path: &Path, repeats: usize, ev: &mut Evaluator) -> Result<TreeTiming> {
    let scene = Scene::load(scene_path)?;
    let pose = Viewpoint::planar(TREE_POSE.0, TREE_POSE.1, TREE_POSE.2);
    let source = DiscViews { options: PlanOptions { seed: 3, ..PlanOptions::default() } };
    let options = HorizonOptions { horizon: 3, search: Search::Mcts, seed: 3, ..HorizonOptions::default() };
    let mut views = 0;
    let tree_seconds = median_seconds(repeats, || {
        let plan = plan_horizon(ev, &scene, &pose, &source, &options, Task::Metric)?;
        views = plan.views_evaluated;
        std::hint::black_box(plan);
        Ok(())
    })?;
    let cands = sample_candidates(&scene, &pose, source.options.budget, views, 4);
    let flat_seconds = median_seconds(repeats, || {
        std::hint::black_box(ev.best(&scene, &cands, Task::Metric)?);
        Ok(())
    })?;
    Ok(TreeTiming {
        views,
        tree_seconds,
        flat_views: cands.len(),
        flat_seconds,
        targets: scene.targets.len(),
        iterations: options.iterations,
    })
}
