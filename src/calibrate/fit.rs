//! Fitting the factor parameters θ = (δ_o, δ_l, w_l, δ_p, σ_p) and the power `p` to a measurement
//! log by maximum likelihood (MODEL.md "Calibrated factors").
//!
//! Each measurement's scene is reduced once to the geometry the factors read (the parabolas'
//! `(a, c²)`, the squared distances to the previous poses); `ln Ψ(θ)` is then a few `exp`/`ln` per
//! measurement, which the thousands of evaluations of a fit and its profiles need. The occlusion
//! width keeps the scene's rule (`2·(r_t + r_o)` or its `width`), and the visibility factor its
//! scene parameters: neither is fitted.

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use nalgebra::Matrix3;
use rayon::prelude::*;

use super::log::{Estimate, LogMeasurement, MeasurementLog, Observation, Truth};
use crate::error::{PermapError, Result};
use crate::geometry::wrap_angle;
use crate::model::ekf;
use crate::model::factors;
use crate::scene::{FactorConfig, Profile};
use crate::sim::stats::{chi2_quantile, nees_interval};
use crate::sim::world::mix_seed;
use crate::vocab::Task;

/// The fitted parameters, in this order everywhere (names as in the scene's `factors` block).
pub const PARAMETERS: [&str; 5] = ["occlusion.delta", "light.delta", "light.width", "redundancy.delta", "redundancy.sigma"];

/// Each parameter's bounds: the fit searches inside them, and an interval that reaches one says so.
pub const BOUNDS: [(f64, f64); 5] = [(0.0, 50.0), (0.0, 50.0), (0.05, 20.0), (0.0, 50.0), (0.01, 5.0)];

/// The objective a log is fitted by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Objective {
    /// Metric, with ground truth: the measurement errors `z − h(x)` under `N(0, R·Ψ^p)`.
    MetricErrors,
    /// Metric, without: the innovations `z − h(x̂)` under `N(0, H P Hᵀ + R·Ψ^p)`, with the logged
    /// estimates `x̂, P` (the one-step predictive likelihood, given the filter the robot ran).
    MetricInnovations,
    /// Metric, with ground truth: the EKF replayed through each `(run, target)` sequence with
    /// `R·Ψ^p`, from its logged prior; the truth under `N(x̂, P)` after every update (the filter's
    /// own consistency, which the other objectives reach only through the measurement model).
    MetricFilter,
    /// Semantic, with ground truth: `ln` of the true class's probability after the tempered fusion
    /// of the logged belief, `α = 1/Ψ^p`.
    SemanticTruth,
    /// Semantic, without: `ln` of the probability, after that fusion, of the class the next
    /// measurement of the same target (same run) ranks first.
    SemanticNext,
}

impl Objective {
    pub fn describe(self) -> &'static str {
        match self {
            Objective::MetricErrors => "Gaussian log-likelihood of the measurement errors z - h(x) under R·Ψ^p (ground truth)",
            Objective::MetricInnovations => "Gaussian log-likelihood of the innovations under H P Hᵀ + R·Ψ^p (logged estimates)",
            Objective::MetricFilter => {
                "Gaussian log-likelihood of the truth under the EKF posteriors, the filter replayed with R·Ψ^p (ground truth)"
            }
            Objective::SemanticTruth => "log-probability of the true class after the fusion x·z^(1/Ψ^p) (ground truth)",
            Objective::SemanticNext => {
                "log-probability, after the fusion x·z^(1/Ψ^p), of the class the next measurement of the target ranks first"
            }
        }
    }
}

/// One measurement reduced to what `ln Ψ(θ)` and the objective need.
#[derive(Clone, Debug)]
pub struct Reduced {
    /// `(a, c², w)` of every occlusion parabola (width fixed by the scene).
    occlusion: Vec<(f64, f64, f64)>,
    /// `(a, c²)` of every light parabola.
    light: Vec<(f64, f64)>,
    /// `|q − p|²` to every previous pose.
    redundancy: Vec<f64>,
    /// `ln` of the factors that are not fitted (visibility).
    fixed_log: f64,
    profile: Profile,
    data: Data,
    /// The hold-out group: `(run, target)`.
    group: (String, usize),
    /// The measurement's index in the log's `measurements`.
    source: usize,
}

