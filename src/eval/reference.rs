//! The `f64` model as an evaluator path: the same requests as the fast paths, answered by
//! [`crate::model`] (results rounded to `f32` only at the end; the best candidate's utility in `f64`).

use crate::model::{factors, gain};
use crate::scene::{Grid, Scene, Viewpoint};
use crate::vocab::{Best, TargetSelection, Task, argmax};

/// `ln Ψ` at every cell of `grid` into `out` (which then holds just those values).
pub fn log_psi_grid_into(scene: &Scene, grid: &Grid, sel: TargetSelection, out: &mut Vec<f32>) {
    let values = factors::log_psi_grid(scene, grid, sel);
    out.clear();
    out.extend(values.iter().map(|&v| v as f32));
}

/// `ln Ψ_k(q)` for every (candidate, target) pair into `out`, candidate-major.
pub fn log_psi_candidates_into(scene: &Scene, cands: &[Viewpoint], out: &mut Vec<f32>) {
    let values = factors::log_psi_candidates(scene, cands);
    out.clear();
    out.extend(values.iter().map(|&v| v as f32));
}

/// The utility of every candidate.
pub fn utilities(scene: &Scene, cands: &[Viewpoint], task: Task) -> Vec<f32> {
    gain::utilities(scene, cands, task).iter().map(|&u| u as f32).collect()
}

/// The best candidate, chosen on the `f64` utilities.
pub fn best(scene: &Scene, cands: &[Viewpoint], task: Task) -> Option<Best> {
    argmax(&gain::utilities(scene, cands, task))
}
