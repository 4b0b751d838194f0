//! The horizon planner's rows of `permap bench` (workload `tree`): a horizon-3 MCTS plan with the
//! default settings from a pose of the office example, and beside it, in the same run and on the
//! same path, the flat utility (`Evaluator::best`) of as many views drawn around the same pose in
//! one request, so that the tree's cost per evaluated view reads against the flat one.

use std::path::Path;

use permap::planner::tree::{DiscViews, HorizonOptions, Search, plan_horizon};
use permap::planner::{PlanOptions, sample_candidates};
use permap::scene::Viewpoint;
use permap::{BackendChoice, Evaluator, Result, Scene, Task};

use super::runner::{Push, Row, Workload, median_seconds};

/// The scene and pose of the tree rows (the office example of the README).
pub const TREE_SCENE: &str = "examples/scenes/office.json";
const TREE_POSE: (f64, f64, f64) = (10.0, 6.0, 0.0);

/// Times the tree and the flat utility on every path but the reference.
pub fn tree_rows(
    scene_path: &Path,
    repeats: usize,
    evaluators: &mut [(BackendChoice, Evaluator)],
    rows: &mut Vec<Row>,
    log: &mut dyn FnMut(&str),
    push: &Push<'_>,
) -> Result<()> {
    let scene = Scene::load(scene_path)?;
    let pose = Viewpoint::planar(TREE_POSE.0, TREE_POSE.1, TREE_POSE.2);
    let source = DiscViews { options: PlanOptions { seed: 3, ..PlanOptions::default() } };
    let options = HorizonOptions { horizon: 3, search: Search::Mcts, seed: 3, ..HorizonOptions::default() };
    for (path, ev) in evaluators.iter_mut() {
        let path = *path;
        if path == BackendChoice::Reference {
            continue;
        }
        let mut views = 0;
        let s_tree = median_seconds(repeats, || {
            let plan = plan_horizon(ev, &scene, &pose, &source, &options, Task::Metric)?;
            views = plan.views_evaluated;
            std::hint::black_box(plan);
            Ok(())
        })?;
        let nt = scene.targets.len() as f64;
        push(rows, log, path, Workload::Tree, views, s_tree, views as f64 * nt, None);
        let cands = sample_candidates(&scene, &pose, source.options.budget, views, 4);
        let s_flat = median_seconds(repeats, || {
            std::hint::black_box(ev.best(&scene, &cands, Task::Metric)?);
            Ok(())
        })?;
        push(rows, log, path, Workload::TreeFlat, cands.len(), s_flat, cands.len() as f64 * nt, None);
        let per_tree = s_tree / views as f64;
        let per_flat = s_flat / cands.len() as f64;
        log(&format!(
            "          {}: horizon-3 MCTS ({} iterations) evaluated {views} views in {:.3} s: {:.3} µs a view against {:.3} µs flat ({:.2}×)",
            path.name(),
            options.iterations,
            s_tree,
            per_tree * 1e6,
            per_flat * 1e6,
            per_tree / per_flat
        ));
    }
    Ok(())
}
