//! Equivalence checking: random scenes from a seed, and the comparison of the fast CPU and GPU
//! paths against the `f64` reference under MODEL.md's tolerance and boundary rule.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::eval::Evaluator;
use crate::model::{factors, gain, sensor, visibility};
use crate::scene::{Grid, Profile, Scene, Viewpoint};
use crate::testkit::workloads::{random_candidates, random_scene, with_random_map};
use crate::vocab::{Best, Reduction, TargetSelection, Task};

/// MODEL.md's tolerance. On `ln Ψ` it is `|Δ| ≤ TOLERANCE · max(1, |reference|)`: for
/// `ln Ψ ≤ 1` an absolute error of 1e-4 on `ln Ψ` is a relative error of 1e-4 on `Ψ` (Ψ's relative
/// error is checked as well). On utilities it is relative: `|Δ| ≤ TOLERANCE · max(|reference|,
/// UTILITY_FLOOR)`.
pub const TOLERANCE: f64 = 1e-4;

/// Utilities below this (nats) are compared with the absolute error `TOLERANCE · UTILITY_FLOOR`
/// = 1e-5 nats. The semantic gain is a difference of entropies (up to ln 16 ≈ 2.8 nats per
/// target, summed over the visible targets) that `f32` resolves only to about 1e-6 nats (measured:
/// a reference gain of exactly 0 comes out as ±1.8e-7; a utility of 8.4e-3 was 1.07e-6 off on
/// lavapipe), so a purely relative check is not attainable for utilities near 0.
pub const UTILITY_FLOOR: f64 = 0.1;
/// Ψ's relative error is checked where the reference `ln Ψ` is at most this (Ψ fits an `f32`):
/// beyond it the fast paths' output is `ln Ψ` alone, held to [`TOLERANCE`] relative, and one
/// rounding of an `f32` `ln Ψ` near 10³ is already 6·10⁻⁵ of Ψ.
pub const PSI_CHECKED_UP_TO_LN: f64 = 88.7;
/// The largest share of points that may be excluded as near a parabola or field-of-view boundary (0.1%).
pub const MAX_EXCLUDED_SHARE: f64 = 1e-3;
/// The largest share of points that may be excluded as near a traversal boundary of the map
/// (MAPS.md: "a small minority"; grids aligned with the map's cells put whole rows on cell faces).
pub const MAX_TRAVERSAL_EXCLUDED_SHARE: f64 = 2e-2;

/// The outcome of comparing one output array with the reference.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Comparison {
    /// Points compared (not excluded).
    pub compared: usize,
    /// Points excluded as near a boundary (of any kind).
    pub excluded: usize,
    /// Of those, the points excluded only as near a traversal boundary of the map.
    pub excluded_traversal: usize,
    /// The worst relative error, as [`TOLERANCE`] defines it for the kind of value.
    pub worst_rel_error: f64,
    /// The worst relative error of `Ψ = exp(ln Ψ)` (log-valued comparisons only).
    pub worst_psi_rel_error: f64,
    /// Messages naming the index, both values and the difference (at most 10).
    pub failures: Vec<String>,
    /// How many points failed in all.
    pub failed: usize,
    /// The point of the worst relative error: index, both values, the difference.
    pub worst: Option<String>,
}

impl Comparison {
    /// Whether every compared point is within tolerance and at most 0.1% were excluded.
    pub fn passed(&self) -> bool {
        self.failed == 0 && self.compared > 0 && self.excluded_ok()
    }

    /// Whether the excluded share is at most [`MAX_EXCLUDED_SHARE`].
    pub fn excluded_ok(&self) -> bool {
        let all = (self.compared + self.excluded) as f64;
        (self.excluded - self.excluded_traversal) as f64 <= MAX_EXCLUDED_SHARE * all
            && self.excluded_traversal as f64 <= MAX_TRAVERSAL_EXCLUDED_SHARE * all
    }

