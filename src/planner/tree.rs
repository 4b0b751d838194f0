//! The horizon planner's tree (MODEL.md "The horizon planner"): a search over sequences of up to
//! `H` reachable views. A node is a belief state (the scene after the branch's views, from
//! [`after_view`]) at a pose; its children are the views a [`ViewSource`] offers from that pose,
//! and expanding a node evaluates all of them as one [`Evaluator::utilities`] request in the
//! node's scene, so that the fast CPU and GPU paths do the work. A child's reward is its utility
//! minus `λ·path length`; a sequence's return is the discounted sum of its rewards.
//!
//! Two searches run on it: `greedy` (at every depth the child with the largest utility: horizon 1
//! is the paper's planner) and `mcts` ([`crate::planner::mcts`], UCT).

use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::model::gain;
use crate::planner::PlanOptions;
use crate::planner::search_tree::Tree;
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

pub use crate::planner::horizon_options::{
    DEFAULT_DISCOUNT, DEFAULT_EXPLORATION, DEFAULT_HORIZON, DEFAULT_ITERATIONS, DEFAULT_TRAVEL_COST, DeeperViews, HorizonOptions,
    MAX_HORIZON, Rollout, Search,
};
pub use crate::planner::search_tree::{Reachable, ViewSource};

/// The plan's candidates with the plan options. The root's are exactly the horizon-1 plan's
/// ([`crate::planner::reach`]: with a map the views reachable within the budget along the geodesic
/// field of the pose, each with its path; otherwise the paper's disc). A node below the root draws
/// from the seed mixed with its number, as `deeper` says: over the geodesic field of its own pose
/// ([`DeeperViews::Geodesic`], the default), or among the views a straight collision-free move
/// within the budget reaches ([`DeeperViews::Straight`],
/// [`crate::planner::reach::sample_straight_candidates`]: its path is the segment, its length the
/// straight distance), which needs no field per node (MODEL.md "The horizon planner").
#[derive(Clone, Copy, Debug)]
pub struct DiscViews {
    pub options: PlanOptions,
    pub deeper: DeeperViews,
}

impl ViewSource for DiscViews {
    /// The root's views reachable within the budget, checked as the horizon-1 plan's; a deeper
    /// node's as `deeper` says (none where the node cannot move).
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>> {
        let o = &self.options;
        if node == 0 {
            let field = crate::planner::reach::plan_field(scene, pose, o.budget, o.clearance)?;
            let views = crate::planner::sample_reachable_candidates_checked(scene, pose, o.budget, o.samples, o.seed, &field)?;
            return Ok(views.into_iter().map(|v| Reachable::along(&field, pose, v)).collect());
        }
        if self.deeper == DeeperViews::Geodesic {
            let Ok(field) = crate::planner::reach::plan_field(scene, pose, o.budget, o.clearance) else {
                return Ok(Vec::new());
            };
            let views =
                crate::planner::sample_reachable_candidates(scene, pose, o.budget, o.samples, node_seed(o.seed, node), &field);
            return Ok(views.into_iter().map(|v| Reachable::along(&field, pose, v)).collect());
        }
        let moves = match &scene.map {
            None => None,
            Some(map) => match crate::scene::geodesic::StraightMoves::around(map, o.clearance, &pose.position, o.budget) {
                Ok(m) => Some(m),
                Err(_) => return Ok(Vec::new()),
            },
        };
        let seed = node_seed(o.seed, node);
        let views = crate::planner::reach::sample_straight_candidates(
            scene,
            pose,
            o.budget,
            o.clearance,
            o.samples,
            seed,
            moves.as_deref(),
        );
        Ok(views.into_iter().map(|v| Reachable::straight(pose, v, scene.dims)).collect())
    }

    /// The nodes' draws side by side (each node's views depend on its own seed only, so they are
    /// those of [`ViewSource::views`] one after the other; the first error in order is returned).
    fn views_many(&self, requests: &[(&Scene, &Viewpoint, u64)]) -> Result<Vec<Vec<Reachable>>> {
        use rayon::prelude::*;
        let all: Vec<Result<Vec<Reachable>>> =
            requests.par_iter().map(|&(scene, pose, node)| self.views(scene, pose, node)).collect();
        all.into_iter().collect()
    }

