//! The simulator's ground truth of measurement, kept apart from the planner's Ψ model.
//!
//! The paper ("Simulated Experiments") characterises a real detector: each partial occlusion adds
//! noise in proportion to how much of the target is hidden, back-lighting adds a fixed increment,
//! more noise makes a missed detection more likely, and a fully hidden target is never seen. Here
//! that is made concrete by geometry, with every parameter fixed up front in [`TruthModel`]:
//!
//! * **Occlusion** is found from the robot's position: the target disc spans the bearings
//!   `φ_t ± asin(r_t/d_t)`; an occluder whose centre is nearer than the target's hides the part of
//!   that interval covered by its own bearing interval. Its *hidden fraction* `h_j ∈ [0, 1]` is the
//!   covered length over the target's. The union over occluders decides *fully hidden* (never
//!   detected). A robot inside an occluder sees nothing through it. In a floor plan the walls and
//!   furniture blocks are occluders in the same way, with their exact rectangles: a block hides the
//!   target's bearings inside its own angular span when it is the nearer of the two along them.
//! * **Back-lighting**: a target is back-lit by a light when the robot is in the cone behind the
//!   target as the light sees it (the target between the robot and the light): the angle between
//!   `q − t` and `t − L` is at most `backlight_half_angle`.
//! * **Noise scale** `γ = min(γ_max, 1 + occlusion_gain·Σ_j h_j + light_increment·n_backlit)`, so
//!   `γ ∈ [1, 6]` as in the paper. Metric: `z = h(x) + N(0, diag(σ_d², σ_b²)·γ²)` (the standard
//!   deviations scale by γ). A detection is missed with probability
//!   `miss_max·(γ − 1)/(γ_max − 1)`.
//! * **Semantic**: the mean confidence of the true class decays linearly with distance from
//!   `confidence_near` to `confidence_far` at the sensor's range, the rest shared evenly; from the
//!   target's confusing sector of view directions the true and the confusing class swap roles. Each
//!   class then gets uniform noise `U(0, s)`, `s = (noise_near + (noise_far − noise_near)·d/range)·γ`,
//!   and the vector is renormalised. With probability `outlier_base + outlier_per_gamma·(γ − 1)`
//!   the detection is an outlier: `U(0.7, 0.95)` on the confusing class, the rest shared.
//!
//! Every measurement draws its random numbers from its own stream in a fixed order, whether it
//! uses them or not, so that the same situation draws the same noise for every method.

use std::f64::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::geometry::Rect;
use crate::scene::{SensorConfig, Vec3, Viewpoint};
use crate::sim::world::World;

/// The parameters of the ground truth (see the module docs for the formulas).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TruthModel {
    /// Range noise in standard conditions, metres (paper: 0.3).
    pub sigma_range: f64,
    /// Bearing noise in standard conditions, radians (paper: 0.1).
    pub sigma_bearing: f64,
    /// Increment of γ per unit of hidden fraction, per occluder.
    pub occlusion_gain: f64,
    /// Increment of γ per back-lighting light.
    pub light_increment: f64,
    /// Half-angle of the back-lit cone behind a target, radians.
    pub backlight_half_angle: f64,
    /// The largest noise scale (paper: 6).
    pub gamma_max: f64,
    /// Probability of a missed detection at `γ = γ_max`.
    pub miss_max: f64,
    /// Mean true-class confidence at distance 0 (semantic).
    pub confidence_near: f64,
    /// Mean true-class confidence at the sensor's range.
    pub confidence_far: f64,
    /// Confidence noise scale at distance 0 (per class, before γ).
    pub noise_near: f64,
    /// Confidence noise scale at the sensor's range.
    pub noise_far: f64,
    /// Outlier probability at `γ = 1`.
    pub outlier_base: f64,
    /// Added outlier probability per unit of `γ − 1`.
    pub outlier_per_gamma: f64,
}

impl Default for TruthModel {
    fn default() -> Self {
        TruthModel {
            sigma_range: 0.3,
            sigma_bearing: 0.1,
            occlusion_gain: 2.0,
            light_increment: 2.0,
            backlight_half_angle: 30f64.to_radians(),
            gamma_max: 6.0,
            miss_max: 0.5,
            confidence_near: 0.9,
            confidence_far: 0.4,
            noise_near: 0.05,
            noise_far: 0.25,
            outlier_base: 0.02,
            outlier_per_gamma: 0.12,
        }
    }
}

