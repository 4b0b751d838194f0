//! Random 2D environments of the paper's simulated experiments, and their view as a planner [`Scene`].
//!
//! An environment is a `size × size` square (default 10 m) holding targets, disc occluders and point
//! lights, drawn from a seed with rejection sampling so that no two discs overlap (a clearance
//! margin apart). Each target has a true class and a "confusing" sector of view directions from
//! which the detector mistakes it for another class (the paper's figure "Simulated semantic model").
//! Targets do not hide each other: only the occluders do (documented choice: the planner's scene has
//! one occluder list shared by every target, and a target cannot be an occluder of itself).
//!
//! The same type holds the floor-plan worlds of `--world maps` ([`crate::sim::floorplan`]): walls
//! and furniture in [`World::plan`] instead of disc occluders.

use std::f64::consts::PI;

use nalgebra::Matrix3;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use std::sync::Arc;

use crate::error::{PermapError, Result};
use crate::scene::{Bounds, FactorConfig, Light, Occluder, Scene, SensorConfig, Target, Vec3, Viewpoint};
use crate::seeds::world_seed;
use crate::sim::building::FloorPlan;

/// The parameters of the environment generator (defaults: the paper's setup).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WorldConfig {
    /// Side of the square, metres (bounds `[0, size]²`).
    pub size: f64,
    pub targets: usize,
    pub occluders: usize,
    pub lights: usize,
    /// Number of classes of the semantic task (at least 3).
    pub classes: usize,
    /// Radius of every target, metres.
    pub target_radius: f64,
    /// Occluder radii are uniform in this range, metres.
    pub occluder_radius: (f64, f64),
    /// Free space between any two discs (targets, occluders), metres.
    pub clearance: f64,
    /// Targets and occluders keep this far from the border, metres.
    pub border_margin: f64,
    /// Half-width of each target's confusing sector of view directions, radians.
    pub confusing_half_width: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            size: 10.0,
            targets: 10,
            occluders: 10,
            lights: 2,
            classes: 3,
            target_radius: 0.25,
            occluder_radius: (0.3, 0.6),
            clearance: 0.3,
            border_margin: 1.0,
            confusing_half_width: PI / 8.0,
        }
    }
}

/// A target as it really is.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueTarget {
    pub position: Vec3,
    pub radius: f64,
    /// The true class, `0..classes`.
    pub class: usize,
    /// The class the detector reports from the confusing sector (never the true class).
    pub confusing_class: usize,
    /// Centre of the confusing sector: the direction from the target towards the viewer, radians.
    pub confusing_direction: f64,
    /// Half-width of the confusing sector, radians.
    pub confusing_half_width: f64,
}

/// One random environment.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    pub bounds: Bounds,
    pub targets: Vec<TrueTarget>,
    /// The disc occluders of the ground truth (none in a floor plan).
    pub occluders: Vec<Occluder>,
    /// Point lights (positions on the border).
    pub lights: Vec<Vec3>,
    /// Where the robot starts.
    pub start: Viewpoint,
    pub classes: usize,
    /// The floor plan of a `maps` world (walls, furniture and their map); `None` for the paper's
    /// circle worlds.
    pub plan: Option<Arc<FloorPlan>>,
}

/// The planner's belief about one target, as the scene carries it.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetBelief {
    /// Estimated position (metric task) or the known position (semantic task).
    pub position: Vec3,
    /// Position covariance (2×2 block).
    pub covariance: Matrix3<f64>,
    /// Class belief (semantic task).
    pub class_probs: Option<Vec<f64>>,
}

const MAX_TRIES: usize = 100_000;

