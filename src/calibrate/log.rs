//! The measurement log (docs/design/LOG.md): JSON Lines that a robot or `permap experiment --log`
//! writes, one header, then `scene` lines (the scene state the factors need, in SCENE.md's format)
//! and `measurement` lines that refer to a scene by its id.
//!
//! Reading checks every line and stops at the first bad one with an error that names the file, the
//! line and the field; a measurement's scene must come before it.

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::path::Path;
use std::sync::Arc;

use nalgebra::Matrix3;
use serde::Deserialize;
use serde_json::{Value, json};

use crate::error::{PermapError, Result};
use crate::scene::{Scene, Vec3, Viewpoint};
use crate::vocab::Task;

/// The `format` of the header line.
pub const LOG_FORMAT: &str = "permap-measurement-log";
/// The version this reader reads and the writer writes.
pub const LOG_VERSION: u64 = 1;

/// The target's estimate before the measurement is fused.
#[derive(Clone, Debug, PartialEq)]
pub enum Estimate {
    /// Metric task: the position and its covariance (top-left `dims × dims` block).
    Metric { position: Vec3, covariance: Matrix3<f64> },
    /// Semantic task: the class belief.
    Semantic { class_probs: Vec<f64> },
}

/// What the sensor returned.
#[derive(Clone, Debug, PartialEq)]
pub enum Observation {
    /// Range, azimuth relative to the yaw, and elevation relative to the pitch (0 in 2D).
    RangeBearing { range: f64, bearing: f64, elevation: f64 },
    /// A detector's confidence vector.
    Confidences(Vec<f64>),
}

/// The ground truth, when known.
#[derive(Clone, Debug, PartialEq)]
pub enum Truth {
    Position(Vec3),
    Class(usize),
}

/// One measurement of one target, with the scene state its factors are computed from.
#[derive(Clone, Debug, PartialEq)]
pub struct LogMeasurement {
    pub task: Task,
    /// The run (one robot mission, or one simulated method × environment), so that a fit can hold
    /// out whole runs and follow a target's measurements in order.
    pub run: String,
    pub step: usize,
    /// The index of the target in the scene's `targets`.
    pub target: usize,
    pub view: Viewpoint,
    pub estimate: Estimate,
    pub z: Observation,
    pub truth: Option<Truth>,
    /// The id of the scene line.
    pub scene_id: String,
    /// The scene the factors are computed in (the target's estimate, occluders, lights, previous
    /// poses, sensor); its factor parameters are those the robot used, not the fitted ones.
    pub scene: Arc<Scene>,
}

/// A measurement log in memory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeasurementLog {
    pub measurements: Vec<LogMeasurement>,
}

fn coords(v: &Vec3, dims: usize) -> Vec<f64> {
    v.iter().take(dims).copied().collect()
}

fn view_json(v: &Viewpoint, dims: usize) -> Value {
    if dims == 2 {
        json!({ "position": coords(&v.position, 2), "heading": v.yaw })
    } else {
        json!({ "position": coords(&v.position, 3), "yaw": v.yaw, "pitch": v.pitch })
    }
}

impl LogMeasurement {
    /// The measurement line (without its newline).
    pub fn to_json(&self) -> Value {
        let d = self.scene.dims;
        let estimate = match &self.estimate {
            Estimate::Metric { position, covariance } => json!({
                "position": coords(position, d),
                "covariance": (0..d).map(|i| (0..d).map(|j| covariance[(i, j)]).collect::<Vec<f64>>()).collect::<Vec<_>>(),
            }),
            Estimate::Semantic { class_probs } => json!({ "class_probs": class_probs }),
        };
        let z = match &self.z {
            Observation::RangeBearing { range, bearing, elevation } if d == 2 => {
                let _ = elevation;
                json!({ "range": range, "bearing": bearing })
            }
            Observation::RangeBearing { range, bearing, elevation } => {
                json!({ "range": range, "bearing": bearing, "elevation": elevation })
            }
            Observation::Confidences(c) => json!({ "class_probs": c }),
        };
        let mut line = json!({
            "kind": "measurement",
            "task": self.task.name(),
            "scene": self.scene_id,
            "run": self.run,
            "step": self.step,
            "target": self.target,
            "view": view_json(&self.view, d),
            "estimate": estimate,
            "z": z,
        });
        match &self.truth {
            Some(Truth::Position(p)) => line["truth"] = json!({ "position": coords(p, d) }),
            Some(Truth::Class(c)) => line["truth"] = json!({ "class": c }),
            None => {}
        }
        line
    }
}