/// A simulated range-bearing measurement (bearing relative to the heading, wrapped).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeBearingTruth {
    pub range: f64,
    pub bearing: f64,
}

/// What affected one measurement attempt of a target in range and field of view.
#[derive(Clone, Debug, PartialEq)]
pub struct Conditions {
    /// The hidden fraction `h_j` of each occluder that hides part of the target (only those > 0).
    pub occlusion_fractions: Vec<f64>,
    /// The fraction hidden by all occluders together (union of the hidden bearings).
    pub hidden_fraction: f64,
    /// How many lights back-light the target.
    pub backlit: usize,
    /// The noise scale γ.
    pub gamma: f64,
}

impl Conditions {
    /// Whether an occluder hides some of the target (a measurement "hit" by occlusion).
    pub fn occluded(&self) -> bool {
        self.hidden_fraction > 0.0
    }

    /// Whether a light back-lights the target (a measurement "hit" by light).
    pub fn lit(&self) -> bool {
        self.backlit > 0
    }

    /// Whether the target is hidden entirely.
    pub fn fully_hidden(&self) -> bool {
        self.hidden_fraction >= 1.0 - 1e-12
    }
}

/// The outcome of trying to measure one target.
#[derive(Clone, Debug, PartialEq)]
pub enum Detection<T> {
    /// Out of range or field of view: not measured, nothing affected.
    OutOfView,
    /// In view but fully hidden: never detected.
    Hidden(Conditions),
    /// In view but missed (the noise made the detector miss it).
    Missed(Conditions),
    /// A measurement.
    Detected(T, Conditions),
}

impl<T> Detection<T> {
    /// The conditions of an attempt in view.
    pub fn conditions(&self) -> Option<&Conditions> {
        match self {
            Detection::OutOfView => None,
            Detection::Hidden(c) | Detection::Missed(c) | Detection::Detected(_, c) => Some(c),
        }
    }

    /// The measurement, if one was made.
    pub fn measurement(&self) -> Option<&T> {
        match self {
            Detection::Detected(z, _) => Some(z),
            _ => None,
        }
    }
}

/// Wraps an angle to `(-π, π]` for the ground truth. `geometry::wrap_angle` has the same
/// contract but rounds differently in the last bit; the simulator keeps this one so that its
/// measurements, and the paper's reproduced numbers, stay as they were.
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// Whether the target centre is between the sensor's minimum range and its range, and inside its
/// horizontal field of view (2D): a target closer than the minimum range is not measured.
pub fn in_view(sensor: &SensorConfig, view: &Viewpoint, target: &Vec3) -> bool {
    let d = target - view.position;
    let r = d.norm();
    r > 1e-9
        && r >= sensor.min_range
        && r <= sensor.range
        && wrap_angle(d.y.atan2(d.x) - view.yaw).abs() <= sensor.fov_deg.to_radians() / 2.0
}

/// The hidden fraction of target `k` seen from `q`, per occluder (`(j, h_j)` with `h_j > 0`), and
/// the fraction hidden by their union.
pub fn occlusion_fractions(world: &World, k: usize, q: &Vec3) -> (Vec<(usize, f64)>, f64) {
    let t = &world.targets[k];
    let dt = t.position - q;
    let dist = dt.norm();
    if dist <= t.radius {
        return (Vec::new(), 0.0);
    }
    let half = (t.radius / dist).asin();
    let centre = dt.y.atan2(dt.x);
    let mut per = Vec::new();
    let mut intervals: Vec<(f64, f64)> = Vec::new();
    for (j, o) in world.occluders.iter().enumerate() {
        let d_o = o.position - q;
        let dist_o = d_o.norm();
        if dist_o <= o.radius {
            // Inside the occluder: it hides everything.
            per.push((j, 1.0));
            intervals.push((-half, half));
            continue;
        }
        if dist_o >= dist {
            continue; // behind the target
        }
        let half_o = (o.radius / dist_o).asin();
        let rel = wrap_angle(d_o.y.atan2(d_o.x) - centre);
        let lo = (rel - half_o).max(-half);
        let hi = (rel + half_o).min(half);
        if hi > lo {
            per.push((j, ((hi - lo) / (2.0 * half)).min(1.0)));
            intervals.push((lo, hi));
        }
    }
    if let Some(plan) = &world.plan {
        for (i, rect) in plan.obstacles().enumerate() {
            if let Some((lo, hi)) = hidden_by_rect(rect, q, &t.position, t.radius, centre, half) {
                per.push((world.occluders.len() + i, ((hi - lo) / (2.0 * half)).min(1.0)));
                intervals.push((lo, hi));
            }
        }
    }
    intervals.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut covered = 0.0;
    let mut current: Option<(f64, f64)> = None;
    for (lo, hi) in intervals {
        match current {
            Some((clo, chi)) if lo <= chi => current = Some((clo, chi.max(hi))),
            Some((clo, chi)) => {
                covered += chi - clo;
                current = Some((lo, hi));
            }
            None => current = Some((lo, hi)),
        }
    }
    if let Some((clo, chi)) = current {
        covered += chi - clo;
    }
    (per, (covered / (2.0 * half)).min(1.0))
}