    fn most_views(&self) -> usize {
        self.options.samples
    }

    /// With straight moves below the root, their table of the map's cells (kept for the next plan).
    fn shared_bytes(&self, scene: &Scene) -> u128 {
        match (&scene.map, self.deeper) {
            (Some(map), DeeperViews::Straight) => crate::scene::geodesic::StraightMoves::most_bytes(map),
            _ => 0,
        }
    }
}

/// A seed of its own for `node` (splitmix64 of the seed and the number).
pub fn node_seed(seed: u64, node: u64) -> u64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    mix(mix(seed ^ 0x484F_5249_5A4F_4E) ^ node)
}

/// One view of a planned sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedStep {
    /// The view's index among its node's children (the first step's: among the root's candidates).
    pub index: usize,
    pub reach: Reachable,
    /// The view's utility in the step's expected scene, from the evaluator.
    pub utility: f64,
    /// The gain of every target from the view in that scene (`f64`, [`gain::target_gains`]).
    pub gains: Vec<f64>,
    /// `Σ gains − λ·length`.
    pub reward: f64,
}

/// A planned sequence of views; the robot executes the first.
#[derive(Clone, Debug, PartialEq)]
pub struct HorizonPlan {
    pub steps: Vec<PlannedStep>,
    /// The discounted return of `steps` (`Σ γ^i reward_i`).
    pub value: f64,
    pub options: HorizonOptions,
    /// How many candidate views were evaluated, in how many evaluator requests.
    pub views_evaluated: usize,
    pub requests: usize,
    /// Nodes made (the root included).
    pub nodes: usize,
    /// The root's candidates.
    pub candidates: usize,
    pub backend: String,
}

/// Runs the search of `options` from `pose` in `scene`, the children of every node from `source`.
/// Errors: bad options, a search whose tree would not fit in memory (refused before it starts),
/// no root candidate with a finite utility, and the evaluator's errors.
pub fn plan_horizon(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    source: &dyn ViewSource,
    options: &HorizonOptions,
    task: Task,
) -> Result<HorizonPlan> {
    options.check()?;
    scene.check_task(task)?;
    check_memory(scene, source, options, ev.memory_limit())?;
    let mut tree = Tree::new(ev, source, scene, pose, task, *options);
    tree.expand(0)?;
    let chosen = match options.search {
        Search::Greedy => greedy(&mut tree)?,
        Search::Mcts => crate::planner::mcts::search(&mut tree)?,
    };
    if chosen.is_empty() {
        return Err(if tree.children(0).is_empty() {
            PermapError::InvalidRequest("no candidates to choose from".into())
        } else {
            crate::vocab::best::no_finite_utility()
        });
    }
    Ok(finish(tree, &chosen))
}

/// The greedy sequence: from the root, the child with the largest utility, `H` times.
fn greedy(tree: &mut Tree<'_>) -> Result<Vec<(usize, usize)>> {
    let mut chosen = Vec::new();
    let mut id = 0;
    for depth in 0..tree.options.horizon {
        tree.expand(id)?;
        let Some(c) = tree.best_by_utility(id) else { break };
        chosen.push((id, c));
        if depth + 1 < tree.options.horizon {
            id = tree.child_node(id, c);
        }
    }
    Ok(chosen)
}

