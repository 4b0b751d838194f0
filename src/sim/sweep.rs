//! Experiments split by environment: a part runs a range of the environments
//! ([`crate::sim::simulate_envs`]), travels between processes or machines as JSON
//! ([`ExperimentPart::to_json`]), and [`merge`] joins parts that cover every environment into the
//! results of one run, the summary recomputed from the per-environment records in the order one
//! run keeps them, so that the merged results equal those of [`crate::sim::simulate`] exactly.

use std::ops::Range;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::error::{PermapError, Result};
use crate::scene::{Vec3, Viewpoint};
use crate::sim::config::{ExperimentConfig, Method};
use crate::sim::environments::environment;
use crate::sim::records::{ExperimentResults, RunTrace, StepRecord, summarise};
use crate::sim::world::{TargetBelief, World};
use crate::vocab::Task;

/// The runs of environments `envs` of an experiment, for every task and method of its
/// configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentPart {
    /// The whole experiment's configuration (`envs` is the number of environments of all parts).
    pub config: ExperimentConfig,
    /// The environments this part ran.
    pub envs: Range<usize>,
    /// `worlds[i]` is environment `envs.start + i`.
    pub worlds: Vec<World>,
    /// Ordered by task, method, environment, step.
    pub records: Vec<StepRecord>,
    /// The end states of environment 0's runs, if this part holds environment 0.
    pub traces: Vec<RunTrace>,
}

/// The tag of the part JSON, checked when it is read.
const FORMAT: &str = "permap experiment part";
const VERSION: u32 = 1;

fn invalid(message: String) -> PermapError {
    PermapError::InvalidRequest(message)
}

/// Refuses a range of environments that is empty or reaches past `total`.
pub(crate) fn check_env_range(envs: &Range<usize>, total: usize) -> Result<()> {
    if envs.start >= envs.end || envs.end > total {
        return Err(invalid(format!(
            "environments {}..{}: expected a non-empty range within 0..{total} (the experiment's environments)",
            envs.start, envs.end
        )));
    }
    Ok(())
}

/// Where a record sorts in one run's order: task, method (in the configuration's order),
/// environment, step.
fn record_key(
    config: &ExperimentConfig,
    task: Task,
    method: Method,
    env: usize,
    step: usize,
) -> Option<(usize, usize, usize, usize)> {
    let t = config.task.tasks().iter().position(|&x| x == task)?;
    let m = config.methods.iter().position(|&x| x == method)?;
    Some((t, m, env, step))
}

/// The configuration compared between parts: whether plots are drawn does not change a run.
fn comparable(config: &ExperimentConfig) -> ExperimentConfig {
    ExperimentConfig { plots: false, ..config.clone() }
}

/// How many records a part of `envs` environments holds.
fn expected_records(config: &ExperimentConfig, envs: usize) -> usize {
    config.task.tasks().len() * config.methods.len() * envs * (config.steps + 1)
}

/// Joins parts that together cover every environment of their (common) configuration exactly
/// once, in any order, into the results of one run. Errors name a missing or repeated range of
/// environments, or the part whose configuration differs.
pub fn merge(mut parts: Vec<ExperimentPart>) -> Result<ExperimentResults> {
    let Some(first) = parts.first() else {
        return Err(invalid("no experiment parts to merge".into()));
    };
    let config = first.config.clone();
    for p in &parts {
        if comparable(&p.config) != comparable(&config) {
            return Err(invalid(format!(
                "the part of environments {}..{} was run with another configuration than the part of environments {}..{}",
                p.envs.start, p.envs.end, first.envs.start, first.envs.end
            )));
        }
        if p.records.len() != expected_records(&config, p.envs.len()) || p.worlds.len() != p.envs.len() {
            return Err(invalid(format!(
                "the part of environments {}..{} holds {} records and {} environments; expected {} and {}",
                p.envs.start,
                p.envs.end,
                p.records.len(),
                p.worlds.len(),
                expected_records(&config, p.envs.len()),
                p.envs.len()
            )));
        }
    }
    parts.sort_by_key(|p| p.envs.start);
    let mut next = 0;
    for p in &parts {
        if p.envs.start > next {
            return Err(invalid(format!("environments {next}..{} are in no part", p.envs.start)));
        }
        if p.envs.start < next {
            return Err(invalid(format!("environments {}..{} are in more than one part", p.envs.start, next.min(p.envs.end))));
        }
        next = p.envs.end;
    }
    if next != config.envs {
        return Err(invalid(format!("environments {next}..{} are in no part", config.envs)));
    }
    let mut worlds = Vec::with_capacity(config.envs);
    let mut records = Vec::with_capacity(expected_records(&config, config.envs));
    let mut traces = Vec::new();
    for p in parts {
        worlds.extend(p.worlds);
        records.extend(p.records);
        traces.extend(p.traces.into_iter().filter(|t| t.env == 0));
    }
    let key = |r: &StepRecord| record_key(&config, r.task, r.method, r.env, r.step);
    if let Some(r) = records.iter().find(|r| key(r).is_none_or(|(_, _, e, s)| !(e < config.envs && s <= config.steps))) {
        return Err(invalid(format!(
            "a record of task {}, method {}, environment {}, step {} does not belong to this experiment",
            r.task.name(),
            r.method.name(),
            r.env,
            r.step
        )));
    }
    records.sort_by_key(key);
    if let Some(w) = records.windows(2).find(|w| key(&w[0]) == key(&w[1])) {
        let r = &w[0];
        return Err(invalid(format!(
            "the record of task {}, method {}, environment {}, step {} is in the parts twice",
            r.task.name(),
            r.method.name(),
            r.env,
            r.step
        )));
    }
    traces.sort_by_key(|t| record_key(&config, t.task, t.method, t.env, 0));
    let summary = summarise(&config, &records);
    Ok(ExperimentResults { config, worlds, records, traces, summary })
}