    /// Merges another comparison into this one.
    pub fn merge(&mut self, other: Comparison) {
        self.compared += other.compared;
        self.excluded += other.excluded;
        self.excluded_traversal += other.excluded_traversal;
        if other.worst_rel_error > self.worst_rel_error || self.worst.is_none() {
            self.worst = other.worst.clone();
        }
        self.worst_rel_error = self.worst_rel_error.max(other.worst_rel_error);
        self.worst_psi_rel_error = self.worst_psi_rel_error.max(other.worst_psi_rel_error);
        self.failed += other.failed;
        for f in other.failures {
            if self.failures.len() < 10 {
                self.failures.push(f);
            }
        }
    }

    /// A one-paragraph summary (with the first failures).
    pub fn summary(&self) -> String {
        let mut s = format!(
            "compared {}, excluded {} ({:.4}%; {} at traversal boundaries), worst rel error {:.3e}, worst Ψ rel error {:.3e}, {} failed",
            self.compared,
            self.excluded,
            100.0 * self.excluded as f64 / (self.compared + self.excluded).max(1) as f64,
            self.excluded_traversal,
            self.worst_rel_error,
            self.worst_psi_rel_error,
            self.failed
        );
        if !self.excluded_ok() {
            s.push_str(&format!(
                "; more than {}% of the points were excluded (or {}% at traversal boundaries)",
                MAX_EXCLUDED_SHARE * 100.0,
                MAX_TRAVERSAL_EXCLUDED_SHARE * 100.0
            ));
        }
        if let Some(w) = &self.worst {
            s.push_str(&format!("\n  worst: {w}"));
        }
        for f in &self.failures {
            s.push_str("\n  ");
            s.push_str(f);
        }
        s
    }
}

/// Compares `got` with `reference` value by value; `excluded[i]` marks points near a boundary.
/// `log_valued`: the values are `ln Ψ`, so Ψ's relative error is checked too. `what` names the
/// output in failure messages.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN must fail: `!(x <= tol)`
pub fn compare(what: &str, reference: &[f64], got: &[f32], excluded: &[bool], log_valued: bool) -> Comparison {
    let mut c = Comparison::default();
    if reference.len() != got.len() {
        c.failed = 1;
        c.failures.push(format!("{what}: {} values expected, {} returned", reference.len(), got.len()));
        return c;
    }
    for (i, (&r, &g)) in reference.iter().zip(got).enumerate() {
        if excluded.get(i).copied().unwrap_or(false) {
            c.excluded += 1;
            continue;
        }
        c.compared += 1;
        let g = g as f64;
        let diff = g - r;
        let scale = if log_valued { r.abs().max(1.0) } else { r.abs().max(UTILITY_FLOOR) };
        let rel = if g.is_finite() && r.is_finite() {
            diff.abs() / scale
        } else if g == r {
            0.0
        } else {
            f64::INFINITY
        };
        let psi_rel = if !log_valued || r > PSI_CHECKED_UP_TO_LN {
            0.0
        } else if rel.is_finite() {
            diff.exp_m1().abs()
        } else {
            f64::INFINITY
        };
        if rel > c.worst_rel_error || c.worst.is_none() {
            c.worst = Some(format!("{what}[{i}]: got {g:.9e}, reference {r:.9e}, difference {diff:.3e}"));
        }
        c.worst_rel_error = c.worst_rel_error.max(rel);
        c.worst_psi_rel_error = c.worst_psi_rel_error.max(psi_rel);
        if !(rel <= TOLERANCE) || !(psi_rel <= TOLERANCE) {
            c.failed += 1;
            if c.failures.len() < 10 {
                c.failures.push(format!(
                    "{what}[{i}]: got {g:.9e}, reference {r:.9e}, difference {diff:.3e} (rel {rel:.3e}{})",
                    if log_valued { format!(", Ψ rel {psi_rel:.3e}") } else { String::new() }
                ));
            }
        }
    }
    c
}

