//! The next-best-view selector: seeded candidate sampling around the current pose (with a map,
//! among the places reachable within the budget: [`reach`]), and the choice of the candidate with
//! the largest utility (MODEL.md, horizon 1); [`tree`] plans sequences of views ahead (the
//! horizon planner: [`belief`] the expected beliefs along a branch, [`mcts`] its UCT search).

use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::model::gain;
use crate::scene::geodesic::{ReachField, path_length};
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

pub mod belief;
mod horizon_options;
pub mod mcts;
pub mod reach;
pub mod sampling;
mod search_tree;
pub mod tree;

pub use reach::sample_reachable_candidates;
pub use sampling::{MAX_REJECTIONS, SAMPLING_CHUNK, is_feasible, is_feasible_with, sample_candidates};
pub use tree::{HorizonOptions, HorizonPlan, Reachable, Rollout, Search, ViewSource, plan_horizon};

/// The paper's number of candidates per step.
pub const DEFAULT_SAMPLES: usize = 100;
/// The paper's travel budget (m).
pub const DEFAULT_BUDGET: f64 = 2.0;
/// How the planner samples candidates around the current pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanOptions {
    /// `N`, the number of candidates.
    pub samples: usize,
    /// `B`, the travel budget in metres: without a map the radius of the disc (2D) or ball (3D)
    /// around the pose; with a map the length of the collision-free path to a candidate.
    pub budget: f64,
    pub seed: u64,
    /// With a map: the free space every candidate keeps around it, in metres (0: its own cell
    /// free is enough).
    pub clearance: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions { samples: DEFAULT_SAMPLES, budget: DEFAULT_BUDGET, seed: 0, clearance: 0.0 }
    }
}

/// The chosen view.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Its index in the candidate list.
    pub index: usize,
    pub view: Viewpoint,
    /// Its utility, recomputed in `f64` by [`gain::utility`] (the sum of `gains`).
    pub utility: f64,
    /// The gain of every target from the chosen view (`f64`, [`gain::target_gains`]).
    pub gains: Vec<f64>,
    /// How many candidates were compared.
    pub candidates: usize,
    /// The evaluator that chose it ([`Evaluator::describe`]).
    pub backend: String,
    /// The collision-free path from the pose to the view (the pose first), when the plan knows the
    /// pose: a straight segment in open space, the map's geodesic path otherwise ([`ReachField`]).
    pub path: Option<Vec<Vec3>>,
}

impl Plan {
    /// The length of [`Plan::path`] (m).
    pub fn path_length(&self) -> Option<f64> {
        self.path.as_deref().map(path_length)
    }

    /// The plan with its path from `field`'s start (none where the view is out of its reach).
    pub fn with_path_from(mut self, field: &ReachField) -> Plan {
        self.path = field.path_to(&self.view.position);
        self
    }
}

impl Plan {
    /// The plan as the JSON `permap plan --out` writes: `{"best": {"index", "position", "heading"
    /// (2D) or "yaw" and "pitch" (3D), "utility", "gains", "path" and "path_length" (when the path
    /// is known)}, "candidates", "task", "backend"}`.
    pub fn to_json(&self, dims: usize, task: Task) -> serde_json::Value {
        let v = &self.view;
        let mut best = serde_json::json!({
            "index": self.index,
            "position": v.position.iter().take(dims).copied().collect::<Vec<f64>>(),
            "utility": self.utility,
            "gains": self.gains,
        });
        if let Some(path) = &self.path {
            let points: Vec<Vec<f64>> = path.iter().map(|p| p.iter().take(dims).copied().collect()).collect();
            best["path"] = serde_json::json!(points);
            best["path_length"] = serde_json::json!(path_length(path));
        }
        if dims == 2 {
            best["heading"] = serde_json::json!(v.yaw);
        } else {
            best["yaw"] = serde_json::json!(v.yaw);
            best["pitch"] = serde_json::json!(v.pitch);
        }
        serde_json::json!({ "best": best, "candidates": self.candidates, "task": task.name(), "backend": self.backend })
    }
}