/// The bearings (relative to `centre`, within `±half`) of the target disc `(t, radius)` that the
/// rectangle hides from `q`, if any: the overlap of the two bearing intervals when the rectangle is
/// the nearer of the two along it. Two disjoint convex shapes keep one order along every ray from a
/// point that sees both, so one ray through the overlap decides. From inside the rectangle, all.
fn hidden_by_rect(rect: &Rect, q: &Vec3, t: &Vec3, radius: f64, centre: f64, half: f64) -> Option<(f64, f64)> {
    if rect.contains(q) {
        return Some((-half, half));
    }
    // The rectangle's bearings around the direction to its centre (it spans less than π from outside).
    let c = rect.centre() - q;
    let base = c.y.atan2(c.x);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for corner in rect.corners() {
        let d = corner - q;
        let a = wrap_angle(d.y.atan2(d.x) - base);
        lo = lo.min(a);
        hi = hi.max(a);
    }
    let shift = wrap_angle(base - centre);
    // The target's interval is shorter than π and the rectangle's too: at most one of its 2π copies meets it.
    for m in [-1.0, 0.0, 1.0] {
        let (a, b) = ((shift + lo + 2.0 * PI * m).max(-half), (shift + hi + 2.0 * PI * m).min(half));
        if b > a {
            let bearing = centre + 0.5 * (a + b);
            let u = Vec3::new(bearing.cos(), bearing.sin(), 0.0);
            let to_target = ray_disc_entry(q, &u, t, radius)?;
            let to_rect = rect.entry(q, &u, f64::INFINITY)?;
            return (to_rect < to_target).then_some((a, b));
        }
    }
    None
}

/// The distance along the unit ray `q + s·u` to its first point in the disc `(c, r)`, if it meets it.
fn ray_disc_entry(q: &Vec3, u: &Vec3, c: &Vec3, r: f64) -> Option<f64> {
    let w = q - c;
    let b = u.dot(&w);
    let disc = b * b - (w.dot(&w) - r * r);
    (disc >= 0.0).then(|| (-b - disc.sqrt()).max(0.0))
}

/// How many lights back-light target `k` seen from `q`.
pub fn backlit_count(world: &World, model: &TruthModel, k: usize, q: &Vec3) -> usize {
    let t = world.targets[k].position;
    let to_robot = q - t;
    if to_robot.norm() < 1e-12 {
        return 0;
    }
    let cos_limit = model.backlight_half_angle.cos();
    world
        .lights
        .iter()
        .filter(|l| {
            let travel = t - *l;
            travel.norm() > 1e-12 && to_robot.dot(&travel) / (to_robot.norm() * travel.norm()) >= cos_limit
        })
        .count()
}

/// The conditions of a measurement attempt of target `k` from `q` (occlusions, lights, γ).
pub fn conditions(world: &World, model: &TruthModel, k: usize, q: &Vec3) -> Conditions {
    let (per, hidden) = occlusion_fractions(world, k, q);
    let backlit = backlit_count(world, model, k, q);
    let sum: f64 = per.iter().map(|(_, h)| h).sum();
    let gamma = (1.0 + model.occlusion_gain * sum + model.light_increment * backlit as f64).min(model.gamma_max);
    Conditions { occlusion_fractions: per.into_iter().map(|(_, h)| h).collect(), hidden_fraction: hidden, backlit, gamma }
}

impl TruthModel {
    /// The probability of a missed detection at noise scale `gamma`.
    pub fn miss_probability(&self, gamma: f64) -> f64 {
        (self.miss_max * (gamma - 1.0) / (self.gamma_max - 1.0)).clamp(0.0, 1.0)
    }

