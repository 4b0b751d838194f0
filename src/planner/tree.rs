//! The horizon planner's tree (MODEL.md "The horizon planner"): a search over sequences of up to
//! `H` reachable views. A node is a belief state (the scene after the branch's views, from
//! [`after_view`]) at a pose; its children are the views a [`ViewSource`] offers from that pose,
//! and expanding a node evaluates all of them as one [`Evaluator::utilities`] request in the
//! node's scene, so that the fast CPU and GPU paths do the work. A child's reward is its utility
//! minus `λ·path length`; a sequence's return is the discounted sum of its rewards.
//!
//! Two searches run on it: `greedy` (at every depth the child with the largest utility: horizon 1
//! is the paper's planner) and `mcts` ([`crate::planner::mcts`], UCT).

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::model::gain;
use crate::planner::PlanOptions;
use crate::planner::belief::after_view;
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

/// The horizon of `permap plan` unless told: one view, the paper's planner.
pub const DEFAULT_HORIZON: usize = 1;
/// The longest horizon accepted: beyond it the discounted rewards are below `0.9^64 ≈ 0.001` of the
/// first step's and the expected beliefs have long stopped resembling what the robot will see.
pub const MAX_HORIZON: usize = 64;
/// `γ`: a view one step later counts 0.9 of one now. The robot replans after every view (receding
/// horizon), so later views of a plan are less likely to be carried out as planned.
pub const DEFAULT_DISCOUNT: f64 = 0.9;
/// `λ` in nats per metre: a 2 m move (the paper's budget) costs 0.1 nats, about a tenth of a fresh
/// target's gain with the default sensor at 3 m, so the travel cost breaks near-ties in favour of
/// the shorter move without keeping the robot from crossing a room for a target.
pub const DEFAULT_TRAVEL_COST: f64 = 0.05;
/// MCTS iterations unless told: at most `H − 1` node expansions each (BENCHMARKS.md: about 0.3 s
/// for horizon 3 on the office map on the fast CPU path).
pub const DEFAULT_ITERATIONS: usize = 200;
/// UCT's exploration constant `c`, in units of the root's largest one-step reward (so that it
/// does not depend on the scale of the gains).
pub const DEFAULT_EXPLORATION: f64 = 1.0;

/// How the tree is searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Search {
    /// At every depth the view with the largest utility (horizon 1: the paper's planner).
    #[default]
    Greedy,
    /// Monte Carlo tree search with UCT.
    Mcts,
}

/// How an MCTS rollout chooses among a node's children.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Rollout {
    /// The child with the largest reward.
    #[default]
    Greedy,
    /// A child drawn uniformly (seeded).
    Random,
}

impl Search {
    pub const ALL: [Search; 2] = [Search::Greedy, Search::Mcts];
    /// The name the command line, the JSON outputs and [`FromStr`] use: `greedy` or `mcts`.
    pub fn name(self) -> &'static str {
        match self {
            Search::Greedy => "greedy",
            Search::Mcts => "mcts",
        }
    }
}

impl Rollout {
    pub const ALL: [Rollout; 2] = [Rollout::Greedy, Rollout::Random];
    /// The name the command line, the JSON outputs and [`FromStr`] use: `greedy` or `random`.
    pub fn name(self) -> &'static str {
        match self {
            Rollout::Greedy => "greedy",
            Rollout::Random => "random",
        }
    }
}

impl fmt::Display for Search {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Search {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Search> {
        crate::vocab::parse_named(&Search::ALL, Search::name, s, "planner")
    }
}

impl FromStr for Rollout {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Rollout> {
        crate::vocab::parse_named(&Rollout::ALL, Rollout::name, s, "rollout")
    }
}

/// The search's settings (defaults: the constants above).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonOptions {
    /// `H`, the number of views a sequence holds.
    pub horizon: usize,
    pub search: Search,
    /// `γ ∈ [0, 1]`.
    pub discount: f64,
    /// `λ ≥ 0`, nats per metre of path.
    pub travel_cost: f64,
    /// MCTS iterations (at least 1).
    pub iterations: usize,
    /// UCT's `c ≥ 0`.
    pub exploration: f64,
    pub rollout: Rollout,
    /// The seed of the random rollouts (the views' seeds belong to the [`ViewSource`]).
    pub seed: u64,
}