#[derive(Clone, Debug)]
enum Data {
    /// `u = Σ e_j² / σ_j²` and `Σ ln σ_j²` over the `dims` components.
    Errors { u: f64, log_det_r: f64, dims: usize },
    /// The innovation, `H P Hᵀ` and the variances of `R` (padded to 3 with `S[2][2] = 1`).
    Innovation { nu: [f64; 3], hph: Matrix3<f64>, var: [f64; 3], dims: usize },
    /// `ln x_c` and `ln z_c` of every class, and the class scored.
    Classes { log_x: Vec<f64>, log_z: Vec<f64>, label: usize },
    /// One update of a replayed filter: the prior on the group's first measurement.
    Replay {
        prior: Option<Box<ekf::Ekf>>,
        view: crate::scene::Viewpoint,
        z: ekf::RangeBearing,
        truth: crate::scene::Vec3,
        sensor: crate::scene::SensorConfig,
    },
}

fn parabola_log(a: f64, c2: f64, w: f64, delta: f64, profile: Profile) -> f64 {
    if c2 / (w * w) < a {
        match profile {
            Profile::Paper => (delta * (-c2 / a).exp()).ln_1p(),
            Profile::Smooth => {
                let edge = (-(w * w)).exp_m1();
                (delta * (((-c2 / a).exp_m1() - edge) / -edge).max(0.0)).ln_1p()
            }
        }
    } else {
        0.0
    }
}

impl Reduced {
    /// The measurement's index in the log's `measurements`.
    pub fn source(&self) -> usize {
        self.source
    }

    /// `ln Ψ(θ)` before the power, with every family on.
    pub fn log_psi(&self, theta: &[f64; 5]) -> f64 {
        let [d_o, d_l, w_l, d_p, s_p] = *theta;
        let mut sum = self.fixed_log;
        for &(a, c2, w) in &self.occlusion {
            sum += parabola_log(a, c2, w, d_o, self.profile);
        }
        for &(a, c2) in &self.light {
            sum += parabola_log(a, c2, w_l, d_l, self.profile);
        }
        let k = 1.0 / (2.0 * s_p * s_p);
        for &d2 in &self.redundancy {
            sum += (d_p * (-d2 * k).exp()).ln_1p();
        }
        sum
    }

    /// This measurement's log-likelihood with `ln Ψ^p = log_psi_p`.
    fn log_likelihood(&self, log_psi_p: f64) -> f64 {
        const LN_2PI: f64 = 1.837_877_066_409_345_3;
        match &self.data {
            Data::Errors { u, log_det_r, dims } => {
                let d = *dims as f64;
                -0.5 * (d * LN_2PI + log_det_r + d * log_psi_p + u * (-log_psi_p).exp())
            }
            Data::Innovation { nu, hph, var, dims } => {
                let s = log_psi_p.exp();
                let mut m = *hph;
                for i in 0..3 {
                    m[(i, i)] += if i < *dims { var[i] * s } else { 0.0 };
                }
                match m.cholesky() {
                    Some(c) => {
                        let v = nalgebra::Vector3::new(nu[0], nu[1], nu[2]);
                        let y = c.solve(&v);
                        let log_det = 2.0 * c.l().diagonal().iter().map(|x| x.ln()).sum::<f64>();
                        -0.5 * (*dims as f64 * LN_2PI + log_det + v.dot(&y))
                    }
                    None => f64::NEG_INFINITY,
                }
            }
            Data::Replay { .. } => unreachable!("a replayed filter is scored by sequence"),
            Data::Classes { log_x, log_z, label } => {
                let alpha = (-log_psi_p).exp();
                let l: Vec<f64> = log_x.iter().zip(log_z).map(|(x, z)| x + alpha * z).collect();
                let m = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let lse = m + l.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
                l[*label] - lse
            }
        }
    }

    /// The normalised innovation (or error) squared with `ln Ψ^p = log_psi_p` (metric only).
    fn nis(&self, log_psi_p: f64) -> Option<f64> {
        match &self.data {
            Data::Errors { u, .. } => Some(u * (-log_psi_p).exp()),
            Data::Innovation { nu, hph, var, dims } => {
                let s = log_psi_p.exp();
                let mut m = *hph;
                for i in 0..3 {
                    m[(i, i)] += if i < *dims { var[i] * s } else { 0.0 };
                }
                let v = nalgebra::Vector3::new(nu[0], nu[1], nu[2]);
                m.cholesky().map(|c| v.dot(&c.solve(&v)))
            }
            Data::Classes { .. } | Data::Replay { .. } => None,
        }
    }