    /// The probability of a semantic outlier at noise scale `gamma`.
    pub fn outlier_probability(&self, gamma: f64) -> f64 {
        (self.outlier_base + self.outlier_per_gamma * (gamma - 1.0)).clamp(0.0, 1.0)
    }

    /// A range-bearing measurement of target `k` from `view`, drawn from `rng` (three numbers,
    /// always: the miss draw and two standard normals).
    pub fn measure_metric(
        &self,
        world: &World,
        sensor: &SensorConfig,
        view: &Viewpoint,
        k: usize,
        rng: &mut ChaCha8Rng,
    ) -> Detection<RangeBearingTruth> {
        let u_miss: f64 = rng.random();
        let n_range: f64 = StandardNormal.sample(rng);
        let n_bearing: f64 = StandardNormal.sample(rng);
        let t = world.targets[k].position;
        let cond = match self.gate(world, sensor, view, k, u_miss) {
            Ok(cond) => cond,
            Err(no_detection) => return no_detection,
        };
        let d = t - view.position;
        let z = RangeBearingTruth {
            range: d.norm() + cond.gamma * self.sigma_range * n_range,
            bearing: wrap_angle(d.y.atan2(d.x) - view.yaw + cond.gamma * self.sigma_bearing * n_bearing),
        };
        Detection::Detected(z, cond)
    }

    /// Whether target `k` can be detected from `view` at all: out of view, fully hidden and missed
    /// (`u_miss` against the miss probability) are the `Err`; otherwise the attempt's conditions.
    fn gate<T>(
        &self,
        world: &World,
        sensor: &SensorConfig,
        view: &Viewpoint,
        k: usize,
        u_miss: f64,
    ) -> Result<Conditions, Detection<T>> {
        if !in_view(sensor, view, &world.targets[k].position) {
            return Err(Detection::OutOfView);
        }
        let cond = conditions(world, self, k, &view.position);
        if cond.fully_hidden() {
            return Err(Detection::Hidden(cond));
        }
        if u_miss < self.miss_probability(cond.gamma) {
            return Err(Detection::Missed(cond));
        }
        Ok(cond)
    }

    /// The noiseless mean confidence vector of target `k` seen from `q` (distance decay and the
    /// confusing sector).
    pub fn mean_confidences(&self, world: &World, sensor: &SensorConfig, k: usize, q: &Vec3) -> Vec<f64> {
        let t = &world.targets[k];
        let n = world.classes;
        let d = (t.position - q).norm();
        let p = self.confidence_near + (self.confidence_far - self.confidence_near) * (d / sensor.range).min(1.0);
        let rest = (1.0 - p) / (n - 1) as f64;
        let to_robot = q - t.position;
        let confused = wrap_angle(to_robot.y.atan2(to_robot.x) - t.confusing_direction).abs() <= t.confusing_half_width;
        let top = if confused { t.confusing_class } else { t.class };
        (0..n).map(|c| if c == top { p } else { rest }).collect()
    }

    /// A confidence vector for target `k` from `view`, drawn from `rng` (always `4 + classes`
    /// numbers: miss, outlier, outlier confidence, one reserved, one noise per class).
    pub fn measure_semantic(
        &self,
        world: &World,
        sensor: &SensorConfig,
        view: &Viewpoint,
        k: usize,
        rng: &mut ChaCha8Rng,
    ) -> Detection<Vec<f64>> {
        let n = world.classes;
        let u_miss: f64 = rng.random();
        let u_outlier: f64 = rng.random();
        let outlier_conf: f64 = rng.random_range(0.7..0.95);
        let _reserved: f64 = rng.random();
        let noise: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
        let t = &world.targets[k];
        let cond = match self.gate(world, sensor, view, k, u_miss) {
            Ok(cond) => cond,
            Err(no_detection) => return no_detection,
        };
        let mut z = if u_outlier < self.outlier_probability(cond.gamma) {
            let rest = (1.0 - outlier_conf) / (n - 1) as f64;
            (0..n).map(|c| if c == t.confusing_class { outlier_conf } else { rest }).collect::<Vec<f64>>()
        } else {
            let d = (t.position - view.position).norm();
            let scale = (self.noise_near + (self.noise_far - self.noise_near) * (d / sensor.range).min(1.0)) * cond.gamma;
            self.mean_confidences(world, sensor, k, &view.position).iter().zip(&noise).map(|(m, u)| m + scale * u).collect()
        };
        for x in z.iter_mut() {
            *x = x.max(1e-3);
        }
        let sum: f64 = z.iter().sum();
        z.iter_mut().for_each(|x| *x /= sum);
        Detection::Detected(z, cond)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Bounds, Occluder};
    use crate::sim::world::TrueTarget;
    use rand::SeedableRng;

