//! How the robot of a floor-plan world moves: along the geodesic paths of the map
//! ([`ReachField`]), through doors and around furniture, instead of in straight lines. A move is
//! taken only when every piece of its path keeps the robot's clearance from every wall and block
//! ([`FloorPlan::segment_is_clear`]) and its end is free ([`World::is_free`]). In a circle world
//! the robot moves in a straight line wherever the planner samples, as in the paper.

use crate::planner::{self, Reachable};
use crate::scene::geodesic::{ReachField, path_length};
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::seeds::mix_seed;
use crate::sim::building::FloorPlan;
use crate::sim::config::ExperimentConfig;
use crate::sim::world::World;

/// `config.candidates` candidate moves from `pose` (beyond the sensor's `min_range` of every target
/// estimate, [`planner::sample_candidates`]'s rules): in a floor plan drawn among the places
/// reachable within the budget along the map's paths, each with a path the robot can take
/// ([`FloorMoves`]); in a circle world the straight moves the paper's robot makes. Drawn in rounds
/// of 4× the count, the first feasible ones kept. `node` is the horizon planner's node (0: the
/// robot's pose), whose draws have seeds of their own.
pub(crate) fn candidate_moves(
    config: &ExperimentConfig,
    world: &World,
    scene: &Scene,
    pose: &Viewpoint,
    env: usize,
    step: usize,
    node: u64,
) -> Vec<Reachable> {
    let floor = world.plan.as_ref().map(|_| FloorMoves::from(world, scene, pose, config.budget));
    let mut out = Vec::with_capacity(config.candidates);
    for round in 0..8u64 {
        let seed = if node == 0 {
            mix_seed(config.seed, &[CANDIDATES, env as u64, step as u64, round])
        } else {
            mix_seed(config.seed, &[CANDIDATES, env as u64, step as u64, round, node])
        };
        let left = config.candidates - out.len();
        match &floor {
            Some(None) => break, // the map refuses the pose (never seen: every view is free)
            Some(Some(moves)) => {
                let drawn = moves.sample(scene, pose, 4 * config.candidates, seed);
                let feasible = drawn.into_iter().filter_map(|v| moves.path_to(&v.position).map(|path| (v, path)));
                out.extend(feasible.take(left).map(|(view, path)| Reachable { view, length: path_length(&path), path }));
            }
            None => {
                let drawn = planner::sample_candidates(scene, pose, config.budget, 4 * config.candidates, seed);
                out.extend(drawn.into_iter().take(left).map(|v| Reachable::straight(pose, v, scene.dims)));
            }
        }
        if out.len() == config.candidates {
            break;
        }
    }
    out
}

const CANDIDATES: u64 = 0x4341_4e44;

/// The places the robot of a floor-plan world can reach from a pose within a travel budget.
pub(crate) struct FloorMoves<'a> {
    world: &'a World,
    plan: &'a FloorPlan,
    field: ReachField,
}

impl<'a> FloorMoves<'a> {
    /// The moves from `pose` within `budget` metres in `world`'s floor plan (`scene` is the
    /// planner's scene of it, which holds the map), or `None` in a circle world or where the map
    /// refuses the pose (a pose is always free in practice: every view is).
    ///
    /// The field keeps the robot's clearance plus half a cell from every blocking cell, so that
    /// the points of a passable cell (not only its centre) are about that far from the walls.
    pub(crate) fn from(world: &'a World, scene: &Scene, pose: &Viewpoint, budget: f64) -> Option<FloorMoves<'a>> {
        let plan = world.plan.as_deref()?;
        let clearance = plan.config.robot_clearance + 0.5 * plan.config.resolution;
        let field = ReachField::compute(scene, &pose.position, clearance, budget).ok()?;
        Some(FloorMoves { world, plan, field })
    }

    /// `n` candidates reachable within the budget, drawn with `seed`
    /// ([`planner::sample_reachable_candidates`]).
    pub(crate) fn sample(&self, scene: &Scene, pose: &Viewpoint, n: usize, seed: u64) -> Vec<Viewpoint> {
        planner::sample_reachable_candidates(scene, pose, self.field.budget(), n, seed, &self.field)
    }

    /// The path the robot takes to `to` (the pose first, `to` last), or `None` when `to` is not
    /// free or a piece of the path would come closer than the robot's clearance to a wall or block.
    pub(crate) fn path_to(&self, to: &Vec3) -> Option<Vec<Vec3>> {
        if !self.world.is_free(to) {
            return None;
        }
        let path = self.field.path_to(to)?;
        path.windows(2).all(|w| self.plan.segment_is_clear(&w[0], &w[1])).then_some(path)
    }
}
