//! Scenes: the JSON format of `SCENE.md`, its validation, and the typed scene every evaluator reads;
//! the candidate files and the evaluation grids over a scene.
//!
//! Positions are stored as 3-vectors in both dimensions; a 2D scene has `z = 0` everywhere, so one
//! formula serves both (a planar 3D scene equals its 2D twin).

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{PermapError, Result};

pub mod candidates;
pub mod grid;

pub use grid::Grid;

/// A position or direction; `z = 0` in 2D.
pub type Vec3 = Vector3<f64>;

/// Distance under which a target and an occluder or point light count as coincident (MODEL.md).
pub const COINCIDENT_EPS: f64 = 1e-9;

/// A target: its *estimated* position, its size, and the beliefs the planner reads.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    pub position: Vec3,
    pub radius: f64,
    /// The position covariance; only the top-left `dims × dims` block is meaningful (the rest is 0).
    pub covariance: Matrix3<f64>,
    /// The categorical belief over classes (semantic task), if any.
    pub class_probs: Option<Vec<f64>>,
}

/// A disc (2D) or sphere (3D) that can hide targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Occluder {
    pub position: Vec3,
    pub radius: f64,
}

/// A light source: a point light, or a directional light (the direction the light travels, unit).
#[derive(Clone, Debug, PartialEq)]
pub enum Light {
    Point { position: Vec3 },
    Directional { direction: Vec3 },
}

/// A camera pose: position and view direction (2D: `yaw` is the heading and `pitch` is 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewpoint {
    pub position: Vec3,
    pub yaw: f64,
    pub pitch: f64,
}

impl Viewpoint {
    /// A 2D viewpoint at `(x, y)` looking along `heading`.
    pub fn planar(x: f64, y: f64, heading: f64) -> Self {
        Viewpoint { position: Vec3::new(x, y, 0.0), yaw: heading, pitch: 0.0 }
    }

    /// The unit view direction.
    pub fn direction(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        Vec3::new(cp * cy, cp * sy, sp)
    }
}

/// The axis-aligned box of the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub min: Vec3,
    pub max: Vec3,
}

impl Bounds {
    /// Whether `p` lies inside the box (inclusive), in the first `dims` components.
    pub fn contains(&self, p: &Vec3, dims: usize) -> bool {
        (0..dims).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// The shape of the occlusion and back-lighting parabola (MODEL.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// The paper's form: `1 + δ·exp(-c²/a)` inside, discontinuous at the boundary.
    #[default]
    Paper,
    /// Continuous at the boundary: `1 + δ·(exp(-c²/a) - exp(-w²)) / (1 - exp(-w²))`.
    Smooth,
}

/// The occlusion family: one parabola per (target, occluder).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OcclusionConfig {
    pub enabled: bool,
    pub delta: f64,
    /// `None`: `2·(target radius + occluder radius)`.
    pub width: Option<f64>,
}

/// The back-lighting family: one parabola per (target, light).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightConfig {
    pub enabled: bool,
    pub delta: f64,
    pub width: f64,
}

/// The redundancy family: one Gaussian bump per previous pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RedundancyConfig {
    pub enabled: bool,
    pub delta: f64,
    pub sigma: f64,
}

/// Which factors are on, and their parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorConfig {
    pub occlusion: OcclusionConfig,
    pub light: LightConfig,
    pub redundancy: RedundancyConfig,
    pub profile: Profile,
}

impl Default for FactorConfig {
    fn default() -> Self {
        FactorConfig {
            occlusion: OcclusionConfig { enabled: true, delta: 3.0, width: None },
            light: LightConfig { enabled: true, delta: 2.0, width: 3.0 },
            redundancy: RedundancyConfig { enabled: true, delta: 3.0, sigma: 0.1 },
            profile: Profile::Paper,
        }
    }
}

impl FactorConfig {
    /// The same parameters with the three families switched as given (the paper's ablations).
    pub fn with_families(mut self, occlusion: bool, light: bool, redundancy: bool) -> Self {
        self.occlusion.enabled = occlusion;
        self.light.enabled = light;
        self.redundancy.enabled = redundancy;
        self
    }
}