    fn dims(&self) -> usize {
        match &self.data {
            Data::Errors { dims, .. } | Data::Innovation { dims, .. } => *dims,
            Data::Replay { prior, .. } => prior.as_ref().map_or(2, |e| e.dims),
            Data::Classes { .. } => 0,
        }
    }
}

/// The occlusion parabolas `(a, c², w)`, the light ones `(a, c²)`, the squared distances to the
/// previous poses, and the fixed `ln` of the visibility factor.
type Geometry = (Vec<(f64, f64, f64)>, Vec<(f64, f64)>, Vec<f64>, f64);

/// The geometry of `m`'s factors (every family, whatever the scene's switches say).
fn geometry(m: &LogMeasurement) -> Geometry {
    let scene = &m.scene;
    let k = m.target;
    let t = scene.targets[k].position;
    let q = m.view.position;
    let ac2 = |v: &crate::scene::Vec3, u: &crate::scene::Vec3| {
        let d = q - v;
        let a = d.dot(u);
        (a, (d.norm_squared() - a * a).max(0.0))
    };
    let occlusion = scene
        .occluders
        .iter()
        .enumerate()
        .map(|(j, o)| {
            let (v, u) = factors::occlusion_axis(&t, &o.position);
            let (a, c2) = ac2(&v, &u);
            (a, c2, scene.occlusion_width(k, j))
        })
        .collect();
    let light = scene
        .lights
        .iter()
        .map(|l| {
            let (v, u) = factors::light_axis(&t, l);
            ac2(&v, &u)
        })
        .collect();
    let redundancy = scene.previous_poses.iter().map(|p| (q - p.position).norm_squared()).collect();
    let fixed_log = crate::model::visibility::visibility_factor(scene, k, &q).ln();
    (occlusion, light, redundancy, fixed_log)
}

/// Reduces a log's measurements of `task` for `objective` (measurements without what the
/// objective needs are left out; [`Objective::SemanticNext`] scores a measurement by the next one
/// of its target in its run, in log order).
pub fn reduce(log: &MeasurementLog, task: Task, objective: Objective) -> Result<Vec<Reduced>> {
    let (sources, mine): (Vec<usize>, Vec<&LogMeasurement>) =
        log.measurements.iter().enumerate().filter(|(_, m)| m.task == task).unzip();
    let mut next_label: Vec<Option<usize>> = vec![None; mine.len()];
    if objective == Objective::SemanticNext {
        let mut last: std::collections::HashMap<(&str, usize), usize> = std::collections::HashMap::new();
        for (i, m) in mine.iter().enumerate().rev() {
            if let Some(&j) = last.get(&(m.run.as_str(), m.target))
                && let Observation::Confidences(z) = &mine[j].z
            {
                next_label[i] = Some(argmax(z));
            }
            last.insert((m.run.as_str(), m.target), i);
        }
    }
    let mut seen: std::collections::HashSet<(&str, usize)> = std::collections::HashSet::new();
    let mut out = Vec::with_capacity(mine.len());
    for (i, m) in mine.iter().enumerate() {
        let dims = m.scene.dims;
        let sensor = &m.scene.sensor;
        let var = ekf::noise_variances(sensor);
        let data = match (objective, &m.estimate, &m.z, &m.truth) {
            (Objective::MetricErrors, _, Observation::RangeBearing { range, bearing, elevation }, Some(Truth::Position(x))) => {
                let h = ekf::measure(&m.view, x, dims);
                let e = [range - h.range, wrap_angle(bearing - h.azimuth), wrap_angle(elevation - h.elevation)];
                let u = (0..dims).map(|j| e[j] * e[j] / var[j]).sum();
                Data::Errors { u, log_det_r: (0..dims).map(|j| var[j].ln()).sum(), dims }
            }
            (
                Objective::MetricInnovations,
                Estimate::Metric { position, covariance },
                Observation::RangeBearing { range, bearing, elevation },
                _,
            ) => {
                let Some(h) = ekf::jacobian(&m.view, position, dims) else { continue };
                let p = ekf::measure(&m.view, position, dims);
                let nu = [range - p.range, wrap_angle(bearing - p.azimuth), wrap_angle(elevation - p.elevation)];
                let mut hph = h * covariance * h.transpose();
                let mut nu = nu;
                for j in dims..3 {
                    nu[j] = 0.0;
                    hph[(j, j)] = 1.0;
                }
                Data::Innovation { nu, hph, var, dims }
            }
            (
                Objective::MetricFilter,
                Estimate::Metric { position, covariance },
                Observation::RangeBearing { range, bearing, elevation },
                Some(Truth::Position(x)),
            ) => {
                let first = seen.insert((m.run.as_str(), m.target));
                let prior = if first { Some(Box::new(ekf::Ekf::new(dims, *position, *covariance)?)) } else { None };
                let z = ekf::RangeBearing { range: *range, azimuth: *bearing, elevation: *elevation };
                Data::Replay { prior, view: m.view, z, truth: *x, sensor: *sensor }
            }
            (
                Objective::SemanticTruth,
                Estimate::Semantic { class_probs },
                Observation::Confidences(z),
                Some(Truth::Class(c)),
            ) => Data::Classes {
                log_x: class_probs.iter().map(|x| x.ln()).collect(),
                log_z: z.iter().map(|x| x.ln()).collect(),
                label: *c,
            },
            (Objective::SemanticNext, Estimate::Semantic { class_probs }, Observation::Confidences(z), _) => {
                let Some(label) = next_label[i] else { continue };
                Data::Classes {
                    log_x: class_probs.iter().map(|x| x.ln()).collect(),
                    log_z: z.iter().map(|x| x.ln()).collect(),
                    label,
                }
            }
            _ => continue,
        };
        if let Data::Classes { log_x, .. } = &data
            && log_x.iter().all(|v| *v == f64::NEG_INFINITY)
        {
            continue;
        }
        let (occlusion, light, redundancy, fixed_log) = geometry(m);
        out.push(Reduced {
            occlusion,
            light,
            redundancy,
            fixed_log,
            profile: m.scene.factors.profile,
            data,
            group: (m.run.clone(), m.target),
            source: sources[i],
        });
    }
    if objective == Objective::MetricFilter {
        // Each sequence together, in log order within it (the sort is stable).
        out.sort_by(|a, b| a.group.cmp(&b.group));
    }
    if out.is_empty() {
        return Err(PermapError::InvalidRequest(format!(
            "the log has no {task} measurement that the objective \"{}\" can use",
            objective.describe()
        )));
    }
    Ok(out)
}