/// The plan of the chosen `(node, child)` pairs.
fn finish(tree: Tree<'_>, chosen: &[(usize, usize)]) -> HorizonPlan {
    let options = tree.options;
    let mut value = 0.0;
    let mut weight = 1.0;
    let steps: Vec<PlannedStep> = chosen
        .iter()
        .map(|&(id, c)| {
            let child = &tree.children(id)[c];
            let gains = gain::target_gains(&tree.nodes[id].scene, &child.reach.view, tree.task);
            let reward = gains.iter().sum::<f64>() - options.travel_cost * child.reach.length;
            value += weight * reward;
            weight *= options.discount;
            PlannedStep { index: c, reach: child.reach.clone(), utility: child.utility, gains, reward }
        })
        .collect();
    HorizonPlan {
        steps,
        value,
        options,
        views_evaluated: tree.views_evaluated,
        requests: tree.requests,
        nodes: tree.nodes.len(),
        candidates: tree.children(0).len(),
        backend: tree.ev.describe(),
    }
}

/// Bytes a node's children take (the view, its straight path, the rewards and statistics) and a
/// node's own, besides its scene: upper bounds.
const CHILD_BYTES: u128 = 224;
const NODE_BYTES: u128 = 160;

/// The most nodes a search makes: `H` for greedy, and for MCTS the root and at most `H − 1` new
/// nodes an iteration.
pub fn most_nodes(options: &HorizonOptions) -> u128 {
    match options.search {
        Search::Greedy => options.horizon as u128,
        Search::Mcts => 1 + options.iterations as u128 * (options.horizon as u128 - 1).max(1),
    }
}

/// Refuses a search whose tree could pass the memory limit (the evaluator's, the process's
/// `--max-memory`) or what the machine has available, before it starts.
fn check_memory(scene: &Scene, source: &dyn ViewSource, options: &HorizonOptions, limit: Option<u64>) -> Result<()> {
    let classes = scene.targets.iter().map(|t| t.class_probs.as_ref().map_or(0, Vec::len)).sum::<usize>() as u128;
    let scene_bytes = 96 * scene.targets.len() as u128
        + 8 * classes
        + 40 * (scene.previous_poses.len() + options.horizon) as u128
        + 40 * (scene.occluders.len() + scene.lights.len()) as u128;
    let nodes = most_nodes(options);
    let bytes = nodes * (NODE_BYTES + scene_bytes + CHILD_BYTES * source.most_views() as u128) + source.shared_bytes(scene);
    let what = match options.search {
        Search::Greedy => format!("a greedy search of horizon {}", options.horizon),
        Search::Mcts => format!(
            "an MCTS search of horizon {}, iterations {} ({nodes} nodes of {} views)",
            options.horizon,
            options.iterations,
            source.most_views()
        ),
    };
    crate::memory::check(bytes, limit, &what)
}

impl HorizonPlan {
    /// The plan as `permap plan --out` writes it: [`crate::planner::Plan::to_json`]'s members for
    /// the first view (`best`, with its `path` and `path_length`), and `sequence` (every view: its
    /// position and direction, `utility` (the sum of its gains), `gains`, `reward`, `path_length`
    /// and `path`), `value`, `search` (the settings), `views_evaluated`, `requests` and `nodes`.
    pub fn to_json(&self, dims: usize, task: Task) -> serde_json::Value {
        let position = |v: &Vec3| v.iter().take(dims).copied().collect::<Vec<f64>>();
        let step_json = |s: &PlannedStep| {
            let v = &s.reach.view;
            let mut j = serde_json::json!({
                "index": s.index,
                "position": position(&v.position),
                "utility": s.gains.iter().sum::<f64>(),
                "gains": s.gains,
                "reward": s.reward,
                "path_length": s.reach.length,
                "path": s.reach.path.iter().map(position).collect::<Vec<_>>(),
            });
            if dims == 2 {
                j["heading"] = v.yaw.into();
            } else {
                j["yaw"] = v.yaw.into();
                j["pitch"] = v.pitch.into();
            }
            j
        };
        let sequence: Vec<serde_json::Value> = self.steps.iter().map(step_json).collect();
        serde_json::json!({
            "best": sequence[0],
            "sequence": sequence,
            "value": self.value,
            "search": self.options.to_json(),
            "views_evaluated": self.views_evaluated,
            "requests": self.requests,
            "nodes": self.nodes,
            "candidates": self.candidates,
            "task": task.name(),
            "backend": self.backend,
        })
    }
}