impl World {
    /// Draws one environment from `seed`.
    pub fn generate(config: &WorldConfig, seed: u64) -> Result<World> {
        if config.classes < 3 {
            return Err(PermapError::InvalidRequest(format!("{} classes; the simulator needs at least 3", config.classes)));
        }
        if config.lights > 4 {
            return Err(PermapError::InvalidRequest(format!("{} lights; at most 4 (one per border)", config.lights)));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (lo, hi) = (config.border_margin, config.size - config.border_margin);
        if lo >= hi {
            return Err(PermapError::InvalidRequest("the border margin leaves no room for objects".into()));
        }
        // Discs placed so far: (centre, radius).
        let mut discs: Vec<(Vec3, f64)> = Vec::new();
        let place = |rng: &mut ChaCha8Rng, radius: f64, discs: &mut Vec<(Vec3, f64)>| -> Result<Vec3> {
            for _ in 0..MAX_TRIES {
                let p = Vec3::new(rng.random_range(lo..hi), rng.random_range(lo..hi), 0.0);
                if discs.iter().all(|(c, r)| (p - c).norm() >= r + radius + config.clearance) {
                    discs.push((p, radius));
                    return Ok(p);
                }
            }
            Err(PermapError::InvalidRequest(format!(
                "could not place {} non-overlapping objects in a {} m square",
                config.targets + config.occluders,
                config.size
            )))
        };
        let mut occluders = Vec::with_capacity(config.occluders);
        for _ in 0..config.occluders {
            let (r0, r1) = config.occluder_radius;
            let radius = if r1 > r0 { rng.random_range(r0..r1) } else { r0 };
            let position = place(&mut rng, radius, &mut discs)?;
            occluders.push(Occluder { position, radius });
        }
        let mut targets = Vec::with_capacity(config.targets);
        for _ in 0..config.targets {
            let position = place(&mut rng, config.target_radius, &mut discs)?;
            targets.push(true_target(&mut rng, config, position));
        }
        let lights = border_lights(&mut rng, config.lights, (0.0, config.size), (lo, hi));
        let start = {
            let mut found = None;
            for _ in 0..MAX_TRIES {
                let p = Vec3::new(rng.random_range(0.5..config.size - 0.5), rng.random_range(0.5..config.size - 0.5), 0.0);
                if discs.iter().all(|(c, r)| (p - c).norm() >= r + config.clearance) {
                    found = Some(Viewpoint { position: p, yaw: rng.random_range(-PI..PI), pitch: 0.0 });
                    break;
                }
            }
            found.ok_or_else(|| PermapError::InvalidRequest("no free start position".into()))?
        };
        Ok(World {
            bounds: Bounds { min: Vec3::zeros(), max: Vec3::new(config.size, config.size, 0.0) },
            targets,
            occluders,
            lights,
            start,
            classes: config.classes,
            plan: None,
        })
    }

    /// Draws `count` environments; environment `i` uses the seed `world_seed(seed, i)`.
    pub fn generate_many(config: &WorldConfig, seed: u64, count: usize) -> Result<Vec<World>> {
        (0..count).map(|i| World::generate(config, world_seed(seed, i))).collect()
    }

    /// The planner's scene: the beliefs in place of the true targets, the occluders and lights
    /// (known to the planner), the previous poses, and the method's factor switches. A floor plan
    /// adds its map and, as occluders, its discs covering the walls and furniture
    /// ([`FloorPlan::discs`]).
    pub fn to_scene(
        &self,
        beliefs: &[TargetBelief],
        previous_poses: &[Viewpoint],
        factors: FactorConfig,
        sensor: SensorConfig,
    ) -> Scene {
        Scene {
            dims: 2,
            bounds: self.bounds,
            targets: beliefs
                .iter()
                .zip(&self.targets)
                .map(|(b, t)| Target {
                    position: b.position,
                    radius: t.radius,
                    covariance: b.covariance,
                    class_probs: b.class_probs.clone(),
                })
                .collect(),
            occluders: match &self.plan {
                None => self.occluders.clone(),
                Some(plan) => self.occluders.iter().chain(&plan.discs).cloned().collect(),
            },
            lights: self.lights.iter().map(|&position| Light::Point { position }).collect(),
            previous_poses: previous_poses.to_vec(),
            factors,
            sensor,
            map: self.plan.as_ref().map(|plan| plan.map.clone()),
        }
    }

    /// Whether `p` is a free position for the robot (inside the bounds, outside every disc, and in
    /// a floor plan at least its robot clearance away from every wall and piece of furniture).
    pub fn is_free(&self, p: &Vec3) -> bool {
        self.bounds.contains(p, 2)
            && self.occluders.iter().all(|o| (p - o.position).norm() > o.radius)
            && self.targets.iter().all(|t| (p - t.position).norm() > t.radius)
            && self.plan.as_ref().is_none_or(|plan| plan.is_free(p, plan.config.robot_clearance))
    }

    /// Whether the robot may move straight from `from` to `to`: always in a circle world (the
    /// paper's robot goes wherever the planner samples); in a floor plan `to` must be free and the
    /// straight segment must cross no wall or furniture (through a door, not through a wall).
    pub fn can_move(&self, from: &Vec3, to: &Vec3) -> bool {
        match &self.plan {
            None => true,
            Some(plan) => self.is_free(to) && plan.segment_is_clear(from, to),
        }
    }
}

/// A target at `position` with a random true class, confusing class and confusing sector (three
/// draws from `rng`, in that order).
pub(crate) fn true_target(rng: &mut ChaCha8Rng, config: &WorldConfig, position: Vec3) -> TrueTarget {
    let class = rng.random_range(0..config.classes);
    let mut confusing_class = rng.random_range(0..config.classes - 1);
    if confusing_class >= class {
        confusing_class += 1;
    }
    TrueTarget {
        position,
        radius: config.target_radius,
        class,
        confusing_class,
        confusing_direction: rng.random_range(0.0..2.0 * PI),
        confusing_half_width: config.confusing_half_width,
    }
}

/// `count` (at most 4) point lights on distinct borders (left, right, bottom, top) of the square
/// `[side.0, side.1]²`, each at a uniform position in `along` along its border (away from the corners).
pub(crate) fn border_lights(rng: &mut ChaCha8Rng, count: usize, side: (f64, f64), along: (f64, f64)) -> Vec<Vec3> {
    let mut sides: Vec<usize> = (0..4).collect();
    let mut lights = Vec::with_capacity(count);
    for _ in 0..count {
        let border = sides.remove(rng.random_range(0..sides.len()));
        let t = rng.random_range(along.0..along.1);
        lights.push(match border {
            0 => Vec3::new(side.0, t, 0.0),
            1 => Vec3::new(side.1, t, 0.0),
            2 => Vec3::new(t, side.0, 0.0),
            _ => Vec3::new(t, side.1, 0.0),
        });
    }
    lights
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_world_has_the_counts_and_no_overlaps() {
        let cfg = WorldConfig::default();
        for s in 0..20 {
            let w = World::generate(&cfg, s).unwrap();
            assert_eq!((w.targets.len(), w.occluders.len(), w.lights.len()), (10, 10, 2));
            let discs: Vec<(Vec3, f64)> = w
                .occluders
                .iter()
                .map(|o| (o.position, o.radius))
                .chain(w.targets.iter().map(|t| (t.position, t.radius)))
                .collect();
            for i in 0..discs.len() {
                for j in 0..i {
                    assert!((discs[i].0 - discs[j].0).norm() >= discs[i].1 + discs[j].1);
                }
            }
            for t in &w.targets {
                assert!(t.class < 3 && t.confusing_class < 3 && t.class != t.confusing_class);
            }
            assert!(w.is_free(&w.start.position));
            assert_ne!(w.lights[0], w.lights[1]);
        }
    }

    #[test]
    fn same_seed_same_world_and_different_seeds_differ() {
        let cfg = WorldConfig::default();
        assert_eq!(World::generate(&cfg, 7).unwrap(), World::generate(&cfg, 7).unwrap());
        assert_ne!(World::generate(&cfg, 7).unwrap(), World::generate(&cfg, 8).unwrap());
    }

    #[test]
    fn scene_of_a_world_validates() {
        let w = World::generate(&WorldConfig::default(), 3).unwrap();
        let beliefs: Vec<TargetBelief> = w
            .targets
            .iter()
            .map(|t| TargetBelief {
                position: t.position,
                covariance: crate::scene::identity_block(2) * 0.25,
                class_probs: Some(vec![1.0 / 3.0; 3]),
            })
            .collect();
        let s = w.to_scene(&beliefs, &[w.start], FactorConfig::default(), SensorConfig::default());
        s.validate("world").unwrap();
    }
}
