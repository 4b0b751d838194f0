//! The scene's JSON format (SCENE.md): reading a file or text into a validated [`Scene`] (errors
//! name the file and the JSON path) and writing a scene back.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use super::checks::Checker;
use super::*;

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
    #[serde(default, skip_serializing_if = "Option::is_none")]
    map: Option<RawMap>,
}

/// The `"map"` block (MAPS.md): exactly one of the three files.
#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawMap {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    occupancy: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    voxels: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    points: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    octomap: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    occupied_thresh: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    origin: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    resolution: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    unknown: Option<UnknownAs>,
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
    visibility: RawVisibility,
    #[serde(default)]
    profile: Profile,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    psi_power: Option<u32>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawVisibility {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    enabled: Option<bool>,
    delta: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rays: Option<u32>,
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
    min_range: Option<f64>,
    fov_deg: Option<f64>,
    vfov_deg: Option<f64>,
    sigma_range: Option<f64>,
    sigma_bearing: Option<f64>,
    confidence_near: Option<f64>,
    confidence_far: Option<f64>,
}

impl Scene {
    /// Reads and validates a scene file; its map's files are found relative to its folder.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| PermapError::io(path, e))?;
        Scene::from_json_str_in(&text, &path.display().to_string(), path.parent().unwrap_or(Path::new("")))
    }

    /// Parses and validates a scene; `source_name` names it in errors (a file name, or `<scene>`).
    /// Map files are found relative to the current directory.
    pub fn from_json_str(text: &str, source_name: &str) -> Result<Scene> {
        Scene::from_json_str_in(text, source_name, Path::new(""))
    }

    /// As [`Scene::from_json_str`], with the map's files found relative to `base_dir`.
    pub fn from_json_str_in(text: &str, source_name: &str, base_dir: &Path) -> Result<Scene> {
        let mut de = serde_json::Deserializer::from_str(text);
        let raw: RawScene = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let path = if path == "." { "(root)".to_string() } else { path };
            PermapError::scene(source_name, path, e.into_inner().to_string())
        })?;
        de.end().map_err(|e| PermapError::scene(source_name, "(root)", e.to_string()))?;
        Scene::from_raw(raw, source_name, base_dir)
    }

    fn from_raw(raw: RawScene, source: &str, base_dir: &Path) -> Result<Scene> {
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

        let given_bounds = match &raw.bounds {
            Some(b) => Some(Bounds { min: ck.vector("bounds.min", &b.min)?, max: ck.vector("bounds.max", &b.max)? }),
            None => None,
        };
        let map = match &raw.map {
            Some(m) => Some(Arc::new(load_map(&ck, m, given_bounds.as_ref(), base_dir)?)),
            None => None,
        };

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
            visibility: VisibilityConfig {
                enabled: f.visibility.enabled.unwrap_or(map.is_some()),
                delta: f.visibility.delta.unwrap_or(d.visibility.delta),
                rays: f.visibility.rays,
            },
            profile: f.profile,
            psi_power: f.psi_power.unwrap_or(d.psi_power),
        };
        let ds = SensorConfig::default();
        let s = &raw.sensor;
        let sensor = SensorConfig {
            range: s.range.unwrap_or(ds.range),
            min_range: s.min_range.unwrap_or(ds.min_range),
            fov_deg: s.fov_deg.unwrap_or(ds.fov_deg),
            vfov_deg: s.vfov_deg.unwrap_or(ds.vfov_deg),
            sigma_range: s.sigma_range.unwrap_or(ds.sigma_range),
            sigma_bearing: s.sigma_bearing.unwrap_or(ds.sigma_bearing),
            confidence_near: s.confidence_near.unwrap_or(ds.confidence_near),
            confidence_far: s.confidence_far.unwrap_or(ds.confidence_far),
        };

        let bounds = match (given_bounds, &map) {
            (Some(b), _) => b,
            (None, Some(m)) => m.extent(),
            (None, None) => Bounds::around(dims, &targets, &occluders, &lights, &previous_poses),
        };

        let scene = Scene { dims, bounds, targets, occluders, lights, previous_poses, factors, sensor, map };
        scene.validate(source)?;
        Ok(scene)
    }

    /// The scene as JSON in the format of SCENE.md (round-trips through [`Scene::from_json_str`]).
    /// A map read from a file is written as its block with the file's absolute path; a map built
    /// in code ([`MapSource::Memory`]) has no file and is left out, with the visibility factor's
    /// `enabled` left out too (its parameters are kept), so that the text reads back as the scene
    /// without its map.
    pub fn to_json(&self) -> String {
        let d = self.dims;
        let v = |x: &Vec3| x.iter().take(d).copied().collect::<Vec<f64>>();
        let map = self.map.as_deref().and_then(raw_map);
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
                visibility: RawVisibility {
                    enabled: map.is_some().then_some(self.factors.visibility.enabled),
                    delta: Some(self.factors.visibility.delta),
                    rays: self.factors.visibility.rays,
                },
                profile: self.factors.profile,
                psi_power: (self.factors.psi_power != 1).then_some(self.factors.psi_power),
            },
            sensor: RawSensor {
                range: Some(self.sensor.range),
                min_range: Some(self.sensor.min_range),
                fov_deg: Some(self.sensor.fov_deg),
                vfov_deg: Some(self.sensor.vfov_deg),
                sigma_range: Some(self.sensor.sigma_range),
                sigma_bearing: Some(self.sensor.sigma_bearing),
                confidence_near: Some(self.sensor.confidence_near),
                confidence_far: Some(self.sensor.confidence_far),
            },
            map,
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