fn argmax(z: &[f64]) -> usize {
    z.iter().enumerate().fold((0, f64::NEG_INFINITY), |(bi, bv), (i, &v)| if v > bv { (i, v) } else { (bi, bv) }).0
}

/// The summed log-likelihood of `data` at `theta` and power `p`.
pub fn log_likelihood(data: &[Reduced], theta: &[f64; 5], p: u32) -> f64 {
    if matches!(data.first().map(|r| &r.data), Some(Data::Replay { .. })) {
        return replay(data, theta, p).0;
    }
    data.iter().map(|r| r.log_likelihood(p as f64 * r.log_psi(theta))).sum()
}

/// The summed log-likelihood of `data` given each measurement's `ln Ψ^p` (`log_psi_p[i]` of
/// `data[i]`), however it was computed.
pub fn log_likelihood_given(data: &[Reduced], log_psi_p: &[f64]) -> f64 {
    assert_eq!(data.len(), log_psi_p.len(), "one ln Ψ^p a measurement");
    if matches!(data.first().map(|r| &r.data), Some(Data::Replay { .. })) {
        return replay_with(data, |i, _| log_psi_p[i]).0;
    }
    data.iter().zip(log_psi_p).map(|(r, &l)| r.log_likelihood(l)).sum()
}

/// Replays the filter of every sequence of `data` (grouped, each starting with its prior): the
/// log-likelihood of the truth under the posteriors, and their average NEES.
fn replay(data: &[Reduced], theta: &[f64; 5], p: u32) -> (f64, f64) {
    replay_with(data, |_, r| p as f64 * r.log_psi(theta))
}

