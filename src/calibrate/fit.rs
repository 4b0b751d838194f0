//! Fitting the factor parameters θ and the power `p` to a measurement log by maximum likelihood
//! (MODEL.md "Calibrated factors"): the hold-out split, the fit at each power, and the
//! profile-likelihood interval of every parameter.

use rayon::prelude::*;

use super::likelihood::{Reduced, log_likelihood, reduce, replay};
use super::log::MeasurementLog;
use super::objective::Objective;
use super::optimiser::{Training, maximise, maximise_all};
use super::parameters::{BOUNDS, PARAMETERS, factors_with, paper_theta};
use crate::error::{PermapError, Result};
use crate::scene::FactorConfig;
use crate::seeds::mix_seed;
use crate::stats::{chi2_quantile, nees_interval};
use crate::vocab::Task;
/// A fitted parameter with its profile-likelihood interval.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Fitted {
    pub name: &'static str,
    pub value: f64,
    /// The profile-likelihood interval at the fit's level.
    pub interval: (f64, f64),
    /// Whether each end of the interval is a bound of the search (the data do not close it).
    pub at_bound: (bool, bool),
}

/// What a fit found.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    pub task: Task,
    pub objective: Objective,
    pub factors: FactorConfig,
    pub parameters: Vec<Fitted>,
    /// The maximum log-likelihood (training part) for `p = 1` and `p = 2`.
    pub log_likelihood_by_power: [f64; 2],
    /// The training part's log-likelihood with the starting factors, and with the fitted ones.
    pub log_likelihood: (f64, f64),
    pub train: usize,
    pub held_out: usize,
    /// The held-out part's log-likelihood with the starting factors, and with the fitted ones.
    pub held_out_log_likelihood: (f64, f64),
    /// Metric: the held-out average NIS with the starting and the fitted factors, and its interval.
    pub held_out_nis: Option<(f64, f64, (f64, f64))>,
    pub level: f64,
    /// The fit's `ln Ψ` checked through an Evaluator (`evaluate::check_with_evaluator`), when it
    /// was.
    pub evaluator: Option<EvaluatorCheck>,
}

/// The Evaluator's `ln Ψ^p` against the reduced geometry's at one θ.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Agreement {
    /// The log-likelihood of all the fit's measurements (training and held out) from the reduced
    /// geometry, and from the Evaluator's `ln Ψ^p`.
    pub log_likelihood: (f64, f64),
    /// The largest `|Δ ln Ψ^p| / max(1, |ln Ψ^p|)` over the measurements.
    pub worst_rel_error: f64,
    /// The measurements beyond MODEL.md's tolerance (an `f32` path may fall on the other side of
    /// a parabola's edge).
    pub beyond_tolerance: usize,
}

/// The check of a fit's `ln Ψ` through an Evaluator, at the start (the paper's θ, `p = 1`) and at
/// the fitted θ and `p`, with the time one evaluation of every measurement takes each way.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EvaluatorCheck {
    /// The path that ran (`Evaluator::describe`).
    pub path: String,
    pub measurements: usize,
    /// The scenes they were evaluated in (one Evaluator request each).
    pub scenes: usize,
    pub at_start: Agreement,
    pub at_fit: Agreement,
    /// Seconds per evaluation of `ln Ψ(θ)` of every measurement: from the reduced geometry (the
    /// mean of repeated runs), and through the Evaluator (the mean of the two checks).
    pub seconds_reduced: f64,
    pub seconds_evaluator: f64,
}

/// How a fit is run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitOptions {
    /// The interval level (0.95).
    pub level: f64,
    /// The share of `(run, target)` groups held out for the consistency check (0.2).
    pub held_out: f64,
    /// The seed of the hold-out split.
    pub seed: u64,
    /// Whether to compute the profile intervals (they take most of a fit's time).
    pub intervals: bool,
    /// Which powers to try (both by default).
    pub powers: [bool; 2],
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions { level: 0.95, held_out: 0.2, seed: 0, intervals: true, powers: [true, true] }
    }
}

