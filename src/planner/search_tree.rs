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
    /// The move from `from` to `view` along `field` (computed from `from`): its collision-free
    /// path and that path's length (the straight move where the field has no path to it).
    pub fn along(field: &crate::scene::geodesic::ReachField, from: &Viewpoint, view: Viewpoint) -> Reachable {
        let path = field.path_to(&view.position).unwrap_or_else(|| vec![from.position, view.position]);
        let length = crate::scene::geodesic::path_length(&path);
        Reachable { view, length, path }
    }

    /// The straight move from `from` to `view`.
    pub fn straight(from: &Viewpoint, view: Viewpoint, dims: usize) -> Reachable {
        let d = view.position - from.position;
        let length = if dims == 2 { (d.x * d.x + d.y * d.y).sqrt() } else { d.norm() };
        Reachable { view, length, path: vec![from.position, view.position] }
    }
}

/// Where the children of a node come from: the views reachable from `pose` in `scene`. `node` is
/// the node's label (0: the root; the others from the child indices of the branch that leads to
/// it, so the same branch draws the same views in every search and whatever the thread count),
/// for the source to seed its draw with.
pub trait ViewSource {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> Result<Vec<Reachable>>;
    /// [`ViewSource::views`] of every `(scene, pose, node)`, in order (a source whose draws may
    /// run side by side does them in parallel; by default one after the other, stopping at the
    /// first error).
    fn views_many(&self, requests: &[(&Scene, &Viewpoint, u64)]) -> Result<Vec<Vec<Reachable>>> {
        requests.iter().map(|&(scene, pose, node)| self.views(scene, pose, node)).collect()
    }
    /// The most views one call returns (for the search's memory estimate).
    fn most_views(&self) -> usize;
    /// The bytes the source keeps for the whole search in `scene`, beyond its views (for the
    /// memory estimate; none by default).
    fn shared_bytes(&self, _scene: &Scene) -> u128 {
        0
    }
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
    /// An unvisited child with `utility`: its reward is `utility − λ·length` (`−∞` when the
    /// utility is not finite).
    fn new(reach: Reachable, utility: f64, lambda: f64) -> Child {
        let reward = if utility.is_finite() { utility - lambda * reach.length } else { f64::NEG_INFINITY };
        Child { reach, utility, reward, node: None, visits: 0, total: 0.0 }
    }

    pub fn mean(&self) -> f64 {
        self.total / self.visits as f64
    }
}

