//! Scenes: the typed scene every evaluator reads, its JSON format (`json`) and checks (`checks`),
//! the candidate files and the evaluation grids over a scene.
//!
//! Positions are stored as 3-vectors in both dimensions; a 2D scene has `z = 0` everywhere, so one
//! formula serves both (a planar 3D scene equals its 2D twin).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{PermapError, Result};

pub mod candidates;
pub mod cells;
mod checks;
pub mod geodesic;
pub mod grid;
mod json;
pub mod map;
pub mod map_files;

pub use cells::{BlockCells, CellStore};
pub use grid::Grid;
pub use map::{Cell, MapSource, OccupancyMap, UnknownAs};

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

/// The visibility family (MAPS.md): `f_v = 1 + δ_v·h`, `h` the fraction of `K` rays to the
/// target's silhouette that the scene's map blocks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilityConfig {
    pub enabled: bool,
    pub delta: f64,
    /// `K`; `None`: 8 in 2D, 9 in 3D.
    pub rays: Option<u32>,
}

/// The most visibility rays `K` a scene may ask for.
pub const MAX_VISIBILITY_RAYS: u32 = 64;

/// Which factors are on, and their parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorConfig {
    pub occlusion: OcclusionConfig,
    pub light: LightConfig,
    pub redundancy: RedundancyConfig,
    pub visibility: VisibilityConfig,
    pub profile: Profile,
    /// The power `p` Ψ is raised to wherever it is used (`R·Ψ^p`, `α = 1/Ψ^p`): 1, the paper's,
    /// inflates the variance; 2 the standard deviation (a project addition that `permap calibrate`
    /// chooses between; MODEL.md "Calibrated factors").
    pub psi_power: u32,
}

impl Default for FactorConfig {
    fn default() -> Self {
        FactorConfig {
            occlusion: OcclusionConfig { enabled: true, delta: 3.0, width: None },
            light: LightConfig { enabled: true, delta: 2.0, width: 3.0 },
            redundancy: RedundancyConfig { enabled: true, delta: 3.0, sigma: 0.1 },
            visibility: VisibilityConfig { enabled: false, delta: 3.0, rays: None },
            profile: Profile::Paper,
            psi_power: 1,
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
    /// The minimum range (m): a target closer than this to the viewpoint is not measured and gives
    /// no gain (MODEL.md); the planner does not choose a view that close to a target. At most
    /// `range`.
    pub min_range: f64,
    pub fov_deg: f64,
    pub vfov_deg: f64,
    pub sigma_range: f64,
    pub sigma_bearing: f64,
    /// Predicted confidence of the true class at distance 0 (semantic planning model).
    pub confidence_near: f64,
    /// Predicted confidence of the true class at the sensor's range.
    pub confidence_far: f64,
}

/// The default minimum range (m): about what real detectors and the authors' simulator have.
pub const DEFAULT_MIN_RANGE: f64 = 1.0;

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            range: 5.0,
            min_range: DEFAULT_MIN_RANGE,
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
    /// The occupancy map (MAPS.md), shared between clones of a scene.
    pub map: Option<std::sync::Arc<OccupancyMap>>,
}

// ---------------------------------------------------------------------------------------------
// The JSON form (serde), kept apart from the typed scene so that every check can name its path.

impl Scene {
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

    /// The number of visibility rays `K` (MAPS.md: 8 in 2D, 9 in 3D unless the scene says).
    pub fn visibility_rays(&self) -> usize {
        self.factors.visibility.rays.map_or(if self.dims == 2 { 8 } else { 9 }, |k| k as usize)
    }

    /// Whether the visibility factor applies: enabled, and a map to cast rays through.
    pub fn visibility_active(&self) -> bool {
        self.factors.visibility.enabled && self.map.is_some()
    }

    /// The number of classes of the semantic beliefs, if the targets carry any.
    pub fn class_count(&self) -> Option<usize> {
        self.targets.first().and_then(|t| t.class_probs.as_ref().map(|p| p.len()))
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