/// Splits `data` into (training, held out) by `(run, target)` group, `share` of the groups held out
/// (at least one when `share > 0` and there are two or more; none when `share` is 0), chosen by a
/// seeded hash.
pub fn split(data: Vec<Reduced>, share: f64, seed: u64) -> (Vec<Reduced>, Vec<Reduced>) {
    let hash = |g: &(String, usize)| {
        let mut h = mix_seed(seed, &[0x484f_4c44, g.1 as u64]);
        for b in g.0.bytes() {
            h = mix_seed(h, &[b as u64]);
        }
        h
    };
    let mut groups: Vec<(u64, (String, usize))> = data.iter().map(|r| (hash(&r.group), r.group.clone())).collect();
    groups.sort();
    groups.dedup();
    let n_out = if share > 0.0 && groups.len() >= 2 {
        ((groups.len() as f64 * share).round() as usize).clamp(1, groups.len() - 1)
    } else {
        0
    };
    let out: std::collections::HashSet<(String, usize)> = groups.into_iter().take(n_out).map(|(_, g)| g).collect();
    data.into_iter().partition(|r| !out.contains(&r.group))
}

/// Fits `log`'s measurements of `task` (ground truth when every one has it, else the innovations or
/// the next measurement's class), starting from the paper's factors.
pub fn fit_log(log: &MeasurementLog, task: Task, options: &FitOptions) -> Result<Fit> {
    let with_truth = log.measurements.iter().filter(|m| m.task == task).all(|m| m.truth.is_some());
    let objective = match (task, with_truth) {
        (Task::Metric, true) => Objective::MetricErrors,
        (Task::Metric, false) => Objective::MetricInnovations,
        (Task::Semantic, true) => Objective::SemanticTruth,
        (Task::Semantic, false) => Objective::SemanticNext,
    };
    fit_log_with(log, task, objective, options)
}

/// [`fit_log`] by a given objective (of `task`; one that needs ground truth needs it on every
/// measurement it uses).
pub fn fit_log_with(log: &MeasurementLog, task: Task, objective: Objective, options: &FitOptions) -> Result<Fit> {
    let metric = matches!(objective, Objective::MetricErrors | Objective::MetricInnovations | Objective::MetricFilter);
    if metric != (task == Task::Metric) {
        return Err(PermapError::InvalidRequest(format!(
            "the objective \"{}\" is not one of the {task} task",
            objective.describe()
        )));
    }
    let like = log.measurements.iter().find(|m| m.task == task).map(|m| m.scene.factors).unwrap_or_default();
    let data = reduce(log, task, objective)?;
    fit_reduced(data, task, objective, &like, options)
}