/// A belief state at a pose, `depth` views into the sequence.
pub(crate) struct Node {
    /// The node's label for its [`ViewSource`]: 0 for the root, else [`child_label`] of its
    /// parent's and its child index, so that a branch gets the same views in every search.
    pub label: u64,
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
        let root = Node { label: 0, scene: scene.clone(), pose: *pose, depth: 0, children: None, visits: 0 };
        Tree { ev, source, task, options, nodes: vec![root], views_evaluated: 0, requests: 0 }
    }

    /// Evaluates the children of node `id` (once): one evaluator request for all of them.
    pub fn expand(&mut self, id: usize) -> Result<()> {
        if self.nodes[id].children.is_some() {
            return Ok(());
        }
        let node = &self.nodes[id];
        let reach = self.source.views(&node.scene, &node.pose, node.label)?;
        let children = if reach.is_empty() {
            Vec::new()
        } else {
            let views: Vec<Viewpoint> = reach.iter().map(|r| r.view).collect();
            let utilities = self.ev.utilities(&node.scene, &views, self.task)?;
            self.views_evaluated += views.len();
            self.requests += 1;
            let lambda = self.options.travel_cost;
            reach.into_iter().zip(utilities).map(|(reach, u)| Child::new(reach, u as f64, lambda)).collect()
        };
        self.nodes[id].children = Some(children);
        Ok(())
    }

    /// Evaluates the children of every node of `ids` not yet expanded, all of them in one
    /// [`Evaluator::utilities_many`] request (a level of the search at once), with the same
    /// children and utilities as [`Tree::expand`] of each in turn.
    pub fn expand_many(&mut self, ids: &[usize]) -> Result<()> {
        let mut todo: Vec<usize> = Vec::new();
        for &id in ids {
            if self.nodes[id].children.is_none() && !todo.contains(&id) {
                todo.push(id);
            }
        }
        let asks: Vec<(&Scene, &Viewpoint, u64)> =
            todo.iter().map(|&id| (&self.nodes[id].scene, &self.nodes[id].pose, self.nodes[id].label)).collect();
        let reaches = self.source.views_many(&asks)?;
        let views: Vec<Vec<Viewpoint>> = reaches.iter().map(|r| r.iter().map(|r| r.view).collect()).collect();
        let requests: Vec<(&Scene, &[Viewpoint])> = todo
            .iter()
            .zip(&views)
            .filter(|(_, v)| !v.is_empty())
            .map(|(&id, v)| (&self.nodes[id].scene, v.as_slice()))
            .collect();
        let mut utilities =
            (if requests.is_empty() { Vec::new() } else { self.ev.utilities_many(&requests, self.task)? }).into_iter();
        if !requests.is_empty() {
            self.requests += 1;
            self.views_evaluated += requests.iter().map(|(_, v)| v.len()).sum::<usize>();
        }
        let lambda = self.options.travel_cost;
        for (id, reach) in todo.into_iter().zip(reaches) {
            let children = if reach.is_empty() {
                Vec::new()
            } else {
                let u = utilities.next().expect("one result per non-empty request");
                reach.into_iter().zip(u).map(|(reach, u)| Child::new(reach, u as f64, lambda)).collect()
            };
            self.nodes[id].children = Some(children);
        }
        Ok(())
    }

    /// [`Tree::child_node`] of every `(node, child)` pair, in order, the new nodes' beliefs
    /// computed in parallel.
    pub fn child_nodes(&mut self, pairs: &[(usize, usize)]) -> Vec<usize> {
        use rayon::prelude::*;
        let task = self.task;
        let fresh: Vec<(usize, usize)> = pairs.iter().copied().filter(|&(id, c)| self.children(id)[c].node.is_none()).collect();
        let nodes = &self.nodes;
        let view = |id: usize, c: usize| nodes[id].children.as_deref().expect("expanded")[c].reach.view;
        let scenes: Vec<Scene> = fresh.par_iter().map(|&(id, c)| after_view(&nodes[id].scene, &view(id, c), task)).collect();
        for ((id, c), scene) in fresh.into_iter().zip(scenes) {
            if self.children(id)[c].node.is_some() {
                continue; // the same pair twice in `pairs`
            }
            let node = Node {
                label: child_label(self.nodes[id].label, c),
                scene,
                pose: self.children(id)[c].reach.view,
                depth: self.nodes[id].depth + 1,
                children: None,
                visits: 0,
            };
            self.nodes.push(node);
            let n = self.nodes.len() - 1;
            self.nodes[id].children.as_mut().expect("expanded")[c].node = Some(n);
        }
        pairs.iter().map(|&(id, c)| self.children(id)[c].node.expect("made above")).collect()
    }

    /// The node child `c` of node `id` leads to (made on first use: the beliefs after its view).
    pub fn child_node(&mut self, id: usize, c: usize) -> usize {
        if let Some(n) = self.children(id)[c].node {
            return n;
        }
        let parent = &self.nodes[id];
        let view = self.children(id)[c].reach.view;
        let node = Node {
            label: child_label(parent.label, c),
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

/// The label of child `c` of the node labelled `parent` (splitmix64 of both; never 0, the root's).
pub(crate) fn child_label(parent: u64, c: usize) -> u64 {
    let mut z = (parent ^ 0x4C41_4245_4C00).wrapping_add((c as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)).max(1)
}
