//! The next-best-view selector: seeded candidate sampling around the current pose, and the choice
//! of the candidate with the largest utility (MODEL.md, horizon 1).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::model::gain;
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

/// The paper's number of candidates per step.
pub const DEFAULT_SAMPLES: usize = 100;
/// The paper's travel budget (m).
pub const DEFAULT_BUDGET: f64 = 2.0;
/// Candidates drawn per parallel chunk; chunk `i` draws from ChaCha8 stream `i` of the seed, so the
/// output depends on the seed and `n` only, not on the number of threads.
pub const SAMPLING_CHUNK: usize = 4096;
/// A draw that is rejected this many times in a row ends its chunk (the feasible region is empty
/// or nearly so).
pub const MAX_REJECTIONS: usize = 10_000;

/// How the planner samples candidates around the current pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanOptions {
    /// `N`, the number of candidates.
    pub samples: usize,
    /// `B`, the radius of the disc (2D) or ball (3D) around the pose, in metres.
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
}

impl Plan {
    /// The plan as the JSON `permap plan --out` writes: `{"best": {"index", "position", "heading"
    /// (2D) or "yaw" and "pitch" (3D), "utility", "gains"}, "candidates", "task", "backend"}`.
    pub fn to_json(&self, dims: usize, task: Task) -> serde_json::Value {
        let v = &self.view;
        let mut best = serde_json::json!({
            "index": self.index,
            "position": v.position.iter().take(dims).copied().collect::<Vec<f64>>(),
            "utility": self.utility,
            "gains": self.gains,
        });
        if dims == 2 {
            best["heading"] = serde_json::json!(v.yaw);
        } else {
            best["yaw"] = serde_json::json!(v.yaw);
            best["pitch"] = serde_json::json!(v.pitch);
        }
        serde_json::json!({ "best": best, "candidates": self.candidates, "task": task.name(), "backend": self.backend })
    }
}

/// Whether a candidate position is allowed: inside the bounds, not strictly inside an occluder,
/// no closer to a target's estimated position than its radius or the sensor's `min_range` (a view
/// that close could not measure the target), and with a map in a free cell: a camera cannot stand
/// inside an object.
pub fn is_feasible(scene: &Scene, p: &Vec3) -> bool {
    is_feasible_with(scene, p, 0.0)
}

/// [`is_feasible`], with every map cell within `clearance` of `p` free too.
pub fn is_feasible_with(scene: &Scene, p: &Vec3, clearance: f64) -> bool {
    let outside = |centre: &Vec3, radius: f64| (p - centre).norm_squared() >= radius * radius;
    let stand_off = |t: &crate::scene::Target| t.radius.max(scene.sensor.min_range);
    scene.bounds.contains(p, scene.dims)
        && scene.occluders.iter().all(|o| outside(&o.position, o.radius))
        && scene.targets.iter().all(|t| outside(&t.position, stand_off(t)))
        && scene.map.as_ref().is_none_or(|m| m.is_free_within(p, clearance))
}

fn draw(scene: &Scene, pose: &Viewpoint, budget: f64, rng: &mut ChaCha8Rng) -> Viewpoint {
    use std::f64::consts::TAU;
    if scene.dims == 2 {
        let r = budget * rng.random::<f64>().sqrt();
        let phi = TAU * rng.random::<f64>();
        let heading = TAU * rng.random::<f64>();
        let p = pose.position + Vec3::new(r * phi.cos(), r * phi.sin(), 0.0);
        Viewpoint { position: Vec3::new(p.x, p.y, 0.0), yaw: heading, pitch: 0.0 }
    } else {
        let unit = |rng: &mut ChaCha8Rng| {
            let z: f64 = 2.0 * rng.random::<f64>() - 1.0;
            let phi = TAU * rng.random::<f64>();
            let s = (1.0 - z * z).max(0.0).sqrt();
            Vec3::new(s * phi.cos(), s * phi.sin(), z)
        };
        let r = budget * rng.random::<f64>().cbrt();
        let p = pose.position + unit(rng) * r;
        // A direction uniform on the sphere: yaw uniform, sin(pitch) uniform in [−1, 1].
        let yaw = TAU * rng.random::<f64>();
        let pitch = (2.0 * rng.random::<f64>() - 1.0).clamp(-1.0, 1.0).asin();
        Viewpoint { position: p, yaw, pitch }
    }
}