    fn line_world(occluder_y: f64, occluder_r: f64) -> World {
        World {
            bounds: Bounds { min: Vec3::zeros(), max: Vec3::new(10.0, 10.0, 0.0) },
            targets: vec![TrueTarget {
                position: Vec3::new(5.0, 0.0, 0.0),
                radius: 0.25,
                class: 0,
                confusing_class: 1,
                confusing_direction: PI / 2.0,
                confusing_half_width: PI / 8.0,
            }],
            occluders: vec![Occluder { position: Vec3::new(2.5, occluder_y, 0.0), radius: occluder_r }],
            lights: vec![],
            start: Viewpoint::planar(0.0, 0.0, 0.0),
            classes: 3,
            plan: None,
        }
    }

    #[test]
    fn wrap_is_in_range() {
        for a in [-10.0, -PI, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(((a - w) / (2.0 * PI)).fract().abs() < 1e-9 || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9);
        }
    }

    #[test]
    fn hidden_fraction_matches_the_geometry() {
        // An occluder centred on the line of sight and as wide in bearing as the target hides all.
        let w = line_world(0.0, 0.3);
        let (_, h) = occlusion_fractions(&w, 0, &Vec3::zeros());
        assert_eq!(h, 1.0);
        // Far off the line: nothing hidden.
        let w = line_world(2.0, 0.3);
        let (per, h) = occlusion_fractions(&w, 0, &Vec3::zeros());
        assert!(per.is_empty() && h == 0.0);
        // A tiny occluder on the axis hides its own bearing width over the target's.
        let w = line_world(0.0, 0.01);
        let (per, h) = occlusion_fractions(&w, 0, &Vec3::zeros());
        let expected = (0.01f64 / 2.5).asin() / (0.25f64 / 5.0).asin();
        assert!((h - expected).abs() < 1e-12 && (per[0].1 - expected).abs() < 1e-12);
    }

    #[test]
    fn backlit_only_behind_the_target() {
        let mut w = line_world(5.0, 0.1);
        w.lights = vec![Vec3::new(10.0, 0.0, 0.0)];
        let m = TruthModel::default();
        // Robot at the origin, target at x=5, light at x=10: the target is between them.
        assert_eq!(backlit_count(&w, &m, 0, &Vec3::zeros()), 1);
        // Robot beside the light: lit from the front, not back-lit.
        assert_eq!(backlit_count(&w, &m, 0, &Vec3::new(9.0, 0.5, 0.0)), 0);
    }

    #[test]
    fn metric_draw_uses_the_same_numbers_for_the_same_stream() {
        let w = line_world(3.0, 0.1);
        let m = TruthModel::default();
        let s = SensorConfig::default();
        let v = Viewpoint::planar(1.0, 0.0, 0.0);
        let a = m.measure_metric(&w, &s, &v, 0, &mut ChaCha8Rng::seed_from_u64(4));
        let b = m.measure_metric(&w, &s, &v, 0, &mut ChaCha8Rng::seed_from_u64(4));
        assert_eq!(a, b);
        assert!(a.conditions().is_some());
    }

    #[test]
    fn semantic_confidences_sum_to_one_and_confusing_sector_swaps() {
        let w = line_world(3.0, 0.1);
        let m = TruthModel::default();
        let s = SensorConfig::default();
        // Seen from +y (the confusing direction): the confusing class tops the mean.
        let mean = m.mean_confidences(&w, &s, 0, &Vec3::new(5.0, 2.0, 0.0));
        assert!(mean[1] > mean[0]);
        let mean = m.mean_confidences(&w, &s, 0, &Vec3::new(3.0, 0.0, 0.0));
        assert!(mean[0] > mean[1]);
        for seed in 0..50 {
            let v = Viewpoint::planar(3.0, 0.0, 0.0);
            if let Detection::Detected(z, _) = m.measure_semantic(&w, &s, &v, 0, &mut ChaCha8Rng::seed_from_u64(seed)) {
                assert!((z.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(z.iter().all(|&x| x > 0.0));
            }
        }
    }
}