/// Fits reduced measurements (see [`fit_log`]); `like` gives the occlusion width rule and the
/// profile of the factor block written.
pub fn fit_reduced(
    data: Vec<Reduced>,
    task: Task,
    objective: Objective,
    like: &FactorConfig,
    options: &FitOptions,
) -> Result<Fit> {
    if !(options.level > 0.0 && options.level < 1.0) {
        return Err(PermapError::InvalidRequest(format!("the interval level {} is not in (0, 1)", options.level)));
    }
    let (train, held) = split(data, options.held_out, options.seed);
    let training = Training::new(&train);
    let start = paper_theta();
    let mut by_power = [f64::NEG_INFINITY; 2];
    let mut best: Option<([f64; 5], f64, u32)> = None;
    // Both powers at once (each fit is independent of the other: the result does not depend on
    // the thread count), then the more likely, p = 1 on a tie.
    let powers: Vec<u32> = (1..=2u32).filter(|p| options.powers[*p as usize - 1]).collect();
    let fits: Vec<([f64; 5], f64)> =
        powers.par_iter().map(|&p| maximise_all(&training, p, start, 3000)).collect::<Result<Vec<_>>>()?;
    for (&p, &(theta, l)) in powers.iter().zip(&fits) {
        by_power[p as usize - 1] = l;
        if best.as_ref().is_none_or(|b| l > b.1) {
            best = Some((theta, l, p));
        }
    }
    let (theta, l_max, p) = best.ok_or_else(|| PermapError::InvalidRequest("no power of Ψ to try".into()))?;
    let threshold = 0.5 * chi2_quantile(1.0, options.level);
    let parameters: Vec<Fitted> = if options.intervals {
        // The ten ends (five parameters, two sides) in parallel, each searched on its own.
        let sides: Vec<(usize, usize)> = (0..5).flat_map(|i| [(i, 0), (i, 1)]).collect();
        let ends = sides
            .par_iter()
            .map(|&(i, side)| profile_end(&training, p, &theta, l_max, i, side, threshold))
            .collect::<Result<Vec<_>>>()?;
        (0..5)
            .map(|i| {
                let ((lo, lo_bound), (hi, hi_bound)) = (ends[2 * i], ends[2 * i + 1]);
                Fitted { name: PARAMETERS[i], value: theta[i], interval: (lo, hi), at_bound: (lo_bound, hi_bound) }
            })
            .collect()
    } else {
        (0..5)
            .map(|i| Fitted { name: PARAMETERS[i], value: theta[i], interval: (theta[i], theta[i]), at_bound: (false, false) })
            .collect()
    };
    let before = log_likelihood(&train, &start, 1);
    let held_ll = (log_likelihood(&held, &start, 1), log_likelihood(&held, &theta, p));
    let nis = |t: &[f64; 5], pw: u32| {
        if objective == Objective::MetricFilter {
            return Some(replay(&held, t, pw).1).filter(|v| v.is_finite());
        }
        let v: Vec<f64> = held.iter().filter_map(|r| r.nis(pw as f64 * r.log_psi(t))).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let held_out_nis = match (nis(&start, 1), nis(&theta, p), held.first()) {
        (Some(b), Some(a), Some(r)) => Some((b, a, nees_interval(r.dims(), held.len(), options.level))),
        _ => None,
    };
    Ok(Fit {
        task,
        objective,
        factors: factors_with(like, &theta, p),
        parameters,
        log_likelihood_by_power: by_power,
        log_likelihood: (before, l_max),
        train: train.len(),
        held_out: held.len(),
        held_out_log_likelihood: held_ll,
        held_out_nis,
        level: options.level,
        evaluator: None,
    })
}

/// One end of the profile-likelihood interval of parameter `i` (`side` 0 the lower, 1 the upper)
/// and whether it is the bound: the outermost value on that side whose profile is within
/// `threshold` of the maximum. The profile of a discontinuous factor (the paper's parabola edge)
/// need not fall monotonically, so the side is scanned on a grid out to the bound (denser near the
/// estimate) before bisecting past the outermost point inside; each point's others are
/// re-maximised from the neighbour's optimum and from the estimate, keeping the better.
fn profile_end(
    training: &Training,
    p: u32,
    theta: &[f64; 5],
    l_max: f64,
    i: usize,
    side: usize,
    threshold: f64,
) -> Result<(f64, bool)> {
    const GRID: usize = 12;
    let others: Vec<usize> = (0..5).filter(|&j| j != i).collect();
    let profile = |x: f64, warm: &[f64; 5]| -> Result<([f64; 5], f64)> {
        let (mut a, mut b) = (*warm, *theta);
        a[i] = x;
        b[i] = x;
        let ra = maximise(training, p, a, &others, 400)?;
        let rb = maximise(training, p, b, &others, 400)?;
        Ok(if ra.1 >= rb.1 { ra } else { rb })
    };
    let bound = if side == 0 { BOUNDS[i].0 } else { BOUNDS[i].1 };
    let mut inside = (theta[i], *theta);
    let mut outside: Option<f64> = None;
    let mut warm = *theta;
    for k in 1..=GRID {
        let f = (k as f64 / GRID as f64).powi(2);
        let x = theta[i] + (bound - theta[i]) * f;
        let (t, l) = profile(x, &warm)?;
        warm = t;
        if l_max - l <= threshold {
            inside = (x, t);
            outside = None;
        } else if outside.is_none() {
            outside = Some(x);
        }
    }
    Ok(match outside {
        None => (bound, true),
        Some(mut out) => {
            for _ in 0..8 {
                let mid = 0.5 * (inside.0 + out);
                let (t, l) = profile(mid, &inside.1)?;
                if l_max - l > threshold {
                    out = mid;
                } else {
                    inside = (mid, t);
                }
            }
            (0.5 * (inside.0 + out), false)
        }
    })
}