/// [`sample_candidates`], but an `InvalidRequest` error when fewer than `n` candidates could be
/// drawn (the disc or ball around the pose has no, or almost no, room inside the bounds and
/// outside the occluders).
pub fn sample_candidates_checked(scene: &Scene, pose: &Viewpoint, budget: f64, n: usize, seed: u64) -> Result<Vec<Viewpoint>> {
    check_budget(budget)?;
    let cands = sample_candidates(scene, pose, budget, n, seed);
    check_drawn(scene, pose, budget, cands.len(), n)?;
    Ok(cands)
}

/// [`sample_reachable_candidates`], but an `InvalidRequest` error for a budget that is not a
/// finite distance or when fewer than `n` candidates could be drawn.
pub fn sample_reachable_candidates_checked(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    n: usize,
    seed: u64,
    field: &ReachField,
) -> Result<Vec<Viewpoint>> {
    check_budget(budget)?;
    let cands = sample_reachable_candidates(scene, pose, budget, n, seed, field);
    check_drawn(scene, pose, budget, cands.len(), n)?;
    Ok(cands)
}

fn check_budget(budget: f64) -> Result<()> {
    if !(budget.is_finite() && budget >= 0.0) {
        return Err(PermapError::InvalidRequest(format!("the budget {budget} is not a finite distance >= 0")));
    }
    Ok(())
}

/// An error when only `drawn` of `n` candidates could be drawn.
fn check_drawn(scene: &Scene, pose: &Viewpoint, budget: f64, drawn: usize, n: usize) -> Result<()> {
    if drawn < n {
        return Err(PermapError::InvalidRequest(format!(
            "could draw only {drawn} of {n} candidates within {budget} m of {:?}: the region inside the bounds, outside the occluders, beyond sensor.min_range of the targets and in the map's free cells (with the clearance) is empty or too small",
            pose.position.iter().take(scene.dims).collect::<Vec<_>>()
        )));
    }
    Ok(())
}