/// Compares a grid of `ln Ψ` from an evaluator with the reference.
pub fn check_grid(ev: &mut Evaluator, scene: &Scene, grid: &Grid, sel: TargetSelection) -> Result<Comparison> {
    let got = ev.log_psi_grid(scene, grid, sel)?;
    let reference = factors::log_psi_grid(scene, grid, sel);
    let near: Vec<(bool, bool)> = (0..grid.cell_count())
        .map(|i| {
            let q = grid.cell_centre(i);
            (factors::near_boundary_selected(scene, &q, sel), near_traversal_selected(scene, &q, sel))
        })
        .collect();
    Ok(compare_excluding(&format!("grid {}x{}x{} {sel:?}", grid.nx, grid.ny, grid.nz), &reference, &got, &near, true))
}

/// Compares `ln Ψ` of every (candidate, target) pair with the reference.
pub fn check_candidates(ev: &mut Evaluator, scene: &Scene, cands: &[Viewpoint]) -> Result<Comparison> {
    let got = ev.log_psi_candidates(scene, cands)?;
    let reference = factors::log_psi_candidates(scene, cands);
    let nt = scene.targets.len();
    let near: Vec<(bool, bool)> = (0..cands.len() * nt)
        .map(|i| {
            let (q, k) = (&cands[i / nt].position, i % nt);
            (factors::near_boundary(scene, k, q), visibility::near_traversal_boundary(scene, k, q, traversal_eps(scene)))
        })
        .collect();
    Ok(compare_excluding("ln Ψ[c * targets + k]", &reference, &got, &near, true))
}

/// [`compare`] with the points near a (parabola or field-of-view, traversal) boundary excluded,
/// those near a traversal boundary only counted apart.
fn compare_excluding(what: &str, reference: &[f64], got: &[f32], near: &[(bool, bool)], log_valued: bool) -> Comparison {
    let excluded: Vec<bool> = near.iter().map(|&(a, b)| a || b).collect();
    let mut c = compare(what, reference, got, &excluded, log_valued);
    c.excluded_traversal = near.iter().filter(|&&(a, b)| b && !a).count();
    c
}

/// Whether candidate `view`'s utility is excluded from comparisons: some target within `1e-5` of
/// its visibility boundary, or a visible target near a parabola or a traversal boundary.
pub fn utility_excluded(scene: &Scene, view: &Viewpoint) -> bool {
    let (a, b) = utility_near(scene, view);
    a || b
}

/// Why a utility is excluded: near a field-of-view or parabola boundary, near a traversal boundary.
fn utility_near(scene: &Scene, view: &Viewpoint) -> (bool, bool) {
    let mut near = (false, false);
    for (k, t) in scene.targets.iter().enumerate() {
        let m = sensor::visibility_margin(scene, view, &t.position);
        near.0 |= m.abs() < 1e-5 || (m >= 0.0 && factors::near_boundary(scene, k, &view.position));
        near.1 |= m >= 0.0 && visibility::near_traversal_boundary(scene, k, &view.position, traversal_eps(scene));
    }
    near
}

/// How far the endpoints of a ray move in MAPS.md's boundary rule for the `f32` paths: 1e-6 m, or
/// four `f32` roundings of the largest coordinate relative to the scene's centre where that is more.
pub fn traversal_eps(scene: &Scene) -> f64 {
    let half = (scene.bounds.max - scene.bounds.min).abs().max() / 2.0;
    let map_far = scene.map.as_ref().map_or(0.0, |m| {
        let e = m.extent();
        let c = (scene.bounds.max + scene.bounds.min) / 2.0;
        (e.min - c).abs().max().max((e.max - c).abs().max())
    });
    1e-6f64.max(4.0 * f32::EPSILON as f64 * half.max(map_far))
}

/// Whether a ray of any target touched by `sel` is near a traversal boundary at `q`.
fn near_traversal_selected(scene: &Scene, q: &crate::scene::Vec3, sel: TargetSelection) -> bool {
    let eps = traversal_eps(scene);
    match sel {
        TargetSelection::Target(k) => visibility::near_traversal_boundary(scene, k, q, eps),
        TargetSelection::Reduce(_) => (0..scene.targets.len()).any(|k| visibility::near_traversal_boundary(scene, k, q, eps)),
    }
}