/// Reads the map that a scene's `"map"` block names (files relative to `base_dir`); errors in the
/// block are scene errors at `map.<key>`, errors in the files map errors.
fn load_map(ck: &Checker, m: &RawMap, bounds: Option<&Bounds>, base_dir: &Path) -> Result<OccupancyMap> {
    let path = |key: &str, p: &str| -> Result<PathBuf> {
        if p.is_empty() {
            return Err(ck.err(format!("map.{key}"), "is empty; expected a file path"));
        }
        let joined = base_dir.join(p);
        Ok(std::path::absolute(&joined).unwrap_or(joined))
    };
    let refuse = |key: &str, present: bool, why: &str| -> Result<()> {
        if present { Err(ck.err(format!("map.{key}"), why.to_string())) } else { Ok(()) }
    };
    if m.octomap.is_none() {
        refuse("occupied_thresh", m.occupied_thresh.is_some(), "is taken by an octomap (.ot) map only")?;
    }
    let mut map = match (&m.occupancy, &m.voxels, &m.points) {
        _ if m.octomap.is_some() => {
            let file = m.octomap.as_deref().unwrap_or_default();
            if m.occupancy.is_some() || m.voxels.is_some() || m.points.is_some() {
                return Err(
                    ck.err("map", "expected exactly one of \"occupancy\" (2D), \"voxels\", \"points\" or \"octomap\" (3D)")
                );
            }
            if ck.dims != 3 {
                return Err(ck.err("map.octomap", "is a 3D map; a 2D scene takes \"occupancy\""));
            }
            let why = "is given in the octomap file, not in the scene";
            refuse("origin", m.origin.is_some(), why)?;
            refuse("resolution", m.resolution.is_some(), why)?;
            let thresh = m.occupied_thresh.map(|t| ck.finite("map.occupied_thresh", t)).transpose()?;
            map_files::load_octomap(path("octomap", file)?, thresh)?
        }
        (Some(yaml), None, None) => {
            if ck.dims != 2 {
                return Err(ck.err("map.occupancy", "is a 2D map; a 3D scene takes \"voxels\", \"points\" or \"octomap\""));
            }
            let why = "is given in the occupancy map's YAML file, not in the scene";
            refuse("origin", m.origin.is_some(), why)?;
            refuse("resolution", m.resolution.is_some(), why)?;
            map_files::load_occupancy(path("occupancy", yaml)?)?
        }
        (None, Some(npy), None) => {
            if ck.dims != 3 {
                return Err(ck.err("map.voxels", "is a 3D map; a 2D scene takes \"occupancy\""));
            }
            let origin = m
                .origin
                .as_ref()
                .ok_or_else(|| ck.err("map.origin", "is missing; a voxels map needs its min corner [x, y, z]"))?;
            let origin = ck.vector("map.origin", origin)?;
            let resolution = m
                .resolution
                .ok_or_else(|| ck.err("map.resolution", "is missing; a voxels map needs the voxels' size in metres"))?;
            let resolution = ck.positive("map.resolution", resolution)?;
            map_files::load_voxels(path("voxels", npy)?, origin, resolution)?
        }
        (None, None, Some(ply)) => {
            if ck.dims != 3 {
                return Err(ck.err("map.points", "is a 3D map; a 2D scene takes \"occupancy\""));
            }
            refuse("origin", m.origin.is_some(), "is not taken by a points map: it is voxelised from bounds.min")?;
            let resolution = m
                .resolution
                .ok_or_else(|| ck.err("map.resolution", "is missing; a points map is voxelised at this size in metres"))?;
            let resolution = ck.positive("map.resolution", resolution)?;
            let bounds =
                bounds.ok_or_else(|| ck.err("bounds", "is missing; a points map is voxelised over the scene's bounds"))?;
            for i in 0..3 {
                if bounds.min[i] >= bounds.max[i] {
                    return Err(ck.err(
                        format!("bounds.max[{i}]"),
                        format!(
                            "{} is not above bounds.min[{i}] = {}; the box must have a positive size",
                            bounds.max[i], bounds.min[i]
                        ),
                    ));
                }
            }
            map_files::load_points(path("points", ply)?, bounds, resolution)?.map
        }
        _ => {
            return Err(ck.err("map", "expected exactly one of \"occupancy\" (2D), \"voxels\", \"points\" or \"octomap\" (3D)"));
        }
    };
    map.unknown = m.unknown.unwrap_or_default();
    Ok(map)
}

/// The `"map"` block of a map read from a file (`None` for one built in code).
fn raw_map(m: &OccupancyMap) -> Option<RawMap> {
    let text = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()).to_string_lossy().into_owned();
    let unknown = Some(m.unknown);
    match &m.source {
        MapSource::Occupancy { yaml } => Some(RawMap { occupancy: Some(text(yaml)), unknown, ..RawMap::default() }),
        MapSource::Voxels { npy } => Some(RawMap {
            voxels: Some(text(npy)),
            origin: Some(m.origin.iter().copied().collect()),
            resolution: Some(m.resolution),
            unknown,
            ..RawMap::default()
        }),
        MapSource::Points { ply } => {
            Some(RawMap { points: Some(text(ply)), resolution: Some(m.resolution), unknown, ..RawMap::default() })
        }
        MapSource::Octomap { file, occupied_thresh } => {
            Some(RawMap { octomap: Some(text(file)), occupied_thresh: *occupied_thresh, unknown, ..RawMap::default() })
        }
        MapSource::Memory => None,
    }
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