/// [`replay`] with `ln Ψ^p` of measurement `i` given by `log_psi_p(i, &data[i])`.
fn replay_with(data: &[Reduced], log_psi_p: impl Fn(usize, &Reduced) -> f64) -> (f64, f64) {
    const LN_2PI: f64 = 1.837_877_066_409_345_3;
    let (mut ll, mut nees, mut n) = (0.0, 0.0, 0usize);
    let mut filter: Option<ekf::Ekf> = None;
    for (i, r) in data.iter().enumerate() {
        let Data::Replay { prior, view, z, truth, sensor } = &r.data else { continue };
        if let Some(prior) = prior {
            filter = Some((**prior).clone());
        }
        let Some(f) = filter.as_mut() else { continue };
        let psi = log_psi_p(i, r).exp();
        if f.update(view, z, sensor, psi).is_err() {
            continue;
        }
        let d = f.dims;
        let e = f.mean - truth;
        let c = &f.covariance;
        let (q, log_det) = if d == 2 {
            let det = c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(1, 0)];
            ((c[(1, 1)] * e.x * e.x - 2.0 * c[(0, 1)] * e.x * e.y + c[(0, 0)] * e.y * e.y) / det, det.ln())
        } else {
            match c.cholesky() {
                Some(ch) => (e.dot(&ch.solve(&e)), 2.0 * ch.l().diagonal().iter().map(|x| x.ln()).sum::<f64>()),
                None => continue,
            }
        };
        ll += -0.5 * (d as f64 * LN_2PI + log_det + q);
        nees += q;
        n += 1;
    }
    (ll, if n > 0 { nees / n as f64 } else { f64::NAN })
}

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
    /// The fit's `ln Ψ` checked through an Evaluator ([`super::evaluate::check_with_evaluator`]),
    /// when it was.
    pub evaluator: Option<super::evaluate::EvaluatorCheck>,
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

fn to_unit(x: f64, (lo, hi): (f64, f64)) -> f64 {
    let t = ((x - lo) / (hi - lo)).clamp(1e-9, 1.0 - 1e-9);
    (t / (1.0 - t)).ln()
}

fn from_unit(y: f64, (lo, hi): (f64, f64)) -> f64 {
    lo + (hi - lo) / (1.0 + (-y).exp())
}

/// The negative log-likelihood over the free parameters (in the unbounded space), the others fixed.
struct Cost<'a> {
    data: &'a [Reduced],
    p: u32,
    base: [f64; 5],
    free: Vec<usize>,
}

impl Cost<'_> {
    fn theta(&self, y: &[f64]) -> [f64; 5] {
        let mut t = self.base;
        for (&i, &v) in self.free.iter().zip(y) {
            t[i] = from_unit(v, BOUNDS[i]);
        }
        t
    }
}

impl CostFunction for Cost<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, y: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        let l = log_likelihood(self.data, &self.theta(y), self.p);
        Ok(if l.is_finite() { -l } else { f64::MAX / 4.0 })
    }
}

/// Maximises the likelihood over the `free` parameters from `start`; returns θ and the maximum.
/// Where light.width is searched exactly ([`exact_width`]), by coordinate ascent: Nelder–Mead over
/// the other free parameters, then the best width for them, until a round no longer improves.
fn maximise(data: &[Reduced], p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    if !(free.contains(&LIGHT_WIDTH) && exact_width(data)) {
        return nelder_mead(data, p, start, free, iters);
    }
    let others: Vec<usize> = free.iter().copied().filter(|&i| i != LIGHT_WIDTH).collect();
    let mut theta = start;
    theta[LIGHT_WIDTH] = best_light_width(data, &theta, p).0;
    let mut best = f64::NEG_INFINITY;
    for _ in 0..8 {
        let (mut t, l) = nelder_mead(data, p, theta, &others, iters)?;
        let (w, lw) = best_light_width(data, &t, p);
        let l = if lw >= l {
            t[LIGHT_WIDTH] = w;
            lw
        } else {
            l
        };
        let improved = l > best + 1e-6;
        if l > best {
            (theta, best) = (t, l);
        }
        if !improved {
            break;
        }
    }
    Ok((theta, best))
}

/// The index of light.width in θ.
const LIGHT_WIDTH: usize = 2;

/// Whether light.width is searched exactly ([`best_light_width`]) rather than by Nelder–Mead: with
/// the paper's profile the factor inside a parabola does not depend on `w`, which only moves
/// measurements in and out, so the likelihood is a step function of `w` (flat between steps, which
/// Nelder–Mead cannot climb). Each measurement's term must be its own (not a replayed filter's).
fn exact_width(data: &[Reduced]) -> bool {
    !data.is_empty() && data.iter().all(|r| r.profile == Profile::Paper && !matches!(r.data, Data::Replay { .. }))
}

