//! Candidates a robot can reach: with a map, drawn uniformly over the places whose collision-free
//! path from the pose is within the travel budget ([`ReachField`]); without one, in the disc or ball
//! of [`super::sampling::sample_candidates`] (the same draws, bit for bit). And the cheaper subset
//! the horizon planner's deeper nodes draw from: the places a straight collision-free move within
//! the budget reaches ([`sample_straight_candidates`]).

use rand::Rng;

use super::sampling::{SAMPLING_CHUNK, directed, draw_chunks, is_feasible_with, sample_chunks, sample_chunks_where};
use crate::scene::geodesic::{ReachError, ReachField, StraightMoves};
use crate::scene::{Scene, Vec3, Viewpoint};

/// The field a plan from `pose` with `budget` and `clearance` draws its candidates from: an error
/// (naming the input to blame) for a pose outside the map or not in a free cell, a budget or
/// clearance that is not a distance, or a budget too short to leave the pose's cell.
pub fn plan_field(scene: &Scene, pose: &Viewpoint, budget: f64, clearance: f64) -> Result<ReachField, ReachError> {
    let field = ReachField::compute(scene, &pose.position, clearance, budget)?;
    field.check_room()?;
    Ok(field)
}

/// `n` candidates reachable from `field`'s start within `budget` (at most the field's): with a map
/// uniform over the reached free space (a reached cell uniformly, then a point uniform in it, kept
/// when its path is within the budget and it is feasible with the field's clearance,
/// [`is_feasible_with`]), the view directions as [`super::sampling::sample_candidates`] draws them. Without a
/// map exactly [`super::sampling::sample_candidates`]'s candidates (with the field's clearance). Deterministic
/// for a seed, whatever the thread count; fewer than `n` when the reachable region is (almost) empty.
pub fn sample_reachable_candidates(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    n: usize,
    seed: u64,
    field: &ReachField,
) -> Vec<Viewpoint> {
    reachable_chunks(scene, pose, budget, n, seed, field, 0..n.div_ceil(SAMPLING_CHUNK))
}

/// The sampling chunks `chunks` of [`sample_reachable_candidates`], in order.
pub(super) fn reachable_chunks(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    n: usize,
    seed: u64,
    field: &ReachField,
    chunks: std::ops::Range<usize>,
) -> Vec<Viewpoint> {
    let clearance = field.clearance();
    let Some(cells) = field.reached_cells() else {
        return sample_chunks(scene, pose, budget, clearance, n, seed, chunks);
    };
    let budget = budget.min(field.budget());
    if cells.is_empty() || budget.is_nan() || budget < 0.0 {
        return Vec::new();
    }
    let dims = scene.dims;
    draw_chunks(n, seed, chunks, |rng| {
        let (min, side) = cells[rng.random_range(0..cells.len())];
        let x = min.x + side * rng.random::<f64>();
        let y = min.y + side * rng.random::<f64>();
        let z = if dims == 3 { min.z + side * rng.random::<f64>() } else { 0.0 };
        let p = Vec3::new(x, y, z);
        let v = directed(dims, p, rng);
        (is_feasible_with(scene, &p, clearance) && field.distance(&p).is_some_and(|d| d <= budget)).then_some(v)
    })
}

/// `n` candidates a straight move from `pose` within `budget` reaches: drawn as
/// [`super::sampling::sample_candidates`] draws them (uniform in the disc or ball of radius
/// `budget`, directions uniform), kept when feasible with `clearance` ([`is_feasible_with`]) and,
/// with `moves` (the scene's map), when the segment from the pose touches only cells a path may
/// use ([`StraightMoves::segment_is_clear`]): their path is that segment, and its length, the
/// straight distance, is their geodesic distance. A subset of the reachable places (none around a
/// corner). Without `moves`, [`super::sampling::sample_candidates`]'s candidates with the
/// clearance, bit for bit. Deterministic for a seed, whatever the thread count.
pub fn sample_straight_candidates(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    clearance: f64,
    n: usize,
    seed: u64,
    moves: Option<&StraightMoves>,
) -> Vec<Viewpoint> {
    let mut start = pose.position;
    if scene.dims == 2 {
        start.z = 0.0;
    }
    // The segment first: it rejects the draws behind a wall in a few steps, where the
    // feasibility test reads every occluder and the clearance's cells.
    sample_chunks_where(scene, pose, budget, n, seed, 0..n.div_ceil(SAMPLING_CHUNK), |p| {
        moves.is_none_or(|m| m.segment_is_clear(&start, p)) && is_feasible_with(scene, p, clearance)
    })
}
