//! The horizon planner's rows of `permap bench` (workload `tree`): a horizon-3 MCTS plan with the
//! default settings from a pose of the office example (`tree`; `tree-straight` with the views
//! below the root drawn by straight moves), and beside each, in the same run and on the
//! same path, the flat utility (`Evaluator::best`) of as many views drawn around the same pose in
//! one request, so that the tree's cost per evaluated view reads against the flat one. The log
//! line also gives the flat cost of the tree's own views (every view its nodes drew, in one
//! request in the root's scene), which tells the kernel's cost on those views from the tree's.

use std::path::Path;

use permap::planner::tree::{DeeperViews, DiscViews, HorizonOptions, Reachable, Search, ViewSource, plan_horizon};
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
    /// The views the tree's nodes drew, evaluated flat in one request, and its seconds.
    pub own_views: usize,
    pub own_seconds: f64,
    pub targets: usize,
    pub iterations: usize,
    pub deeper: DeeperViews,
}

impl TreeTiming {
    /// The log line: the cost per view of both and their ratio.
    pub fn describe(&self, path: &str) -> String {
        let per_tree = self.tree_seconds / self.views as f64;
        let per_flat = self.flat_seconds / self.flat_views as f64;
        let per_own = self.own_seconds / self.own_views.max(1) as f64;
        format!(
            "          {path}: horizon-3 MCTS ({} iterations, {} views below the root) evaluated {} views in {:.3} s: {:.3} µs a view against {:.3} µs flat ({:.2}×); the tree's own {} views flat: {:.3} µs a view",
            self.iterations,
            self.deeper.name(),
            self.views,
            self.tree_seconds,
            per_tree * 1e6,
            per_flat * 1e6,
            per_tree / per_flat,
            self.own_views,
            per_own * 1e6
        )
    }
}

/// Times the tree whose views below the root are `deeper`'s and the flat utility on `ev`'s path.
pub fn time_tree(scene_path: &Path, repeats: usize, ev: &mut Evaluator, deeper: DeeperViews) -> Result<TreeTiming> {
    let scene = Scene::load(scene_path)?;
    let pose = Viewpoint::planar(TREE_POSE.0, TREE_POSE.1, TREE_POSE.2);
    let source = DiscViews { options: PlanOptions { seed: 3, ..PlanOptions::default() }, deeper };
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
    let recording = Recording { inner: &source, seen: std::sync::Mutex::new(Vec::new()) };
    plan_horizon(ev, &scene, &pose, &recording, &options, Task::Metric)?;
    let own = recording.seen.into_inner().unwrap_or_else(|e| e.into_inner());
    let own_seconds = median_seconds(repeats, || {
        std::hint::black_box(ev.best(&scene, &own, Task::Metric)?);
        Ok(())
    })?;
    Ok(TreeTiming {
        views,
        tree_seconds,
        flat_views: cands.len(),
        flat_seconds,
        own_views: own.len(),
        own_seconds,
        targets: scene.targets.len(),
        iterations: options.iterations,
        deeper,
    })
}

/// A view source that keeps every view it hands out.
struct Recording<'a> {
    inner: &'a DiscViews,
    seen: std::sync::Mutex<Vec<Viewpoint>>,
}

impl Recording<'_> {
    fn keep(&self, views: &[Reachable]) {
        self.seen.lock().unwrap_or_else(|e| e.into_inner()).extend(views.iter().map(|r| r.view));
    }
}

impl ViewSource for Recording<'_> {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>> {
        let views = self.inner.views(scene, pose, node)?;
        self.keep(&views);
        Ok(views)
    }

    fn views_many(&self, requests: &[(&Scene, &Viewpoint, u64)]) -> Result<Vec<Vec<Reachable>>> {
        let all = self.inner.views_many(requests)?;
        all.iter().for_each(|v| self.keep(v));
        Ok(all)
    }

    fn most_views(&self) -> usize {
        self.inner.most_views()
    }

    fn shared_bytes(&self, scene: &Scene) -> u128 {
        self.inner.shared_bytes(scene)
    }
}