/// The light.width that maximises the likelihood with the rest of `theta` fixed (paper profile), and
/// that maximum: the likelihood steps where `w = √(c²/a)` of some light parabola, so a scan over
/// those steps in order, adding one measurement's factor at a time, finds the best; its middle is
/// returned (the lowest such step on ties).
fn best_light_width(data: &[Reduced], theta: &[f64; 5], p: u32) -> (f64, f64) {
    let (lo, hi) = BOUNDS[LIGHT_WIDTH];
    let pw = p as f64;
    // Each measurement's ln Ψ with only the parabolas inside at the lower bound, and the steps
    // `(w, measurement, ln f)` where one more comes inside (c²/w² < a  <=>  w > √(c²/a)).
    let mut no_light = *theta;
    no_light[1] = 0.0;
    let mut current = Vec::with_capacity(data.len());
    let mut steps: Vec<(f64, usize, f64)> = Vec::new();
    for (i, r) in data.iter().enumerate() {
        let mut l = r.log_psi(&no_light);
        for &(a, c2) in r.light.iter().filter(|(a, _)| *a > 0.0) {
            let term = (theta[1] * (-c2 / a).exp()).ln_1p();
            let at = (c2 / a).sqrt();
            if at < lo {
                l += term;
            } else if at < hi {
                steps.push((at, i, term));
            }
        }
        current.push(l);
    }
    steps.sort_by(|x, y| x.0.total_cmp(&y.0));
    // The total as (terms that are not finite, the sum of the finite ones): fewer non-finite first.
    let mut terms: Vec<f64> = data.iter().zip(&current).map(|(r, &l)| r.log_likelihood(pw * l)).collect();
    let mut bad = terms.iter().filter(|t| !t.is_finite()).count();
    let mut sum: f64 = terms.iter().filter(|t| t.is_finite()).sum();
    let mut best = (bad, sum, lo, steps.first().map_or(hi, |s| s.0));
    let mut k = 0;
    while k < steps.len() {
        let w = steps[k].0;
        while k < steps.len() && steps[k].0 == w {
            let (_, i, term) = steps[k];
            current[i] += term;
            let new = data[i].log_likelihood(pw * current[i]);
            for (t, sign) in [(terms[i], -1.0), (new, 1.0)] {
                if t.is_finite() {
                    sum += sign * t;
                } else if sign < 0.0 {
                    bad -= 1;
                } else {
                    bad += 1;
                }
            }
            terms[i] = new;
            k += 1;
        }
        if bad < best.0 || bad == best.0 && sum > best.1 {
            best = (bad, sum, w, steps.get(k).map_or(hi, |s| s.0));
        }
    }
    let mut t = *theta;
    t[LIGHT_WIDTH] = 0.5 * (best.2 + best.3);
    (t[LIGHT_WIDTH], log_likelihood(data, &t, p))
}

/// Nelder–Mead over the `free` parameters from `start`, restarted while it improves.
fn nelder_mead(data: &[Reduced], p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    let cost = Cost { data, p, base: start, free: free.to_vec() };
    if free.is_empty() {
        return Ok((start, log_likelihood(data, &start, p)));
    }
    let mut y: Vec<f64> = free.iter().map(|&i| to_unit(start[i], BOUNDS[i])).collect();
    let mut best = f64::INFINITY;
    // Restarted until a restart no longer improves: Nelder–Mead can stall on a ridge.
    for _ in 0..4 {
        let mut simplex = vec![y.clone()];
        for j in 0..y.len() {
            let mut v = y.clone();
            v[j] += 0.7;
            simplex.push(v);
        }
        let solver =
            NelderMead::new(simplex).with_sd_tolerance(1e-7).map_err(|e| PermapError::Numerical(format!("calibration: {e}")))?;
        let res = Executor::new(Cost { data, p, base: start, free: free.to_vec() }, solver)
            .configure(|s| s.max_iters(iters))
            .run()
            .map_err(|e| PermapError::Numerical(format!("calibration: {e}")))?;
        let c = res.state().get_best_cost();
        let improved = c < best - 1e-6;
        if c < best {
            best = c;
            y = res.state().get_best_param().cloned().unwrap_or(y);
        }
        if !improved {
            break;
        }
    }
    Ok((cost.theta(&y), -best))
}

/// The paper's values of θ (the fit's start and its "before").
pub fn paper_theta() -> [f64; 5] {
    theta_of(&FactorConfig::default())
}

/// θ as `factors` holds it.
pub fn theta_of(f: &FactorConfig) -> [f64; 5] {
    [f.occlusion.delta, f.light.delta, f.light.width, f.redundancy.delta, f.redundancy.sigma]
}