/// Compares the utilities of an evaluator with [`gain::utilities`] on the candidates `subset`
/// (all when `None`); returns the comparison and the reference utilities of the subset.
pub fn check_utilities(
    ev: &mut Evaluator,
    scene: &Scene,
    cands: &[Viewpoint],
    task: Task,
    subset: Option<&[usize]>,
) -> Result<Comparison> {
    let got = ev.utilities(scene, cands, task)?;
    let all: Vec<usize>;
    let idx = match subset {
        Some(s) => s,
        None => {
            all = (0..cands.len()).collect();
            &all
        }
    };
    let picked: Vec<Viewpoint> = idx.iter().map(|&i| cands[i]).collect();
    let reference = gain::utilities(scene, &picked, task);
    let near: Vec<(bool, bool)> = picked.iter().map(|v| utility_near(scene, v)).collect();
    let got_picked: Vec<f32> = if got.len() == cands.len() { idx.iter().map(|&i| got[i]).collect() } else { got };
    Ok(compare_excluding(&format!("U {task:?}"), &reference, &got_picked, &near, false))
}

/// Checks that an evaluator's `best` is the reference's next best view, or ties with it within the
/// tolerance (`reference`: every candidate's reference utility). One failure per wrong choice.
pub fn check_best(ev: &mut Evaluator, scene: &Scene, cands: &[Viewpoint], task: Task, reference: &[f64]) -> Result<Comparison> {
    let got = ev.best(scene, cands, task)?;
    Ok(compare_best(got, scene, cands, task, reference))
}

/// Compares a chosen candidate with the reference utilities: the same index, or a tie within the
/// tolerance, and the chosen utility within the tolerance of its reference value.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN must fail: `!(x <= tol)`
pub fn compare_best(got: Best, scene: &Scene, cands: &[Viewpoint], task: Task, reference: &[f64]) -> Comparison {
    let mut c = Comparison { compared: 1, ..Comparison::default() };
    let Some((want, u_best)) = gain::best(reference) else {
        return c;
    };
    let u_got = reference.get(got.index).copied().unwrap_or(f64::NAN);
    let tol = TOLERANCE * u_best.abs().max(UTILITY_FLOOR);
    let rel_value = (got.utility - u_got).abs() / u_got.abs().max(UTILITY_FLOOR);
    c.worst_rel_error = rel_value;
    // A tie: the chosen and the best reference utilities are within the tolerance of each other
    // (each path may be off by `tol`, hence `2·tol` between two of its values).
    let tie = (u_best - u_got).abs() <= 2.0 * tol;
    if got.index != want && !tie || !(rel_value <= TOLERANCE) {
        if utility_excluded(scene, &cands[want]) || got.index < cands.len() && utility_excluded(scene, &cands[got.index]) {
            c.compared = 0;
            c.excluded = 1;
            return c;
        }
        c.failed = 1;
        c.failures.push(format!(
            "best {task:?}: chose {} (utility {:.9e}, reference {u_got:.9e}); the reference chooses {want} (utility {u_best:.9e}), difference {:.3e}",
            got.index,
            got.utility,
            u_best - u_got
        ));
    }
    c
}

/// One row of a [`VerifyReport`]: a path (`gpu`/`cpu`) on a workload.
#[derive(Clone, Debug, PartialEq)]
pub struct VerifyRow {
    pub path: String,
    pub workload: String,
    pub comparison: Comparison,
}

impl VerifyRow {
    pub fn passed(&self) -> bool {
        self.comparison.passed()
    }
}

/// The outcome of [`run`]: one row per path and workload.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VerifyReport {
    pub scenes: usize,
    pub seed: u64,
    pub rows: Vec<VerifyRow>,
}

impl VerifyReport {
    /// Whether every row passed.
    pub fn passed(&self) -> bool {
        !self.rows.is_empty() && self.rows.iter().all(VerifyRow::passed)
    }