/// The best of `cands` for `task`: the index from `ev.best`, then the chosen view's per-target
/// gains and utility in `f64` ([`gain::target_gains`]). Errors on an empty candidate set or a
/// semantic task without `class_probs`.
pub fn plan(ev: &mut Evaluator, scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<Plan> {
    check_plan_request(scene, cands, task)?;
    let best = ev.best(scene, cands, task)?;
    plan_at(ev, scene, cands, task, best.index)
}

/// [`plan`], also returning every candidate's utility (input order): one evaluation serves both,
/// and the choice is the argmax of those utilities (ties: the lowest index, as in [`plan`]).
pub fn plan_with_utilities(ev: &mut Evaluator, scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<(Plan, Vec<f32>)> {
    check_plan_request(scene, cands, task)?;
    let utilities = ev.utilities(scene, cands, task)?;
    let best = crate::vocab::argmax(&utilities).ok_or_else(crate::vocab::best::no_finite_utility)?;
    Ok((plan_at(ev, scene, cands, task, best.index)?, utilities))
}

fn check_plan_request(scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<()> {
    if cands.is_empty() {
        return Err(PermapError::InvalidRequest("no candidates to choose from".into()));
    }
    scene.check_task(task)
}

/// The plan for the chosen candidate `index`: its per-target gains and utility in `f64`.
fn plan_at(ev: &Evaluator, scene: &Scene, cands: &[Viewpoint], task: Task, index: usize) -> Result<Plan> {
    let view = *cands
        .get(index)
        .ok_or_else(|| PermapError::InvalidRequest(format!("the evaluator chose candidate {index} of {}", cands.len())))?;
    Ok(plan_of(ev, scene, task, index, view, cands.len()))
}

/// The plan of the chosen `view` (candidate `index` of `candidates`).
fn plan_of(ev: &Evaluator, scene: &Scene, task: Task, index: usize, view: Viewpoint, candidates: usize) -> Plan {
    let gains = gain::target_gains(scene, &view, task);
    let utility = gains.iter().sum();
    Plan { index, view, utility, gains, candidates, backend: ev.describe(), path: None }
}

/// Samples candidates around `pose` with `options` and plans, in constant memory
/// ([`plan_streamed`] without utilities): the plan of the sampled set, without a path.
pub fn plan_from_pose(ev: &mut Evaluator, scene: &Scene, pose: &Viewpoint, options: &PlanOptions, task: Task) -> Result<Plan> {
    plan_streamed(ev, scene, pose, options, task, None)
}

/// [`plan_from_pose`], the plan carrying its path from the pose ([`plan_reachable`]): what
/// `permap plan` writes and `permap.plan` returns.
pub fn plan_with_path(ev: &mut Evaluator, scene: &Scene, pose: &Viewpoint, options: &PlanOptions, task: Task) -> Result<Plan> {
    check_stream_request(scene, options, task)?;
    let field = reach::plan_field(scene, pose, options.budget, options.clearance)?;
    plan_reachable(ev, scene, pose, options, task, &field, None)
}

/// Candidates sampled and evaluated at a time by [`plan_streamed`]: 64 sampling chunks.
pub const PLAN_BATCH_CHUNKS: usize = 64;

/// What [`plan_streamed`] hands its observer after each batch.
pub struct PlanBatch<'a> {
    /// The index of the batch's first candidate in the whole request.
    pub first: usize,
    /// The batch's candidates and (when asked for) their utilities.
    pub candidates: &'a [Viewpoint],
    pub utilities: Option<&'a [f32]>,
    /// Candidates drawn so far and asked for in all.
    pub drawn: usize,
    pub requested: usize,
}

/// The observer of a streamed plan: called after every batch; an error stops the plan.
pub type PlanObserver<'a> = &'a mut dyn FnMut(&PlanBatch<'_>) -> Result<()>;

/// [`sample_reachable_candidates`] (without a map: [`sample_candidates_checked`]) and [`plan`]
/// (or, with `observer` wanting utilities, [`plan_with_utilities`]) in batches of
/// [`PLAN_BATCH_CHUNKS`] sampling chunks: the same candidates and the same plan (no path, as the
/// plan of a candidate set), but only one batch in memory, so any `options.samples` runs in
/// constant memory. `observer` sees each batch (and its utilities when `want_utilities`). With a
/// map the errors of a pose or budget it refuses ([`reach::plan_field`]).
pub fn plan_streamed(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    options: &PlanOptions,
    task: Task,
    observer: Option<(PlanObserver<'_>, bool)>,
) -> Result<Plan> {
    check_stream_request(scene, options, task)?;
    let field = reach::plan_field(scene, pose, options.budget, options.clearance)?;
    choose_streamed(ev, scene, pose, options, task, &field, observer)
}

/// [`plan_streamed`] with the field of the pose already at hand (`field`, [`reach::plan_field`]
/// of `pose`, `options.budget` and `options.clearance`; an error otherwise), the plan carrying its
/// collision-free path from the pose ([`Plan::path`]: with a map along the field, otherwise the
/// straight segment).
pub fn plan_reachable(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    options: &PlanOptions,
    task: Task,
    field: &ReachField,
    observer: Option<(PlanObserver<'_>, bool)>,
) -> Result<Plan> {
    let start = if scene.dims == 2 { Vec3::new(pose.position.x, pose.position.y, 0.0) } else { pose.position };
    if field.start() != start || field.budget() != options.budget || field.clearance() != options.clearance {
        return Err(PermapError::InvalidRequest(format!(
            "the reach field (from {:?}, budget {} m, clearance {} m) is not the pose's and options' (from {:?}, budget {} m, clearance {} m)",
            field.start().iter().take(scene.dims).collect::<Vec<_>>(),
            field.budget(),
            field.clearance(),
            start.iter().take(scene.dims).collect::<Vec<_>>(),
            options.budget,
            options.clearance
        )));
    }
    Ok(choose_streamed(ev, scene, pose, options, task, field, observer)?.with_path_from(field))
}

/// The task, budget and sample count of a streamed plan, checked before the field is computed.
fn check_stream_request(scene: &Scene, options: &PlanOptions, task: Task) -> Result<()> {
    scene.check_task(task)?;
    check_budget(options.budget)?;
    if options.samples == 0 {
        return Err(PermapError::InvalidRequest("no candidates to choose from".into()));
    }
    Ok(())
}

/// The streamed choice among the candidates of `field` ([`plan_streamed`]).
fn choose_streamed(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    options: &PlanOptions,
    task: Task,
    field: &ReachField,
    mut observer: Option<(PlanObserver<'_>, bool)>,
) -> Result<Plan> {
    check_stream_request(scene, options, task)?;
    let n = options.samples;
    let chunks = n.div_ceil(SAMPLING_CHUNK);
    let mut best: Option<(crate::vocab::Best, Viewpoint)> = None;
    let mut drawn = 0;
    for first_chunk in (0..chunks).step_by(PLAN_BATCH_CHUNKS) {
        let range = first_chunk..(first_chunk + PLAN_BATCH_CHUNKS).min(chunks);
        let cands = reach::reachable_chunks(scene, pose, options.budget, n, options.seed, field, range);
        if cands.is_empty() {
            continue;
        }
        let want_utilities = observer.as_ref().is_some_and(|(_, u)| *u);
        let (batch_best, utilities) = if want_utilities {
            let u = ev.utilities(scene, &cands, task)?;
            (crate::vocab::argmax(&u), Some(u))
        } else {
            // A batch without a finite utility holds no choice; the other batches may.
            match ev.best(scene, &cands, task) {
                Ok(b) => (Some(b), None),
                Err(PermapError::Numerical(_)) => (None, None),
                Err(e) => return Err(e),
            }
        };
        if let Some(b) = batch_best {
            let global = crate::vocab::Best { index: drawn + b.index, ..b };
            if best.as_ref().is_none_or(|(cur, _)| crate::vocab::better(global.utility, global.index, cur.utility, cur.index)) {
                best = Some((global, cands[b.index]));
            }
        }
        if let Some((observe, _)) = observer.as_mut() {
            let batch = PlanBatch {
                first: drawn,
                candidates: &cands,
                utilities: utilities.as_deref(),
                drawn: drawn + cands.len(),
                requested: n,
            };
            observe(&batch)?;
        }
        drawn += cands.len();
    }
    check_drawn(scene, pose, options.budget, drawn, n)?;
    let (best, view) = best.ok_or_else(crate::vocab::best::no_finite_utility)?;
    Ok(plan_of(ev, scene, task, best.index, view, drawn))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_are_deterministic_and_distinct() {
        let scene = Scene::from_json_str(
            r#"{"dims": 2, "bounds": {"min": [-10, -10], "max": [10, 10]}, "targets": [{"position": [0.0, 0.0]}]}"#,
            "<t>",
        )
        .unwrap();
        let pose = Viewpoint::planar(0.0, 0.0, 0.0);
        let a = sample_candidates(&scene, &pose, 2.0, 2 * SAMPLING_CHUNK + 5, 7);
        let b = sample_candidates(&scene, &pose, 2.0, 2 * SAMPLING_CHUNK + 5, 7);
        assert_eq!(a, b);
        assert_eq!(a.len(), 2 * SAMPLING_CHUNK + 5);
        assert_ne!(a[0], a[SAMPLING_CHUNK]);
        // A prefix is stable when n grows within a chunk boundary.
        let c = sample_candidates(&scene, &pose, 2.0, SAMPLING_CHUNK, 7);
        assert_eq!(&a[..SAMPLING_CHUNK], &c[..]);
    }
}