/// The factor block with θ, power `p` and every family on (the occlusion width and the visibility
/// factor as in `like`).
pub fn factors_with(like: &FactorConfig, theta: &[f64; 5], p: u32) -> FactorConfig {
    let mut f = like.with_families(true, true, true);
    f.occlusion.delta = theta[0];
    f.light.delta = theta[1];
    f.light.width = theta[2];
    f.redundancy.delta = theta[3];
    f.redundancy.sigma = theta[4];
    f.psi_power = p;
    f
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
    let start = paper_theta();
    let all: Vec<usize> = (0..5).collect();
    let mut by_power = [f64::NEG_INFINITY; 2];
    let mut best: Option<([f64; 5], f64, u32)> = None;
    for p in 1..=2u32 {
        if !options.powers[p as usize - 1] {
            continue;
        }
        let (theta, l) = maximise(&train, p, start, &all, 3000)?;
        by_power[p as usize - 1] = l;
        if best.as_ref().is_none_or(|b| l > b.1) {
            best = Some((theta, l, p));
        }
    }
    let (theta, l_max, p) = best.ok_or_else(|| PermapError::InvalidRequest("no power of Ψ to try".into()))?;
    let threshold = 0.5 * chi2_quantile(1.0, options.level);
    let parameters: Vec<Fitted> = if options.intervals {
        (0..5).into_par_iter().map(|i| profile_interval(&train, p, &theta, l_max, i, threshold)).collect::<Result<Vec<_>>>()?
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

/// The profile log-likelihood of parameter `i` at `x`: the others re-maximised from `start`.
pub fn profile_at(data: &[Reduced], p: u32, start: &[f64; 5], i: usize, x: f64) -> Result<f64> {
    let others: Vec<usize> = (0..5).filter(|&j| j != i).collect();
    let mut s = *start;
    s[i] = x;
    maximise(data, p, s, &others, 600).map(|(_, l)| l)
}

/// The profile-likelihood interval of parameter `i`: the outermost values on each side whose
/// profile is within `threshold` of the maximum. The profile of a discontinuous factor (the paper's
/// parabola edge) need not fall monotonically, so each side is scanned on a grid out to the bound
/// (denser near the estimate) before bisecting past the outermost point inside; each point's
/// others are re-maximised from the neighbour's optimum and from the estimate, keeping the better.
fn profile_interval(data: &[Reduced], p: u32, theta: &[f64; 5], l_max: f64, i: usize, threshold: f64) -> Result<Fitted> {
    const GRID: usize = 12;
    let others: Vec<usize> = (0..5).filter(|&j| j != i).collect();
    let profile = |x: f64, warm: &[f64; 5]| -> Result<([f64; 5], f64)> {
        let (mut a, mut b) = (*warm, *theta);
        a[i] = x;
        b[i] = x;
        let ra = maximise(data, p, a, &others, 400)?;
        let rb = maximise(data, p, b, &others, 400)?;
        Ok(if ra.1 >= rb.1 { ra } else { rb })
    };
    let mut ends = [(0.0, false); 2];
    for (side, end) in ends.iter_mut().enumerate() {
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
        *end = match outside {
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
        };
    }
    Ok(Fitted { name: PARAMETERS[i], value: theta[i], interval: (ends[0].0, ends[1].0), at_bound: (ends[0].1, ends[1].1) })
}

impl Fit {
    /// The scene's `factors` block (SCENE.md) with the fitted values.
    pub fn factors_json(&self) -> serde_json::Value {
        factors_block(&self.factors)
    }

    /// The whole output: `task`, the `factors` block, and `fit` (values, intervals, likelihoods,
    /// held-out consistency).
    pub fn to_json(&self) -> serde_json::Value {
        let params: serde_json::Map<String, serde_json::Value> = self
            .parameters
            .iter()
            .map(|f| {
                (
                    f.name.to_string(),
                    serde_json::json!({ "value": f.value, "interval": [f.interval.0, f.interval.1], "interval_at_bound": [f.at_bound.0, f.at_bound.1] }),
                )
            })
            .collect();
        let mut fit = serde_json::json!({
            "objective": self.objective.describe(),
            "level": self.level,
            "parameters": params,
            "psi_power": self.factors.psi_power,
            "log_likelihood_by_psi_power": { "1": finite_or_null(self.log_likelihood_by_power[0]), "2": finite_or_null(self.log_likelihood_by_power[1]) },
            "measurements": { "train": self.train, "held_out": self.held_out },
            "log_likelihood": { "before": self.log_likelihood.0, "after": self.log_likelihood.1 },
            "held_out": { "log_likelihood_before": self.held_out_log_likelihood.0, "log_likelihood_after": self.held_out_log_likelihood.1 },
        });
        if let Some((b, a, (lo, hi))) = self.held_out_nis {
            fit["held_out"]["average_nis_before"] = b.into();
            fit["held_out"]["average_nis_after"] = a.into();
            fit["held_out"]["average_nis_interval"] = serde_json::json!([lo, hi]);
        }
        if let Some(check) = &self.evaluator {
            fit["evaluator"] = serde_json::to_value(check).expect("plain numbers and strings");
        }
        serde_json::json!({ "task": self.task.name(), "factors": self.factors_json(), "fit": fit })
    }
}

fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() { x.into() } else { serde_json::Value::Null }
}

/// A factor block in the scene's format (SCENE.md), every field written.
pub fn factors_block(f: &FactorConfig) -> serde_json::Value {
    let mut v = serde_json::json!({
        "occlusion": { "enabled": f.occlusion.enabled, "delta": f.occlusion.delta, "width": f.occlusion.width },
        "light": { "enabled": f.light.enabled, "delta": f.light.delta, "width": f.light.width },
        "redundancy": { "enabled": f.redundancy.enabled, "delta": f.redundancy.delta, "sigma": f.redundancy.sigma },
        "profile": match f.profile { Profile::Paper => "paper", Profile::Smooth => "smooth" },
        "psi_power": f.psi_power,
    });
    if f.visibility.enabled {
        v["visibility"] = serde_json::json!({ "enabled": true, "delta": f.visibility.delta, "rays": f.visibility.rays });
    }
    v
}

/// The factor block of a `permap calibrate` output (its `factors` member) or of a scene file,
/// checked as a scene checks it: `source_name` names the file in errors.
pub fn parse_factors(text: &str, source_name: &str) -> Result<(Option<Task>, FactorConfig)> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| PermapError::scene(source_name, "(file)", format!("is not JSON: {e}")))?;
    let Some(block) = v.get("factors") else {
        return Err(PermapError::scene(
            source_name,
            "factors",
            "is missing; expected a permap calibrate output or a scene with a factors block",
        ));
    };
    let task = match v.get("task").and_then(|t| t.as_str()) {
        Some(t) => Some(
            t.parse::<Task>()
                .map_err(|_| PermapError::scene(source_name, "task", format!("is {t:?}; expected \"metric\" or \"semantic\"")))?,
        ),
        None => None,
    };
    // The block is checked by the scene reader, in a scene of one target.
    let scene = serde_json::json!({ "dims": 2, "targets": [{ "position": [0.0, 0.0], "radius": 0.25 }], "factors": block });
    let scene = crate::scene::Scene::from_json_str(&scene.to_string(), source_name)?;
    Ok((task, scene.factors))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::ExperimentConfig;
    use crate::vocab::BackendChoice;

    #[test]
    fn the_width_scan_finds_the_best_width_on_a_fine_grid() {
        // At several θ and both powers, no width of a fine grid (nor the bounds) beats the scan's,
        // and the scan's maximum is the likelihood at the width it returns.
        let config = ExperimentConfig { steps: 20, plots: false, backend: BackendChoice::Cpu, ..ExperimentConfig::default() };
        let log = crate::sim::training_log(&config, Task::Metric, 2, 5).unwrap();
        let data = reduce(&log, Task::Metric, Objective::MetricErrors).unwrap();
        assert!(exact_width(&data));
        let (lo, hi) = BOUNDS[LIGHT_WIDTH];
        for (theta, p) in [(paper_theta(), 1), ([6.0, 4.0, 2.0, 2.0, 0.3], 2), ([1.0, 9.0, 0.5, 0.0, 1.0], 1)] {
            let (w, l) = best_light_width(&data, &theta, p);
            assert!((lo..=hi).contains(&w));
            let mut t = theta;
            t[LIGHT_WIDTH] = w;
            assert!((log_likelihood(&data, &t, p) - l).abs() < 1e-9);
            for k in 0..=2000 {
                t[LIGHT_WIDTH] = lo + (hi - lo) * (k as f64 / 2000.0).powi(2);
                let other = log_likelihood(&data, &t, p);
                assert!(other <= l + 1e-9, "θ {theta:?}: w = {} gives {other} > {l} at the scan's w = {w}", t[LIGHT_WIDTH]);
            }
        }
    }
}