/// `n` candidates drawn uniformly in the disc (2D) or ball (3D) of radius `budget` around `pose`,
/// inside `scene.bounds`, not inside an occluder nor within the minimum range of a target ([`is_feasible`]; rejected draws are redrawn), with view
/// directions uniform (2D: heading in `[0, 2π)`; 3D: uniform on the sphere). Deterministic for a
/// seed (and independent of the thread count); parallel, so `n` in the millions is fine.
///
/// If the feasible region is empty or almost so, a draw that is rejected [`MAX_REJECTIONS`] times
/// in a row ends its chunk, and fewer than `n` candidates come back (none if the region is empty);
/// [`sample_candidates_checked`] makes that an error.
pub fn sample_candidates(scene: &Scene, pose: &Viewpoint, budget: f64, n: usize, seed: u64) -> Vec<Viewpoint> {
    sample_chunks(scene, pose, budget, 0.0, n, seed, 0..n.div_ceil(SAMPLING_CHUNK))
}

/// The sampling chunks `chunks` of [`sample_candidates`]`(scene, pose, budget, n, seed)`, in order:
/// the candidates of a request drawn part by part are those of the whole request.
fn sample_chunks(
    scene: &Scene,
    pose: &Viewpoint,
    budget: f64,
    clearance: f64,
    n: usize,
    seed: u64,
    chunks: std::ops::Range<usize>,
) -> Vec<Viewpoint> {
    let budget = if budget.is_finite() { budget.max(0.0) } else { 0.0 };
    let parts: Vec<Vec<Viewpoint>> = chunks
        .into_par_iter()
        .map(|chunk| {
            let len = SAMPLING_CHUNK.min(n - chunk * SAMPLING_CHUNK);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(chunk as u64);
            let mut out = Vec::with_capacity(len);
            'draws: while out.len() < len {
                for _ in 0..MAX_REJECTIONS {
                    let v = draw(scene, pose, budget, &mut rng);
                    if is_feasible_with(scene, &v.position, clearance) {
                        out.push(v);
                        continue 'draws;
                    }
                }
                break;
            }
            out
        })
        .collect();
    parts.concat()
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
    Plan { index, view, utility, gains, candidates, backend: ev.describe() }
}

/// Samples candidates around `pose` with `options` and plans, in constant memory
/// ([`plan_streamed`] without utilities).
pub fn plan_from_pose(ev: &mut Evaluator, scene: &Scene, pose: &Viewpoint, options: &PlanOptions, task: Task) -> Result<Plan> {
    plan_streamed(ev, scene, pose, options, task, None)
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

/// [`sample_candidates_checked`] and [`plan`] (or, with `observer` wanting utilities,
/// [`plan_with_utilities`]) in batches of [`PLAN_BATCH_CHUNKS`] sampling chunks: the same
/// candidates and the same choice, but only one batch in memory, so any `options.samples` runs in
/// constant memory. `observer` sees each batch (and its utilities when `want_utilities`).
pub fn plan_streamed(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    options: &PlanOptions,
    task: Task,
    mut observer: Option<(PlanObserver<'_>, bool)>,
) -> Result<Plan> {
    scene.check_task(task)?;
    check_budget(options.budget)?;
    let n = options.samples;
    if n == 0 {
        return Err(PermapError::InvalidRequest("no candidates to choose from".into()));
    }
    let chunks = n.div_ceil(SAMPLING_CHUNK);
    let mut best: Option<(crate::vocab::Best, Viewpoint)> = None;
    let mut drawn = 0;
    for first_chunk in (0..chunks).step_by(PLAN_BATCH_CHUNKS) {
        let range = first_chunk..(first_chunk + PLAN_BATCH_CHUNKS).min(chunks);
        let cands = sample_chunks(scene, pose, options.budget, options.clearance, n, options.seed, range);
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
