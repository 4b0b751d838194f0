//! The likelihood of a measurement log under θ and the power `p` (MODEL.md "Calibrated factors").
//!
//! Each measurement's scene is reduced once to the geometry the factors read (the parabolas'
//! `(a, c²)`, the squared distances to the previous poses); `ln Ψ(θ)` is then a few `exp`/`ln` per
//! measurement, which the thousands of evaluations of a fit and its profiles need. The occlusion
//! width keeps the scene's rule (`2·(r_t + r_o)` or its `width`), and the visibility factor its
//! scene parameters: neither is fitted.

use nalgebra::Matrix3;

use super::log::{Estimate, LogMeasurement, MeasurementLog, Observation, Truth};
use super::objective::Objective;
use super::terms::{Score, Terms, TermsOf};
use crate::error::{PermapError, Result};
use crate::geometry::wrap_angle;
use crate::model::ekf;
use crate::model::factors;
use crate::scene::Profile;
use crate::vocab::Task;
/// One measurement reduced to what `ln Ψ(θ)` and the objective need.
#[derive(Clone, Debug)]
pub struct Reduced {
    /// `(a, c², w)` of every occlusion parabola (width fixed by the scene).
    pub(crate) occlusion: Vec<(f64, f64, f64)>,
    /// `(a, c²)` of every light parabola.
    pub(crate) light: Vec<(f64, f64)>,
    /// `|q − p|²` to every previous pose.
    pub(crate) redundancy: Vec<f64>,
    /// `ln` of the factors that are not fitted (visibility).
    pub(crate) fixed_log: f64,
    pub(crate) profile: Profile,
    pub(crate) data: Data,
    /// The hold-out group: `(run, target)`.
    pub(crate) group: (String, usize),
    /// The measurement's index in the log's `measurements`.
    pub(crate) source: usize,
}

#[derive(Clone, Debug)]
pub(crate) enum Data {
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
    pub(super) fn log_likelihood(&self, log_psi_p: f64) -> f64 {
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
    pub(super) fn nis(&self, log_psi_p: f64) -> Option<f64> {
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

    pub(super) fn dims(&self) -> usize {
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
pub(crate) fn replay(data: &[Reduced], theta: &[f64; 5], p: u32) -> (f64, f64) {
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

/// The measurements laid out for the optimiser, or `None` where a replayed filter scores them by
/// sequence.
pub(crate) fn terms(data: &[Reduced]) -> Option<Terms> {
    const LN_2PI: f64 = 1.837_877_066_409_345_3;
    let scores = data
        .iter()
        .map(|r| match &r.data {
            Data::Errors { u, log_det_r, dims } => {
                let d = *dims as f64;
                Some(Score::Errors { u: *u, dims: d, constant: -0.5 * (d * LN_2PI + log_det_r) })
            }
            Data::Innovation { nu, hph, var, dims } => {
                Some(Score::Innovation { nu: nalgebra::Vector3::new(nu[0], nu[1], nu[2]), hph: *hph, var: *var, dims: *dims })
            }
            Data::Classes { log_x, log_z, label } => {
                Some(Score::Classes { log_x: log_x.clone().into(), log_z: log_z.clone().into(), label: *label })
            }
            Data::Replay { .. } => None,
        })
        .collect::<Option<Vec<Score>>>()?;
    Some(Terms::new(data.iter().zip(scores).map(|(r, score)| TermsOf {
        occlusion: &r.occlusion,
        light: &r.light,
        redundancy: &r.redundancy,
        fixed_log: r.fixed_log,
        smooth: r.profile == Profile::Smooth,
        score,
    })))
}