/// The sensor: range, fields of view, the measurement noise of the metric task, and the planner's
/// model of the detector's confidence for the semantic task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorConfig {
    pub range: f64,
    pub fov_deg: f64,
    pub vfov_deg: f64,
    pub sigma_range: f64,
    pub sigma_bearing: f64,
    /// Predicted confidence of the true class at distance 0 (semantic planning model).
    pub confidence_near: f64,
    /// Predicted confidence of the true class at the sensor's range.
    pub confidence_far: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            range: 5.0,
            fov_deg: 69.0,
            vfov_deg: 42.0,
            sigma_range: 0.3,
            sigma_bearing: 0.1,
            confidence_near: 0.9,
            confidence_far: 0.5,
        }
    }
}

/// A validated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// 2 or 3.
    pub dims: usize,
    pub bounds: Bounds,
    pub targets: Vec<Target>,
    pub occluders: Vec<Occluder>,
    pub lights: Vec<Light>,
    pub previous_poses: Vec<Viewpoint>,
    pub factors: FactorConfig,
    pub sensor: SensorConfig,
}

// ---------------------------------------------------------------------------------------------
// The JSON form (serde), kept apart from the typed scene so that every check can name its path.

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    dims: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bounds: Option<RawBounds>,
    targets: Vec<RawTarget>,
    #[serde(default)]
    occluders: Vec<RawDisc>,
    #[serde(default)]
    lights: Vec<RawLight>,
    #[serde(default)]
    previous_poses: Vec<RawPose>,
    #[serde(default)]
    factors: RawFactors,
    #[serde(default)]
    sensor: RawSensor,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    min: Vec<f64>,
    max: Vec<f64>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    position: Vec<f64>,
    #[serde(default)]
    radius: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    covariance: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    class_probs: Option<Vec<f64>>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawDisc {
    position: Vec<f64>,
    #[serde(default)]
    radius: f64,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawLight {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    position: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    direction: Option<Vec<f64>>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawPose {
    position: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    heading: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    yaw: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pitch: Option<f64>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawFactors {
    #[serde(default)]
    occlusion: RawOcclusion,
    #[serde(default)]
    light: RawParabolaFamily,
    #[serde(default)]
    redundancy: RawRedundancy,
    #[serde(default)]
    profile: Profile,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawOcclusion {
    enabled: Option<bool>,
    delta: Option<f64>,
    width: Option<f64>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawParabolaFamily {
    enabled: Option<bool>,
    delta: Option<f64>,
    width: Option<f64>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRedundancy {
    enabled: Option<bool>,
    delta: Option<f64>,
    sigma: Option<f64>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSensor {
    range: Option<f64>,
    fov_deg: Option<f64>,
    vfov_deg: Option<f64>,
    sigma_range: Option<f64>,
    sigma_bearing: Option<f64>,
    confidence_near: Option<f64>,
    confidence_far: Option<f64>,
}

/// Collects the context (source name) that every scene error carries.
struct Checker<'a> {
    source: &'a str,
    dims: usize,
}

impl Checker<'_> {
    fn err(&self, path: impl Into<String>, message: impl Into<String>) -> PermapError {
        PermapError::scene(self.source, path, message)
    }

    fn finite(&self, path: &str, x: f64) -> Result<f64> {
        if x.is_finite() { Ok(x) } else { Err(self.err(path, format!("{x} is not a finite number"))) }
    }

    fn non_negative(&self, path: &str, x: f64) -> Result<f64> {
        let x = self.finite(path, x)?;
        if x >= 0.0 { Ok(x) } else { Err(self.err(path, format!("{x} is negative; expected a value >= 0"))) }
    }

    fn positive(&self, path: &str, x: f64) -> Result<f64> {
        let x = self.finite(path, x)?;
        if x > 0.0 { Ok(x) } else { Err(self.err(path, format!("{x} must be > 0"))) }
    }

    fn vector(&self, path: &str, v: &[f64]) -> Result<Vec3> {
        if v.len() != self.dims {
            return Err(self.err(path, format!("has {} components; a {}D scene expects {}", v.len(), self.dims, self.dims)));
        }
        let mut out = Vec3::zeros();
        for (i, &x) in v.iter().enumerate() {
            out[i] = self.finite(&format!("{path}[{i}]"), x)?;
        }
        Ok(out)
    }
}

impl Scene {
    /// Reads and validates a scene file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| PermapError::io(path, e))?;
        Scene::from_json_str(&text, &path.display().to_string())
    }

    /// Parses and validates a scene; `source_name` names it in errors (a file name, or `<scene>`).
    pub fn from_json_str(text: &str, source_name: &str) -> Result<Scene> {
        let mut de = serde_json::Deserializer::from_str(text);
        let raw: RawScene = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let path = if path == "." { "(root)".to_string() } else { path };
            PermapError::scene(source_name, path, e.into_inner().to_string())
        })?;
        de.end().map_err(|e| PermapError::scene(source_name, "(root)", e.to_string()))?;
        Scene::from_raw(raw, source_name)
    }

    fn from_raw(raw: RawScene, source: &str) -> Result<Scene> {
        if raw.dims != 2 && raw.dims != 3 {
            return Err(PermapError::scene(source, "dims", format!("is {}; expected 2 or 3", raw.dims)));
        }
        let dims = raw.dims as usize;
        let ck = Checker { source, dims };

        let mut targets = Vec::with_capacity(raw.targets.len());
        for (k, t) in raw.targets.iter().enumerate() {
            let p = format!("targets[{k}]");
            let position = ck.vector(&format!("{p}.position"), &t.position)?;
            let radius = ck.non_negative(&format!("{p}.radius"), t.radius)?;
            let covariance = match &t.covariance {
                None => identity_block(dims),
                Some(rows) => covariance_from_rows(&ck, &format!("{p}.covariance"), rows)?,
            };
            targets.push(Target { position, radius, covariance, class_probs: t.class_probs.clone() });
        }
        let occluders = raw
            .occluders
            .iter()
            .enumerate()
            .map(|(j, o)| {
                let p = format!("occluders[{j}]");
                Ok(Occluder {
                    position: ck.vector(&format!("{p}.position"), &o.position)?,
                    radius: ck.non_negative(&format!("{p}.radius"), o.radius)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let lights = raw
            .lights
            .iter()
            .enumerate()
            .map(|(l, light)| {
                let p = format!("lights[{l}]");
                match (&light.position, &light.direction) {
                    (Some(pos), None) => Ok(Light::Point { position: ck.vector(&format!("{p}.position"), pos)? }),
                    (None, Some(dir)) => {
                        let d = ck.vector(&format!("{p}.direction"), dir)?;
                        if d.norm() < COINCIDENT_EPS {
                            return Err(
                                ck.err(format!("{p}.direction"), "is a zero-length direction; expected a non-zero vector")
                            );
                        }
                        Ok(Light::Directional { direction: d.normalize() })
                    }
                    _ => Err(
                        ck.err(p, "a light needs exactly one of \"position\" (point light) or \"direction\" (directional light)")
                    ),
                }
            })
            .collect::<Result<Vec<_>>>()?;
        let previous_poses = raw
            .previous_poses
            .iter()
            .enumerate()
            .map(|(i, pose)| {
                let p = format!("previous_poses[{i}]");
                let position = ck.vector(&format!("{p}.position"), &pose.position)?;
                let (yaw, pitch) = if dims == 2 {
                    if pose.yaw.is_some() || pose.pitch.is_some() {
                        return Err(ck.err(&p, "a 2D pose gives its direction as \"heading\", not \"yaw\"/\"pitch\""));
                    }
                    (pose.heading.unwrap_or(0.0), 0.0)
                } else {
                    if pose.heading.is_some() {
                        return Err(ck.err(&p, "a 3D pose gives its direction as \"yaw\" and \"pitch\", not \"heading\""));
                    }
                    (pose.yaw.unwrap_or(0.0), pose.pitch.unwrap_or(0.0))
                };
                let yaw = ck.finite(&format!("{p}.yaw"), yaw)?;
                let pitch = ck.finite(&format!("{p}.pitch"), pitch)?;
                Ok(Viewpoint { position, yaw, pitch })
            })
            .collect::<Result<Vec<_>>>()?;

        let d = FactorConfig::default();
        let f = &raw.factors;
        let factors = FactorConfig {
            occlusion: OcclusionConfig {
                enabled: f.occlusion.enabled.unwrap_or(d.occlusion.enabled),
                delta: f.occlusion.delta.unwrap_or(d.occlusion.delta),
                width: f.occlusion.width,
            },
            light: LightConfig {
                enabled: f.light.enabled.unwrap_or(d.light.enabled),
                delta: f.light.delta.unwrap_or(d.light.delta),
                width: f.light.width.unwrap_or(d.light.width),
            },
            redundancy: RedundancyConfig {
                enabled: f.redundancy.enabled.unwrap_or(d.redundancy.enabled),
                delta: f.redundancy.delta.unwrap_or(d.redundancy.delta),
                sigma: f.redundancy.sigma.unwrap_or(d.redundancy.sigma),
            },
            profile: f.profile,
        };
        let ds = SensorConfig::default();
        let s = &raw.sensor;
        let sensor = SensorConfig {
            range: s.range.unwrap_or(ds.range),
            fov_deg: s.fov_deg.unwrap_or(ds.fov_deg),
            vfov_deg: s.vfov_deg.unwrap_or(ds.vfov_deg),
            sigma_range: s.sigma_range.unwrap_or(ds.sigma_range),
            sigma_bearing: s.sigma_bearing.unwrap_or(ds.sigma_bearing),
            confidence_near: s.confidence_near.unwrap_or(ds.confidence_near),
            confidence_far: s.confidence_far.unwrap_or(ds.confidence_far),
        };

        let bounds = match &raw.bounds {
            Some(b) => Bounds { min: ck.vector("bounds.min", &b.min)?, max: ck.vector("bounds.max", &b.max)? },
            None => Bounds::around(dims, &targets, &occluders, &lights, &previous_poses),
        };

        let scene = Scene { dims, bounds, targets, occluders, lights, previous_poses, factors, sensor };
        scene.validate(source)?;
        Ok(scene)
    }

    /// Checks every value of a scene (also one built in code): finite numbers, positive sizes,
    /// symmetric positive definite covariances, class probabilities on the simplex, no target on an
    /// occluder or point light. `source` names the scene in the error.
    pub fn validate(&self, source: &str) -> Result<()> {
        let ck = Checker { source, dims: self.dims };
        if self.dims != 2 && self.dims != 3 {
            return Err(ck.err("dims", format!("is {}; expected 2 or 3", self.dims)));
        }
        let planar = |path: &str, v: &Vec3| -> Result<()> {
            for i in 0..3 {
                ck.finite(&format!("{path}[{i}]"), v[i])?;
            }
            if self.dims == 2 && v[2] != 0.0 {
                return Err(ck.err(path, "a 2D scene has z = 0"));
            }
            Ok(())
        };
        planar("bounds.min", &self.bounds.min)?;
        planar("bounds.max", &self.bounds.max)?;
        for i in 0..self.dims {
            if self.bounds.min[i] >= self.bounds.max[i] {
                return Err(ck.err(
                    format!("bounds.max[{i}]"),
                    format!(
                        "{} is not above bounds.min[{i}] = {}; the box must have a positive size",
                        self.bounds.max[i], self.bounds.min[i]
                    ),
                ));
            }
        }
        if self.targets.is_empty() {
            return Err(ck.err("targets", "is empty; a scene needs at least one target"));
        }
        let mut n_classes: Option<(usize, usize)> = None;
        for (k, t) in self.targets.iter().enumerate() {
            let p = format!("targets[{k}]");
            planar(&format!("{p}.position"), &t.position)?;
            ck.non_negative(&format!("{p}.radius"), t.radius)?;
            check_covariance(&ck, &format!("{p}.covariance"), &t.covariance)?;
            if let Some(probs) = &t.class_probs {
                let path = format!("{p}.class_probs");
                if probs.len() < 2 {
                    return Err(ck.err(&path, format!("has {} classes; expected at least 2", probs.len())));
                }
                for (c, &x) in probs.iter().enumerate() {
                    let x = ck.finite(&format!("{path}[{c}]"), x)?;
                    if x < 0.0 {
                        return Err(ck.err(format!("{path}[{c}]"), format!("{x} is negative; probabilities are >= 0")));
                    }
                }
                let sum: f64 = probs.iter().sum();
                if (sum - 1.0).abs() > 1e-6 {
                    return Err(ck.err(&path, format!("sums to {sum}; expected 1 (within 1e-6)")));
                }
                match n_classes {
                    None => n_classes = Some((k, probs.len())),
                    Some((k0, n)) if n != probs.len() => {
                        return Err(ck.err(
                            &path,
                            format!(
                                "has {} classes but targets[{k0}].class_probs has {n}; all targets share one class set",
                                probs.len()
                            ),
                        ));
                    }
                    _ => {}
                }
            }
            for (j, o) in self.occluders.iter().enumerate() {
                if (o.position - t.position).norm() < COINCIDENT_EPS {
                    return Err(ck.err(
                        format!("occluders[{j}].position"),
                        format!("coincides with {p}.position; the occlusion axis is undefined (move them at least 1e-9 m apart)"),
                    ));
                }
            }
            for (l, light) in self.lights.iter().enumerate() {
                if let Light::Point { position } = light
                    && (position - t.position).norm() < COINCIDENT_EPS
                {
                    return Err(ck.err(
                        format!("lights[{l}].position"),
                        format!(
                            "coincides with {p}.position; the back-lighting axis is undefined (move them at least 1e-9 m apart)"
                        ),
                    ));
                }
            }
        }
        if let Some((k0, n)) = n_classes {
            if let Some(k) = self.targets.iter().position(|t| t.class_probs.is_none()) {
                return Err(ck.err(
                    format!("targets[{k}].class_probs"),
                    format!("is missing while targets[{k0}] has one; give every target a belief or none"),
                ));
            }
            // A detector at or below chance would make a measurement mislead on average.
            let chance = 1.0 / n as f64;
            for (name, v) in
                [("sensor.confidence_near", self.sensor.confidence_near), ("sensor.confidence_far", self.sensor.confidence_far)]
            {
                if v < chance {
                    return Err(ck.err(name, format!("{v} is below chance (1/{n} = {chance:.4}) for {n} classes; the true class must be predicted at least at chance")));
                }
            }
        }
        for (j, o) in self.occluders.iter().enumerate() {
            planar(&format!("occluders[{j}].position"), &o.position)?;
            ck.non_negative(&format!("occluders[{j}].radius"), o.radius)?;
        }
        for (l, light) in self.lights.iter().enumerate() {
            match light {
                Light::Point { position } => planar(&format!("lights[{l}].position"), position)?,
                Light::Directional { direction } => {
                    planar(&format!("lights[{l}].direction"), direction)?;
                    if direction.norm() < COINCIDENT_EPS {
                        return Err(
                            ck.err(format!("lights[{l}].direction"), "is a zero-length direction; expected a non-zero vector")
                        );
                    }
                }
            }
        }
        for (i, pose) in self.previous_poses.iter().enumerate() {
            planar(&format!("previous_poses[{i}].position"), &pose.position)?;
            ck.finite(&format!("previous_poses[{i}].yaw"), pose.yaw)?;
            ck.finite(&format!("previous_poses[{i}].pitch"), pose.pitch)?;
        }
        let f = &self.factors;
        if f.occlusion.enabled && f.occlusion.width.is_none() {
            for (k, t) in self.targets.iter().enumerate() {
                for (j, o) in self.occluders.iter().enumerate() {
                    if t.radius + o.radius <= 0.0 {
                        return Err(ck.err(
                            format!("occluders[{j}].radius"),
                            format!("is 0 and so is targets[{k}].radius: the occlusion width 2·(target radius + occluder radius) would be 0; give a radius or factors.occlusion.width"),
                        ));
                    }
                }
            }
        }
        ck.non_negative("factors.occlusion.delta", f.occlusion.delta)?;
        if let Some(w) = f.occlusion.width {
            ck.positive("factors.occlusion.width", w)?;
        }
        ck.non_negative("factors.light.delta", f.light.delta)?;
        ck.positive("factors.light.width", f.light.width)?;
        ck.non_negative("factors.redundancy.delta", f.redundancy.delta)?;
        ck.positive("factors.redundancy.sigma", f.redundancy.sigma)?;
        let s = &self.sensor;
        ck.positive("sensor.range", s.range)?;
        for (name, v) in [("sensor.fov_deg", s.fov_deg), ("sensor.vfov_deg", s.vfov_deg)] {
            let v = ck.positive(name, v)?;
            if v > 360.0 {
                return Err(ck.err(name, format!("{v} is above 360 degrees")));
            }
        }
        ck.positive("sensor.sigma_range", s.sigma_range)?;
        ck.positive("sensor.sigma_bearing", s.sigma_bearing)?;
        for (name, v) in [("sensor.confidence_near", s.confidence_near), ("sensor.confidence_far", s.confidence_far)] {
            let v = ck.finite(name, v)?;
            if !(v > 0.0 && v < 1.0) {
                return Err(ck.err(name, format!("{v} is not a probability strictly between 0 and 1")));
            }
        }
        Ok(())
    }

    /// The occlusion width for target `k` and occluder `j` (MODEL.md: the sum of the diameters).
    pub fn occlusion_width(&self, k: usize, j: usize) -> f64 {
        self.factors.occlusion.width.unwrap_or(2.0 * (self.targets[k].radius + self.occluders[j].radius))
    }

    /// Checks that `task` can run on this scene: the semantic task needs a class belief
    /// (`class_probs`) on every target (one message on every path).
    pub fn check_task(&self, task: crate::vocab::Task) -> Result<()> {
        if task == crate::vocab::Task::Semantic
            && let Some(k) = self.targets.iter().position(|t| t.class_probs.as_ref().is_none_or(|p| p.len() < 2))
        {
            return Err(PermapError::InvalidRequest(format!(
                "the semantic task needs class_probs on every target; targets[{k}] has none"
            )));
        }
        Ok(())
    }

    /// The number of classes of the semantic beliefs, if the targets carry any.
    pub fn class_count(&self) -> Option<usize> {
        self.targets.first().and_then(|t| t.class_probs.as_ref().map(|p| p.len()))
    }

    /// The scene as JSON in the format of SCENE.md (round-trips through [`Scene::from_json_str`]).
    pub fn to_json(&self) -> String {
        let d = self.dims;
        let v = |x: &Vec3| x.iter().take(d).copied().collect::<Vec<f64>>();
        let raw = RawScene {
            dims: d as u32,
            bounds: Some(RawBounds { min: v(&self.bounds.min), max: v(&self.bounds.max) }),
            targets: self
                .targets
                .iter()
                .map(|t| RawTarget {
                    position: v(&t.position),
                    radius: t.radius,
                    covariance: Some((0..d).map(|i| (0..d).map(|j| t.covariance[(i, j)]).collect()).collect()),
                    class_probs: t.class_probs.clone(),
                })
                .collect(),
            occluders: self.occluders.iter().map(|o| RawDisc { position: v(&o.position), radius: o.radius }).collect(),
            lights: self
                .lights
                .iter()
                .map(|l| match l {
                    Light::Point { position } => RawLight { position: Some(v(position)), direction: None },
                    Light::Directional { direction } => RawLight { position: None, direction: Some(v(direction)) },
                })
                .collect(),
            previous_poses: self
                .previous_poses
                .iter()
                .map(|p| {
                    if d == 2 {
                        RawPose { position: v(&p.position), heading: Some(p.yaw), yaw: None, pitch: None }
                    } else {
                        RawPose { position: v(&p.position), heading: None, yaw: Some(p.yaw), pitch: Some(p.pitch) }
                    }
                })
                .collect(),
            factors: RawFactors {
                occlusion: RawOcclusion {
                    enabled: Some(self.factors.occlusion.enabled),
                    delta: Some(self.factors.occlusion.delta),
                    width: self.factors.occlusion.width,
                },
                light: RawParabolaFamily {
                    enabled: Some(self.factors.light.enabled),
                    delta: Some(self.factors.light.delta),
                    width: Some(self.factors.light.width),
                },
                redundancy: RawRedundancy {
                    enabled: Some(self.factors.redundancy.enabled),
                    delta: Some(self.factors.redundancy.delta),
                    sigma: Some(self.factors.redundancy.sigma),
                },
                profile: self.factors.profile,
            },
            sensor: RawSensor {
                range: Some(self.sensor.range),
                fov_deg: Some(self.sensor.fov_deg),
                vfov_deg: Some(self.sensor.vfov_deg),
                sigma_range: Some(self.sensor.sigma_range),
                sigma_bearing: Some(self.sensor.sigma_bearing),
                confidence_near: Some(self.sensor.confidence_near),
                confidence_far: Some(self.sensor.confidence_far),
            },
        };
        serde_json::to_string_pretty(&raw).expect("a scene always serialises")
    }
}

impl Bounds {
    /// The box around every position of the scene (with a 1 m margin), used when none is given.
    fn around(dims: usize, targets: &[Target], occluders: &[Occluder], lights: &[Light], poses: &[Viewpoint]) -> Bounds {
        let mut points: Vec<Vec3> = targets.iter().map(|t| t.position).collect();
        points.extend(occluders.iter().map(|o| o.position));
        points.extend(lights.iter().filter_map(|l| match l {
            Light::Point { position } => Some(*position),
            Light::Directional { .. } => None,
        }));
        points.extend(poses.iter().map(|p| p.position));
        let mut min = Vec3::repeat(f64::INFINITY);
        let mut max = Vec3::repeat(f64::NEG_INFINITY);
        for p in &points {
            for i in 0..dims {
                min[i] = min[i].min(p[i]);
                max[i] = max[i].max(p[i]);
            }
        }
        for i in 0..3 {
            if i >= dims || !min[i].is_finite() {
                min[i] = 0.0;
                max[i] = 0.0;
            }
            if i < dims {
                min[i] -= 1.0;
                max[i] += 1.0;
            }
        }
        Bounds { min, max }
    }
}

/// The identity in the top-left `dims × dims` block, zero elsewhere.
pub fn identity_block(dims: usize) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    for i in 0..dims {
        m[(i, i)] = 1.0;
    }
    m
}

fn covariance_from_rows(ck: &Checker, path: &str, rows: &[Vec<f64>]) -> Result<Matrix3<f64>> {
    let d = ck.dims;
    if rows.len() != d {
        return Err(ck.err(path, format!("has {} rows; a {d}D scene expects a {d}x{d} matrix", rows.len())));
    }
    let mut m = Matrix3::zeros();
    for (i, row) in rows.iter().enumerate() {
        if row.len() != d {
            return Err(ck.err(format!("{path}[{i}]"), format!("has {} entries; expected {d}", row.len())));
        }
        for (j, &x) in row.iter().enumerate() {
            m[(i, j)] = ck.finite(&format!("{path}[{i}][{j}]"), x)?;
        }
    }
    Ok(m)
}

fn check_covariance(ck: &Checker, path: &str, m: &Matrix3<f64>) -> Result<()> {
    let d = ck.dims;
    for i in 0..3 {
        for j in 0..3 {
            ck.finite(&format!("{path}[{i}][{j}]"), m[(i, j)])?;
            if (i >= d || j >= d) && m[(i, j)] != 0.0 {
                return Err(ck.err(path, format!("a {d}D covariance has zeros outside its {d}x{d} block")));
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            let (a, b) = (m[(i, j)], m[(j, i)]);
            if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                return Err(
                    ck.err(format!("{path}[{i}][{j}]"), format!("{a} differs from [{j}][{i}] = {b}; a covariance is symmetric"))
                );
            }
        }
    }
    let block = m.view((0, 0), (d, d)).clone_owned();
    if block.cholesky().is_none() {
        return Err(ck.err(path, "is not positive definite; a covariance needs positive eigenvalues"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"{"dims": 2, "targets": [{"position": [1.0, 2.0], "radius": 0.2}]}"#;

    #[test]
    fn minimal_scene_gets_the_defaults() {
        let s = Scene::from_json_str(MINIMAL, "m.json").unwrap();
        assert_eq!(s.factors, FactorConfig::default());
        assert_eq!(s.sensor, SensorConfig::default());
        assert_eq!(s.targets[0].covariance, identity_block(2));
        assert_eq!(s.bounds.min, Vec3::new(0.0, 1.0, 0.0));
    }

    #[test]
    fn json_round_trips() {
        let s = Scene::from_json_str(MINIMAL, "m.json").unwrap();
        let again = Scene::from_json_str(&s.to_json(), "again").unwrap();
        assert_eq!(s, again);
    }
}