impl MeasurementLog {
    /// Writes the log as JSON Lines: the header, then each scene once (before its first
    /// measurement) and the measurements in order.
    pub fn write(&self, out: &mut impl Write) -> std::io::Result<()> {
        writeln!(out, "{}", json!({ "kind": "header", "format": LOG_FORMAT, "version": LOG_VERSION }))?;
        let mut written: HashMap<&str, ()> = HashMap::new();
        for m in &self.measurements {
            if written.insert(m.scene_id.as_str(), ()).is_none() {
                let scene: Value = serde_json::from_str(&m.scene.to_json()).map_err(std::io::Error::other)?;
                writeln!(out, "{}", json!({ "kind": "scene", "id": m.scene_id, "scene": scene }))?;
            }
            writeln!(out, "{}", m.to_json())?;
        }
        Ok(())
    }

    /// Writes the log to `path` (replacing it).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let file = std::fs::File::create(path).map_err(|e| PermapError::io(path, e))?;
        let mut w = std::io::BufWriter::new(file);
        self.write(&mut w).and_then(|()| w.flush()).map_err(|e| PermapError::io(path, e))
    }

    /// Reads the log at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<MeasurementLog> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| PermapError::io(path, e))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::read(std::io::BufReader::new(file), &path.display().to_string(), base)
    }

    /// Reads a log from `reader`; `source_name` names it in errors, `base_dir` resolves the map
    /// files of its scenes.
    pub fn read(reader: impl BufRead, source_name: &str, base_dir: &Path) -> Result<MeasurementLog> {
        let mut scenes: HashMap<String, Arc<Scene>> = HashMap::new();
        let mut measurements = Vec::new();
        let mut header = false;
        for (i, line) in reader.lines().enumerate() {
            let n = i + 1;
            let line = line.map_err(|e| PermapError::log(source_name, n, "(line)", format!("cannot be read: {e}")))?;
            if line.trim().is_empty() {
                continue;
            }
            let err = |field: &str, msg: String| PermapError::log(source_name, n, field, msg);
            let value: Value =
                serde_json::from_str(&line).map_err(|e| err("(line)", format!("is not JSON: {e}; expected one JSON object")))?;
            let kind = value.get("kind").and_then(Value::as_str).ok_or_else(|| {
                err("kind", "is missing or not a string; expected \"header\", \"scene\" or \"measurement\"".into())
            })?;
            if !header {
                if kind != "header" {
                    return Err(err("kind", format!("is {kind:?}; the first line of a log is its header (kind \"header\")")));
                }
                let raw: RawHeader = typed(&value).map_err(|(f, m)| err(&f, m))?;
                if raw.format != LOG_FORMAT {
                    return Err(err("format", format!("is {:?}; expected {LOG_FORMAT:?}", raw.format)));
                }
                if raw.version != LOG_VERSION {
                    return Err(err("version", format!("is {}; this reader reads version {LOG_VERSION}", raw.version)));
                }
                header = true;
                continue;
            }
            match kind {
                "scene" => {
                    let raw: RawScene = typed(&value).map_err(|(f, m)| err(&f, m))?;
                    let scene =
                        Scene::from_json_str_in(&raw.scene.to_string(), &format!("{source_name}: line {n}: scene"), base_dir)?;
                    if scenes.insert(raw.id.clone(), Arc::new(scene)).is_some() {
                        return Err(err("id", format!("{:?} is the id of an earlier scene line; ids are unique", raw.id)));
                    }
                }
                "measurement" => {
                    let raw: RawMeasurement = typed(&value).map_err(|(f, m)| err(&f, m))?;
                    let scene = scenes
                        .get(&raw.scene)
                        .cloned()
                        .ok_or_else(|| err("scene", format!("{:?} is not the id of a scene line above this one", raw.scene)))?;
                    measurements.push(raw.check(scene).map_err(|(f, m)| err(&f, m))?);
                }
                "header" => return Err(err("kind", "a second header; a log has one, on its first line".into())),
                other => return Err(err("kind", format!("is {other:?}; expected \"scene\" or \"measurement\""))),
            }
        }
        if !header {
            return Err(PermapError::log(source_name, 1, "(file)", "is empty; a log starts with its header line"));
        }
        Ok(MeasurementLog { measurements })
    }
}

