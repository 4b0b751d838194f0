//! The horizon planner's tree: nodes (a belief state at a pose) and their children (the views a
//! [`ViewSource`] offers from that pose, with their utilities and the search's statistics).
//! Expanding a node evaluates all of its children as one [`Evaluator::utilities`] request in the
//! node's scene; a child's node is made on first use, with the beliefs after its view
//! ([`after_view`]).

use crate::error::Result;
use crate::eval::Evaluator;
use crate::planner::belief::after_view;
use crate::planner::horizon_options::HorizonOptions;
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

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
    pub fn new(
        ev: &'a mut Evaluator,
        source: &'a dyn ViewSource,
        scene: &Scene,
        pose: &Viewpoint,
        task: Task,
        options: HorizonOptions,
    ) -> Tree<'a> {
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
        let node = Node {
            scene: after_view(&parent.scene, &view, self.task),
            pose: view,
            depth: parent.depth + 1,
            children: None,
            visits: 0,
        };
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