impl Default for HorizonOptions {
    fn default() -> Self {
        HorizonOptions {
            horizon: DEFAULT_HORIZON,
            search: Search::Greedy,
            discount: DEFAULT_DISCOUNT,
            travel_cost: DEFAULT_TRAVEL_COST,
            iterations: DEFAULT_ITERATIONS,
            exploration: DEFAULT_EXPLORATION,
            rollout: Rollout::Greedy,
            seed: 0,
        }
    }
}

impl HorizonOptions {
    /// Refuses settings that cannot run: an `InvalidRequest` whose message starts with the
    /// option's name (`horizon`, `discount`, `travel_cost`, `iterations`, `exploration`).
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(PermapError::InvalidRequest(m));
        if self.horizon == 0 {
            return bad("horizon 0: a plan holds at least one view (1 is the paper's planner)".into());
        }
        if self.horizon > MAX_HORIZON {
            return bad(format!("horizon {}: at most {MAX_HORIZON} views ahead", self.horizon));
        }
        if !(self.discount.is_finite() && (0.0..=1.0).contains(&self.discount)) {
            return bad(format!("discount {}: not in [0, 1]", self.discount));
        }
        if !(self.travel_cost.is_finite() && self.travel_cost >= 0.0) {
            return bad(format!("travel_cost {}: not a finite cost >= 0 (nats per metre)", self.travel_cost));
        }
        if self.search == Search::Mcts && self.iterations == 0 {
            return bad("iterations 0: the MCTS planner needs at least one iteration".into());
        }
        if !(self.exploration.is_finite() && self.exploration >= 0.0) {
            return bad(format!("exploration {}: not a finite constant >= 0", self.exploration));
        }
        Ok(())
    }

    /// The settings as the JSON outputs name them.
    pub fn to_json(&self) -> serde_json::Value {
        let mut j = serde_json::json!({
            "planner": self.search.name(), "horizon": self.horizon, "discount": self.discount, "travel_cost": self.travel_cost,
        });
        if self.search == Search::Mcts {
            j["iterations"] = self.iterations.into();
            j["exploration"] = self.exploration.into();
            j["rollout"] = self.rollout.name().into();
            j["seed"] = self.seed.into();
        }
        j
    }
}

/// A view the robot can reach, with the path it would take there.
#[derive(Clone, Debug, PartialEq)]
pub struct Reachable {
    pub view: Viewpoint,
    /// The path's length, metres.
    pub length: f64,
    /// The path as a polyline from the pose to the view (positions).
    pub path: Vec<Vec3>,
}

impl Reachable {
    /// The straight move from `from` to `view`.
    pub fn straight(from: &Viewpoint, view: Viewpoint, dims: usize) -> Reachable {
        let d = view.position - from.position;
        let length = if dims == 2 { (d.x * d.x + d.y * d.y).sqrt() } else { d.norm() };
        Reachable { view, length, path: vec![from.position, view.position] }
    }
}

/// Where the children of a node come from: the views reachable from `pose` in `scene`. `node` is
/// the node's number in the tree (0: the root; the others in the order the search creates them,
/// which does not depend on the thread count), for the source to seed its draw with.
pub trait ViewSource {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>>;
    /// The most views one call returns (for the search's memory estimate).
    fn most_views(&self) -> usize;
}

/// The paper's candidates ([`crate::planner::sample_candidates`] with the plan options), reached
/// in a straight line: the root draws exactly the candidates of the horizon-1 plan, the other
/// nodes from the seed mixed with their number.
#[derive(Clone, Copy, Debug)]
pub struct DiscViews {
    pub options: PlanOptions,
}

impl ViewSource for DiscViews {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>> {
        let o = &self.options;
        let seed = if node == 0 { o.seed } else { node_seed(o.seed, node) };
        let views = crate::planner::sample_with_clearance(scene, pose, o.budget, o.clearance, o.samples, seed);
        if node == 0 {
            crate::planner::check_drawn(scene, pose, o.budget, views.len(), o.samples)?;
        }
        Ok(views.into_iter().map(|v| Reachable::straight(pose, v, scene.dims)).collect())
    }