/// A line's typed form, or the JSON path and message of its first bad field.
fn typed<T: for<'de> Deserialize<'de>>(value: &Value) -> std::result::Result<T, (String, String)> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        (if path == "." { "(line)".into() } else { path }, e.into_inner().to_string())
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    #[allow(dead_code)]
    kind: String,
    format: String,
    version: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    #[allow(dead_code)]
    kind: String,
    id: String,
    scene: Value,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawView {
    position: Vec<f64>,
    heading: Option<f64>,
    yaw: Option<f64>,
    pitch: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEstimate {
    position: Option<Vec<f64>>,
    covariance: Option<Vec<Vec<f64>>>,
    class_probs: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawZ {
    range: Option<f64>,
    bearing: Option<f64>,
    elevation: Option<f64>,
    class_probs: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTruth {
    position: Option<Vec<f64>>,
    class: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeasurement {
    #[allow(dead_code)]
    kind: String,
    task: String,
    scene: String,
    run: String,
    step: usize,
    target: usize,
    view: RawView,
    estimate: RawEstimate,
    z: RawZ,
    truth: Option<RawTruth>,
}

type Checked<T> = std::result::Result<T, (String, String)>;

fn bad<T>(field: &str, msg: impl Into<String>) -> Checked<T> {
    Err((field.to_string(), msg.into()))
}

fn vector(field: &str, v: &[f64], dims: usize) -> Checked<Vec3> {
    if v.len() != dims {
        return bad(field, format!("has {} components; the scene is {dims}D", v.len()));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return bad(&format!("{field}[{i}]"), "is not a finite number");
    }
    let mut out = Vec3::zeros();
    out.iter_mut().zip(v).for_each(|(o, x)| *o = *x);
    Ok(out)
}

fn finite(field: &str, v: Option<f64>) -> Checked<f64> {
    match v {
        None => bad(field, "is missing"),
        Some(x) if !x.is_finite() => bad(field, format!("is {x}; expected a finite number")),
        Some(x) => Ok(x),
    }
}

fn probabilities(field: &str, p: &[f64], classes: Option<usize>) -> Checked<Vec<f64>> {
    if p.len() < 2 {
        return bad(field, format!("has {} entries; expected one per class (at least 2)", p.len()));
    }
    if let Some(n) = classes
        && n != p.len()
    {
        return bad(field, format!("has {} entries; the scene's targets have {n} classes", p.len()));
    }
    if let Some(i) = p.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        return bad(&format!("{field}[{i}]"), format!("is {}; expected a probability >= 0", p[i]));
    }
    let sum: f64 = p.iter().sum();
    if (sum - 1.0).abs() > 1e-6 {
        return bad(field, format!("sums to {sum}; expected 1 (within 1e-6)"));
    }
    Ok(p.to_vec())
}

impl RawMeasurement {
    fn check(self, scene: Arc<Scene>) -> Checked<LogMeasurement> {
        let task: Task =
            self.task.parse().or_else(|_| bad("task", format!("is {:?}; expected \"metric\" or \"semantic\"", self.task)))?;
        let d = scene.dims;
        if self.target >= scene.targets.len() {
            return bad("target", format!("is {}; the scene has {} targets", self.target, scene.targets.len()));
        }
        let position = vector("view.position", &self.view.position, d)?;
        let view = if d == 2 {
            if self.view.yaw.is_some() || self.view.pitch.is_some() {
                return bad("view", "a 2D view gives its direction as \"heading\", not \"yaw\"/\"pitch\"");
            }
            Viewpoint { position, yaw: finite("view.heading", self.view.heading)?, pitch: 0.0 }
        } else {
            if self.view.heading.is_some() {
                return bad("view", "a 3D view gives its direction as \"yaw\" and \"pitch\", not \"heading\"");
            }
            Viewpoint { position, yaw: finite("view.yaw", self.view.yaw)?, pitch: finite("view.pitch", self.view.pitch)? }
        };
        let classes = scene.class_count();
        let (estimate, z, truth) = match task {
            Task::Metric => {
                if self.estimate.class_probs.is_some() || self.z.class_probs.is_some() {
                    return bad("estimate", "a metric measurement has no class_probs");
                }
                let Some(p) = &self.estimate.position else { return bad("estimate.position", "is missing") };
                let position = vector("estimate.position", p, d)?;
                let Some(rows) = &self.estimate.covariance else { return bad("estimate.covariance", "is missing") };
                if rows.len() != d || rows.iter().any(|r| r.len() != d) {
                    return bad("estimate.covariance", format!("is not {d}×{d}"));
                }
                let covariance = Matrix3::from_fn(|i, j| if i < d && j < d { rows[i][j] } else { 0.0 });
                if !crate::model::ekf::is_spd(&covariance, d) {
                    return bad("estimate.covariance", "is not symmetric positive definite");
                }
                let elevation = if d == 3 { finite("z.elevation", self.z.elevation)? } else { 0.0 };
                if d == 2 && self.z.elevation.is_some() {
                    return bad("z.elevation", "is given in a 2D scene");
                }
                // Any finite range: a Gaussian range noise may draw one below 0 (the simulator's does).
                let range = finite("z.range", self.z.range)?;
                let z = Observation::RangeBearing { range, bearing: finite("z.bearing", self.z.bearing)?, elevation };
                let truth = match self.truth {
                    None => None,
                    Some(RawTruth { class: Some(_), .. }) => {
                        return bad("truth.class", "a metric measurement's truth is a position");
                    }
                    Some(RawTruth { position: Some(p), .. }) => Some(Truth::Position(vector("truth.position", &p, d)?)),
                    Some(_) => return bad("truth.position", "is missing (leave truth out when it is unknown)"),
                };
                (Estimate::Metric { position, covariance }, z, truth)
            }
            Task::Semantic => {
                if self.estimate.position.is_some() || self.estimate.covariance.is_some() {
                    return bad("estimate", "a semantic measurement's estimate is its class_probs");
                }
                if self.z.range.is_some() || self.z.bearing.is_some() || self.z.elevation.is_some() {
                    return bad("z", "a semantic measurement is its class_probs");
                }
                let Some(b) = &self.estimate.class_probs else { return bad("estimate.class_probs", "is missing") };
                let belief = probabilities("estimate.class_probs", b, classes)?;
                let Some(c) = &self.z.class_probs else { return bad("z.class_probs", "is missing") };
                let z = probabilities("z.class_probs", c, Some(belief.len()))?;
                let truth = match self.truth {
                    None => None,
                    Some(RawTruth { position: Some(_), .. }) => {
                        return bad("truth.position", "a semantic measurement's truth is a class");
                    }
                    Some(RawTruth { class: Some(c), .. }) if c >= belief.len() => {
                        return bad("truth.class", format!("is {c}; there are {} classes", belief.len()));
                    }
                    Some(RawTruth { class: Some(c), .. }) => Some(Truth::Class(c)),
                    Some(_) => return bad("truth.class", "is missing (leave truth out when it is unknown)"),
                };
                (Estimate::Semantic { class_probs: belief }, Observation::Confidences(z), truth)
            }
        };
        Ok(LogMeasurement {
            task,
            run: self.run,
            step: self.step,
            target: self.target,
            view,
            estimate,
            z,
            truth,
            scene_id: self.scene,
            scene,
        })
    }
}