    /// A table: path, workload, worst rel error, excluded, compared, pass.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<6} {:<18} {:>12} {:>12} {:>10} {:>12}  result\n",
            "path", "workload", "worst rel", "worst Ψ rel", "excluded", "compared"
        );
        for r in &self.rows {
            let c = &r.comparison;
            s.push_str(&format!(
                "{:<6} {:<18} {:>12.3e} {:>12.3e} {:>10} {:>12}  {}\n",
                r.path,
                r.workload,
                c.worst_rel_error,
                c.worst_psi_rel_error,
                c.excluded,
                c.compared,
                if r.passed() { "pass" } else { "FAIL" }
            ));
            if !r.passed() {
                s.push_str(&format!("  {}\n", c.summary().replace('\n', "\n  ")));
            }
        }
        s
    }
}

/// The workloads of scene `i` of a run: its scene (dimension, ablation, profile cycle through
/// every combination), a grid, a target selection and the candidates.
pub fn workload(seed: u64, i: usize) -> (Scene, Grid, TargetSelection, Vec<Viewpoint>) {
    // 32 consecutive scenes cover every (dimension, profile, ablation) combination.
    let dims = 2 + (i % 2);
    let ablation_index = (i / 4) % 8;
    let profile = if (i / 2).is_multiple_of(2) { Profile::Paper } else { Profile::Smooth };
    let scene_seed = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(i as u64);
    let scene = random_scene(scene_seed, dims, ablation_index, profile);
    // Every third scene has a random map and its visibility factor (MAPS.md).
    let scene = if i % 3 == 2 { with_random_map(scene, scene_seed ^ 0x3A3A) } else { scene };
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed ^ 0xA5A5);
    let res = if dims == 2 { rng.random_range(24..64) } else { rng.random_range(10..18) };
    let grid = Grid::for_scene(&scene, res).expect("positive resolution");
    let sel = match rng.random_range(0..4) {
        0 => TargetSelection::Target(rng.random_range(0..scene.targets.len())),
        1 => TargetSelection::Reduce(Reduction::Min),
        2 => TargetSelection::Reduce(Reduction::Max),
        _ => TargetSelection::Reduce(Reduction::Mean),
    };
    let cands = random_candidates(&scene, 300, scene_seed ^ 0x5A5A);
    (scene, grid, sel, cands)
}

/// Checks every evaluator against the reference on `n_scenes` random scenes from `seed`: 2D and 3D
/// grids, candidate sets, utilities of both tasks and the chosen view, every ablation and both
/// profiles.
pub fn run(n_scenes: usize, seed: u64, evaluators: &mut [&mut Evaluator]) -> Result<VerifyReport> {
    let mut report = VerifyReport { scenes: n_scenes, seed, rows: Vec::new() };
    for ev in evaluators.iter_mut() {
        let path = ev.backend().name().to_string();
        let names = ["grid2d", "grid3d", "candidates", "utility-metric", "utility-semantic", "best-metric", "best-semantic"];
        let mut rows: Vec<(String, Comparison)> = names.iter().map(|w| (w.to_string(), Comparison::default())).collect();
        for i in 0..n_scenes {
            let (scene, grid, sel, cands) = workload(seed, i);
            let g = check_grid(ev, &scene, &grid, sel)?;
            rows[if scene.dims == 2 { 0 } else { 1 }].1.merge(g);
            rows[2].1.merge(check_candidates(ev, &scene, &cands)?);
            for (t, task) in [Task::Metric, Task::Semantic].into_iter().enumerate() {
                if !tasks_of(&scene).contains(&task) {
                    continue;
                }
                rows[3 + t].1.merge(check_utilities(ev, &scene, &cands, task, None)?);
                let reference = gain::utilities(&scene, &cands, task);
                rows[5 + t].1.merge(check_best(ev, &scene, &cands, task, &reference)?);
            }
        }
        for (workload, comparison) in rows {
            report.rows.push(VerifyRow { path: path.clone(), workload, comparison });
        }
    }
    Ok(report)
}

/// The tasks a scene supports ([`Scene::check_task`]: semantic only with beliefs).
pub fn tasks_of(scene: &Scene) -> Vec<Task> {
    Task::ALL.into_iter().filter(|&t| scene.check_task(t).is_ok()).collect()
}