/// An `f64` carried as its bit pattern, so that every value (NaN and infinities too) survives the
/// JSON exactly.
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(transparent)]
struct Bits(u64);

impl From<f64> for Bits {
    fn from(v: f64) -> Bits {
        Bits(v.to_bits())
    }
}

impl From<Bits> for f64 {
    fn from(b: Bits) -> f64 {
        f64::from_bits(b.0)
    }
}

fn pose_bits(v: &Viewpoint) -> [Bits; 5] {
    [v.position.x, v.position.y, v.position.z, v.yaw, v.pitch].map(Bits::from)
}

fn pose_of(b: &[Bits; 5]) -> Viewpoint {
    let [x, y, z, yaw, pitch] = b.map(f64::from);
    Viewpoint { position: Vec3::new(x, y, z), yaw, pitch }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireRecord {
    task: String,
    method: String,
    env: usize,
    step: usize,
    /// x, y, z, yaw, pitch.
    pose: [Bits; 5],
    utility: Bits,
    in_view: usize,
    measured: usize,
    missed: usize,
    hidden: usize,
    occlusion_hits: usize,
    light_hits: usize,
    mean_psi: Bits,
    mean_gamma: Bits,
    mean_noise_ratio: Bits,
    under_modelled: usize,
    rejected: usize,
    nees: Option<Bits>,
    rmse: Option<Bits>,
    confidence: Option<Bits>,
    accuracy: Option<Bits>,
    seen: usize,
    travelled: Bits,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireBelief {
    position: [Bits; 3],
    /// Row-major 3×3.
    covariance: [Bits; 9],
    class_probs: Option<Vec<Bits>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireTrace {
    task: String,
    method: String,
    env: usize,
    path: Vec<[Bits; 5]>,
    route: Vec<[Bits; 3]>,
    beliefs: Vec<WireBelief>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WirePart {
    format: String,
    version: u32,
    config: serde_json::Value,
    envs: [usize; 2],
    records: Vec<WireRecord>,
    traces: Vec<WireTrace>,
}

fn wire_record(r: &StepRecord) -> WireRecord {
    let opt = |v: Option<f64>| v.map(Bits::from);
    WireRecord {
        task: r.task.name().into(),
        method: r.method.name().into(),
        env: r.env,
        step: r.step,
        pose: pose_bits(&r.pose),
        utility: r.utility.into(),
        in_view: r.in_view,
        measured: r.measured,
        missed: r.missed,
        hidden: r.hidden,
        occlusion_hits: r.occlusion_hits,
        light_hits: r.light_hits,
        mean_psi: r.mean_psi.into(),
        mean_gamma: r.mean_gamma.into(),
        mean_noise_ratio: r.mean_noise_ratio.into(),
        under_modelled: r.under_modelled,
        rejected: r.rejected,
        nees: opt(r.nees),
        rmse: opt(r.rmse),
        confidence: opt(r.confidence),
        accuracy: opt(r.accuracy),
        seen: r.seen,
        travelled: r.travelled.into(),
    }
}

fn record_of(w: &WireRecord) -> Result<StepRecord> {
    let opt = |v: Option<Bits>| v.map(f64::from);
    Ok(StepRecord {
        task: w.task.parse()?,
        method: w.method.parse()?,
        env: w.env,
        step: w.step,
        pose: pose_of(&w.pose),
        utility: w.utility.into(),
        in_view: w.in_view,
        measured: w.measured,
        missed: w.missed,
        hidden: w.hidden,
        occlusion_hits: w.occlusion_hits,
        light_hits: w.light_hits,
        mean_psi: w.mean_psi.into(),
        mean_gamma: w.mean_gamma.into(),
        mean_noise_ratio: w.mean_noise_ratio.into(),
        under_modelled: w.under_modelled,
        rejected: w.rejected,
        nees: opt(w.nees),
        rmse: opt(w.rmse),
        confidence: opt(w.confidence),
        accuracy: opt(w.accuracy),
        seen: w.seen,
        travelled: w.travelled.into(),
    })
}

fn wire_trace(t: &RunTrace) -> WireTrace {
    WireTrace {
        task: t.task.name().into(),
        method: t.method.name().into(),
        env: t.env,
        path: t.path.iter().map(pose_bits).collect(),
        route: t.route.iter().map(|p| [p.x, p.y, p.z].map(Bits::from)).collect(),
        beliefs: t
            .beliefs
            .iter()
            .map(|b| WireBelief {
                position: [b.position.x, b.position.y, b.position.z].map(Bits::from),
                covariance: std::array::from_fn(|i| b.covariance[(i / 3, i % 3)].into()),
                class_probs: b.class_probs.as_ref().map(|p| p.iter().map(|&v| v.into()).collect()),
            })
            .collect(),
    }
}

fn trace_of(w: &WireTrace) -> Result<RunTrace> {
    Ok(RunTrace {
        task: w.task.parse()?,
        method: w.method.parse()?,
        env: w.env,
        path: w.path.iter().map(pose_of).collect(),
        route: w.route.iter().map(|p| Vec3::new(p[0].into(), p[1].into(), p[2].into())).collect(),
        beliefs: w
            .beliefs
            .iter()
            .map(|b| {
                let [x, y, z] = b.position.map(f64::from);
                TargetBelief {
                    position: Vec3::new(x, y, z),
                    covariance: Matrix3::from_fn(|i, j| b.covariance[i * 3 + j].into()),
                    class_probs: b.class_probs.as_ref().map(|p| p.iter().map(|&v| v.into()).collect()),
                }
            })
            .collect(),
    })
}

/// The first member of `config` (a JSON object) whose value differs in `other`, for errors.
fn first_difference(config: &serde_json::Value, other: &serde_json::Value) -> String {
    match (config.as_object(), other.as_object()) {
        (Some(a), Some(b)) => a
            .iter()
            .find(|(k, v)| b.get(*k) != Some(v))
            .map(|(k, v)| format!("config.{k} is {v} here and {} in the part", b.get(k).unwrap_or(&serde_json::Value::Null)))
            .or_else(|| b.keys().find(|k| !a.contains_key(*k)).map(|k| format!("the part has config.{k}, unknown here")))
            .unwrap_or_else(|| "the configurations differ".into()),
        _ => "the part's config is not an object".into(),
    }
}

impl ExperimentPart {
    /// The part as JSON: the configuration (as `summary.json` has it, to check it when read), the
    /// range of environments, and every record and end state, with each number as its `f64` bit
    /// pattern so that it is read back exactly. The environments themselves are drawn again from
    /// the configuration when it is read.
    pub fn to_json(&self) -> String {
        let part = WirePart {
            format: FORMAT.into(),
            version: VERSION,
            config: self.config.to_json(),
            envs: [self.envs.start, self.envs.end],
            records: self.records.iter().map(wire_record).collect(),
            traces: self.traces.iter().map(wire_trace).collect(),
        };
        serde_json::to_string(&part).expect("a part serialises")
    }

    /// Reads a part written by [`ExperimentPart::to_json`] for the experiment `config` (which
    /// must be the one it was run with; the error names the first setting that differs).
    pub fn from_json(config: &ExperimentConfig, text: &str) -> Result<ExperimentPart> {
        let mut de = serde_json::Deserializer::from_str(text);
        let wire: WirePart = serde_path_to_error::deserialize(&mut de)
            .map_err(|e| invalid(format!("experiment part: {}: {}", e.path(), e.inner())))?;
        if wire.format != FORMAT || wire.version != VERSION {
            return Err(invalid(format!(
                "experiment part: format {:?} version {}; expected {FORMAT:?} version {VERSION}",
                wire.format, wire.version
            )));
        }
        config.check()?;
        let ours = config.to_json();
        if wire.config != ours {
            return Err(invalid(format!(
                "experiment part: run with another configuration: {}",
                first_difference(&ours, &wire.config)
            )));
        }
        let envs = wire.envs[0]..wire.envs[1];
        check_env_range(&envs, config.envs).map_err(|e| invalid(format!("experiment part: {e}")))?;
        let records = wire.records.iter().map(record_of).collect::<Result<Vec<_>>>()?;
        if records.len() != expected_records(config, envs.len()) {
            return Err(invalid(format!(
                "experiment part: {} records for environments {}..{}; expected {}",
                records.len(),
                envs.start,
                envs.end,
                expected_records(config, envs.len())
            )));
        }
        if let Some(r) = records.iter().find(|r| !envs.contains(&r.env)) {
            return Err(invalid(format!(
                "experiment part: a record of environment {} in the part of environments {}..{}",
                r.env, envs.start, envs.end
            )));
        }
        let traces = wire.traces.iter().map(trace_of).collect::<Result<Vec<_>>>()?;
        let worlds = envs.clone().map(|e| environment(config, e)).collect::<Result<Vec<_>>>()?;
        Ok(ExperimentPart { config: config.clone(), envs, worlds, records, traces })
    }
}