    fn most_views(&self) -> usize {
        self.options.samples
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

/// One child of a node: a reachable view, its utility in the node's scene (from the evaluator),
/// its reward, and the search's statistics.
#[derive(Clone, Debug)]
pub(crate) struct Child {
    pub reach: Reachable,
    pub utility: f64,
    /// `utility − λ·length`; `−∞` when the utility is not finite (never chosen).
    pub reward: f64,
    /// The node this child leads to, once made.
    pub node: Option<usize>,
    pub visits: u32,
    /// The sum of the returns seen through this child.
    pub total: f64,
}

impl Child {
    pub fn mean(&self) -> f64 {
        self.total / self.visits as f64
    }
}

/// A belief state at a pose, `depth` views into the sequence.
pub(crate) struct Node {
    pub scene: Scene,
    pub pose: Viewpoint,
    pub depth: usize,
    /// `None` until expanded.
    pub children: Option<Vec<Child>>,
    pub visits: u32,
}

/// The tree and what it took to grow it.
pub(crate) struct Tree<'a> {
    pub ev: &'a mut Evaluator,
    pub source: &'a dyn ViewSource,
    pub task: Task,
    pub options: HorizonOptions,
    pub nodes: Vec<Node>,
    pub views_evaluated: usize,
    pub requests: usize,
}

impl<'a> Tree<'a> {
    pub fn new(ev: &'a mut Evaluator, source: &'a dyn ViewSource, scene: &Scene, pose: &Viewpoint, task: Task, options: HorizonOptions) -> Tree<'a> {
        let root = Node { scene: scene.clone(), pose: *pose, depth: 0, children: None, visits: 0 };
        Tree { ev, source, task, options, nodes: vec![root], views_evaluated: 0, requests: 0 }
    }

    /// Evaluates the children of node `id` (once): one evaluator request for all of them.
    pub fn expand(&mut self, id: usize) -> Result<()> {
        if self.nodes[id].children.is_some() {
            return Ok(());
        }
        let node = &self.nodes[id];
        let reach = self.source.views(&node.scene, &node.pose, id as u64)?;
        let children = if reach.is_empty() {
            Vec::new()
        } else {
            let views: Vec<Viewpoint> = reach.iter().map(|r| r.view).collect();
            let utilities = self.ev.utilities(&node.scene, &views, self.task)?;
            self.views_evaluated += views.len();
            self.requests += 1;
            let lambda = self.options.travel_cost;
            reach
                .into_iter()
                .zip(utilities)
                .map(|(reach, u)| {
                    let utility = u as f64;
                    let reward = if utility.is_finite() { utility - lambda * reach.length } else { f64::NEG_INFINITY };
                    Child { reach, utility, reward, node: None, visits: 0, total: 0.0 }
                })
                .collect()
        };
        self.nodes[id].children = Some(children);
        Ok(())
    }

    /// The node child `c` of node `id` leads to (made on first use: the beliefs after its view).
    pub fn child_node(&mut self, id: usize, c: usize) -> usize {
        if let Some(n) = self.children(id)[c].node {
            return n;
        }
        let parent = &self.nodes[id];
        let view = self.children(id)[c].reach.view;
        let node = Node { scene: after_view(&parent.scene, &view, self.task), pose: view, depth: parent.depth + 1, children: None, visits: 0 };
        self.nodes.push(node);
        let n = self.nodes.len() - 1;
        self.nodes[id].children.as_mut().expect("expanded")[c].node = Some(n);
        n
    }

    /// The children of an expanded node.
    pub fn children(&self, id: usize) -> &[Child] {
        self.nodes[id].children.as_deref().expect("the node is expanded")
    }

    /// The child of node `id` with the largest utility (ties: the lowest index), if any is finite.
    pub fn best_by_utility(&self, id: usize) -> Option<usize> {
        let u: Vec<f64> = self.children(id).iter().map(|c| c.utility).collect();
        crate::vocab::argmax(&u).filter(|b| b.utility.is_finite()).map(|b| b.index)
    }

    /// The child of node `id` with the largest reward (ties: the lowest index), if any is finite.
    pub fn best_by_reward(&self, id: usize) -> Option<usize> {
        let r: Vec<f64> = self.children(id).iter().map(|c| c.reward).collect();
        crate::vocab::argmax(&r).filter(|b| b.utility.is_finite()).map(|b| b.index)
    }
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
    let bytes = nodes * (NODE_BYTES + scene_bytes + CHILD_BYTES * source.most_views() as u128);
    let what = match options.search {
        Search::Greedy => format!("a greedy search of horizon {}", options.horizon),
        Search::Mcts => format!(
            "an MCTS search of horizon {}, iterations {} ({nodes} nodes of {} views)",
            options.horizon,
            options.iterations,
            source.most_views()
        ),
    };
    crate::eval::memory::check(bytes, limit, &what)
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
