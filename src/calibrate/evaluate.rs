//! The fit's `ln Ψ(θ)` through the [`Evaluator`] (the GPU where there is one, else the fast CPU
//! path): each measurement's scene with θ, the measurements that share a scene evaluated together
//! as its candidates. The optimisation reads the reduced geometry instead (`likelihood.rs`): 5× faster
//! than the fast CPU path per evaluation and 85× faster than lavapipe, in `f64`
//! (BENCHMARKS.md#calibration-reduced-geometry-or-the-evaluator); this checks it against the
//! Evaluator at the start and at the optimum.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use super::fit::{Agreement, EvaluatorCheck, Fit};
use super::likelihood::{Reduced, log_likelihood_given, reduce};
use super::log::MeasurementLog;
use super::parameters::{factors_with, paper_theta, theta_of};
use crate::error::Result;
use crate::eval::Evaluator;
use crate::scene::{Scene, Viewpoint};

/// MODEL.md's tolerance on `ln Ψ`: `|Δ| ≤ 1e-4 · max(1, |ln Ψ|)`.
const TOLERANCE: f64 = 1e-4;

/// `ln Ψ^p` of every measurement of `data` at θ, through `ev`, in `data`'s order.
pub fn evaluator_log_psi(
    log: &MeasurementLog,
    data: &[Reduced],
    theta: &[f64; 5],
    p: u32,
    ev: &mut Evaluator,
) -> Result<Vec<f64>> {
    // The measurements of each scene (by identity: the log shares one `Arc` per scene line).
    let mut groups: Vec<(Arc<Scene>, Vec<usize>)> = Vec::new();
    let mut index: HashMap<*const Scene, usize> = HashMap::new();
    for (i, r) in data.iter().enumerate() {
        let scene = &log.measurements[r.source()].scene;
        let g = *index.entry(Arc::as_ptr(scene)).or_insert_with(|| {
            groups.push((scene.clone(), Vec::new()));
            groups.len() - 1
        });
        groups[g].1.push(i);
    }
    let mut out = vec![0.0; data.len()];
    let mut values = Vec::new();
    for (scene, members) in &groups {
        let mut s = (**scene).clone();
        s.factors = factors_with(&s.factors, theta, p);
        let cands: Vec<Viewpoint> = members.iter().map(|&i| log.measurements[data[i].source()].view).collect();
        ev.log_psi_candidates_into(&s, &cands, &mut values)?;
        let nt = s.targets.len();
        for (c, &i) in members.iter().enumerate() {
            out[i] = values[c * nt + log.measurements[data[i].source()].target] as f64;
        }
    }
    Ok(out)
}

/// Checks `fit` (of `log`) through `ev`: every measurement the fit used, at the start and at the
/// optimum.
pub fn check_with_evaluator(log: &MeasurementLog, fit: &Fit, ev: &mut Evaluator) -> Result<EvaluatorCheck> {
    let data = reduce(log, fit.task, fit.objective, fit.estimator.unwrap_or_default())?;
    let start = paper_theta();
    let theta = theta_of(&fit.factors);
    let p = fit.factors.psi_power;
    let mut evaluator_seconds = 0.0;
    let mut agree = |t: &[f64; 5], p: u32, ev: &mut Evaluator| -> Result<Agreement> {
        let clock = Instant::now();
        let got = evaluator_log_psi(log, &data, t, p, ev)?;
        evaluator_seconds += clock.elapsed().as_secs_f64() / 2.0;
        let want: Vec<f64> = data.iter().map(|r| p as f64 * r.log_psi(t)).collect();
        // A NaN from either side counts as the largest difference.
        let rel: Vec<f64> = got
            .iter()
            .zip(&want)
            .map(|(g, w)| Some((g - w).abs() / w.abs().max(1.0)).filter(|e| !e.is_nan()).unwrap_or(f64::INFINITY))
            .collect();
        Ok(Agreement {
            log_likelihood: (log_likelihood_given(&data, &want), log_likelihood_given(&data, &got)),
            worst_rel_error: rel.iter().copied().fold(0.0, f64::max),
            beyond_tolerance: rel.iter().filter(|&&e| e > TOLERANCE).count(),
        })
    };
    let at_start = agree(&start, 1, ev)?;
    let at_fit = agree(&theta, p, ev)?;
    // The reduced evaluation, repeated for at least 0.2 s.
    let clock = Instant::now();
    let mut runs = 0u32;
    let mut sink = 0.0;
    while runs < 3 || clock.elapsed().as_secs_f64() < 0.2 {
        sink += data.iter().map(|r| p as f64 * r.log_psi(&theta)).sum::<f64>();
        runs += 1;
    }
    let seconds_reduced = clock.elapsed().as_secs_f64() / runs as f64;
    std::hint::black_box(sink);
    let scenes: std::collections::HashSet<*const Scene> =
        data.iter().map(|r| Arc::as_ptr(&log.measurements[r.source()].scene)).collect();
    Ok(EvaluatorCheck {
        path: ev.describe(),
        measurements: data.len(),
        scenes: scenes.len(),
        at_start,
        at_fit,
        seconds_reduced,
        seconds_evaluator: evaluator_seconds,
    })
}
