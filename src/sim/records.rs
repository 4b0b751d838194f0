//! What an experiment produces: the per-step records, the end state of each run, and the summaries
//! of the final values; the outputs and plots read these.

use crate::scene::{Vec3, Viewpoint};
use crate::sim::config::{ExperimentConfig, Method};
use crate::sim::world::{TargetBelief, World};
use crate::stats::nees_interval;
use crate::vocab::Task;

/// The metrics of one (task, method, environment) after one step (step 0: the priors).
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    pub task: Task,
    pub method: Method,
    pub env: usize,
    pub step: usize,
    /// The robot's pose after the step.
    pub pose: Viewpoint,
    /// The planner's utility of the chosen view (0 at step 0).
    pub utility: f64,
    /// Targets in range and field of view at this step (measurement attempts).
    pub in_view: usize,
    /// Measurements fused.
    pub measured: usize,
    /// Attempts missed by the detector.
    pub missed: usize,
    /// Attempts on fully hidden targets.
    pub hidden: usize,
    /// Attempts affected by an occlusion (some part hidden).
    pub occlusion_hits: usize,
    /// Attempts affected by back-lighting.
    pub light_hits: usize,
    /// Mean Ψ over the fused measurements (1 when none).
    pub mean_psi: f64,
    /// Mean γ over the attempts (1 when none).
    pub mean_gamma: f64,
    /// Mean over the fused measurements of `γ² / Ψ`: the true noise variance over the one the
    /// method fused with (1: correctly modelled; above 1: over-confident). 1 when none.
    pub mean_noise_ratio: f64,
    /// Fused measurements whose true variance exceeds the fused one (`γ² > Ψ`).
    pub under_modelled: usize,
    /// Detections the estimator refused as a numerical failure (a singular innovation covariance,
    /// a belief that underflows): the estimate is left as it was and the run goes on.
    pub rejected: usize,
    /// Metric: NEES averaged over the targets.
    pub nees: Option<f64>,
    /// Metric: `sqrt(mean over targets of |x̂ − x|²)`.
    pub rmse: Option<f64>,
    /// Semantic: mean belief of the true class over the targets.
    pub confidence: Option<f64>,
    /// Semantic: fraction of targets whose true class strictly tops the belief.
    pub accuracy: Option<f64>,
    /// Targets measured (a measurement fused) at least once so far.
    pub seen: usize,
    /// Metres travelled so far.
    pub travelled: f64,
}

/// The end state of one run, for the environment picture.
#[derive(Clone, Debug, PartialEq)]
pub struct RunTrace {
    pub task: Task,
    pub method: Method,
    pub env: usize,
    /// Start pose, then the pose after each step.
    pub path: Vec<Viewpoint>,
    /// The polyline the robot travelled, from the start through every step's view: in a floor
    /// plan along the map's paths (through doors, around furniture), otherwise straight.
    pub route: Vec<Vec3>,
    /// The final beliefs.
    pub beliefs: Vec<TargetBelief>,
}

/// Final values of one method in one task.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodSummary {
    pub method: Method,
    /// Metric: the NEES at the last step, averaged over environments.
    pub final_nees: Option<f64>,
    pub final_rmse: Option<f64>,
    /// Semantic: the true-class confidence at the last step, averaged over environments.
    pub final_confidence: Option<f64>,
    pub final_accuracy: Option<f64>,
    /// The fraction of the targets measured at least once by the last step, averaged over
    /// environments.
    pub targets_seen: f64,
    /// Metres travelled by the last step, averaged over environments.
    pub path_length: f64,
    /// Measurement attempts affected by occlusion, over all environments and steps.
    pub occlusion_hits: u64,
    /// Measurement attempts affected by back-lighting, over all environments and steps.
    pub light_hits: u64,
}

/// The results of one task.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSummary {
    pub task: Task,
    pub methods: Vec<MethodSummary>,
    /// Metric: the two-sided 95% χ² interval of the average NEES over `envs × targets` errors.
    pub nees_interval: Option<(f64, f64)>,
}

/// What [`crate::sim::run_experiment`] returns (and writes as `summary.json`).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub tasks: Vec<TaskSummary>,
    pub config: serde_json::Value,
}

impl Summary {
    /// The summary of `task`, if it ran.
    pub fn task(&self, task: Task) -> Option<&TaskSummary> {
        self.tasks.iter().find(|t| t.task == task)
    }

    /// The JSON of `summary.json`: `{"metric": {"<Method>": {...}, "nees_interval": [lo, hi]},
    /// "semantic": {"<Method>": {...}}, "config": {...}}`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut root = serde_json::Map::new();
        for t in &self.tasks {
            let mut obj = serde_json::Map::new();
            for m in &t.methods {
                let v = match t.task {
                    Task::Metric => serde_json::json!({
                        "final_nees": m.final_nees, "final_rmse": m.final_rmse,
                        "targets_seen": m.targets_seen, "path_length": m.path_length,
                        "occlusion_hits": m.occlusion_hits, "light_hits": m.light_hits,
                    }),
                    Task::Semantic => serde_json::json!({
                        "final_confidence": m.final_confidence, "final_accuracy": m.final_accuracy,
                        "targets_seen": m.targets_seen, "path_length": m.path_length,
                        "occlusion_hits": m.occlusion_hits, "light_hits": m.light_hits,
                    }),
                };
                obj.insert(m.method.name().to_string(), v);
            }
            if let Some((lo, hi)) = t.nees_interval {
                obj.insert("nees_interval".into(), serde_json::json!([lo, hi]));
            }
            root.insert(t.task.name().into(), serde_json::Value::Object(obj));
        }
        root.insert("config".into(), self.config.clone());
        serde_json::Value::Object(root)
    }
}

/// Everything an experiment produced, before it is written.
#[derive(Clone, Debug)]
pub struct ExperimentResults {
    pub config: ExperimentConfig,
    pub worlds: Vec<World>,
    /// Ordered by task, method, environment, step.
    pub records: Vec<StepRecord>,
    /// One per (task, method) for environment 0.
    pub traces: Vec<RunTrace>,
    pub summary: Summary,
}

/// The mean of a metric over environments for every (task, method, step), in record order.
pub fn step_means(records: &[StepRecord], pick: impl Fn(&StepRecord) -> Option<f64>) -> Vec<(Task, Method, usize, f64)> {
    use std::collections::BTreeMap;
    let mut acc: BTreeMap<(u8, Method, usize), (f64, usize)> = BTreeMap::new();
    for r in records {
        if let Some(v) = pick(r) {
            let e = acc.entry((r.task as u8, r.method, r.step)).or_insert((0.0, 0));
            e.0 += v;
            e.1 += 1;
        }
    }
    acc.into_iter()
        .map(|((t, m, s), (sum, n))| (if t == Task::Metric as u8 { Task::Metric } else { Task::Semantic }, m, s, sum / n as f64))
        .collect()
}

/// The summary of `records`, which hold every environment of `config` in record order (task,
/// method, environment, step).
pub(crate) fn summarise(config: &ExperimentConfig, records: &[StepRecord]) -> Summary {
    let last = config.steps;
    let mut tasks = Vec::new();
    for task in config.task.tasks() {
        let mut methods = Vec::new();
        for &method in &config.methods {
            let mine: Vec<&StepRecord> = records.iter().filter(|r| r.task == task && r.method == method).collect();
            let finals: Vec<&&StepRecord> = mine.iter().filter(|r| r.step == last).collect();
            let mean = |f: &dyn Fn(&StepRecord) -> Option<f64>| -> Option<f64> {
                let v: Vec<f64> = finals.iter().filter_map(|r| f(r)).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            methods.push(MethodSummary {
                method,
                final_nees: mean(&|r| r.nees),
                final_rmse: mean(&|r| r.rmse),
                final_confidence: mean(&|r| r.confidence),
                final_accuracy: mean(&|r| r.accuracy),
                targets_seen: mean(&|r| Some(r.seen as f64 / config.world.targets as f64)).unwrap_or(0.0),
                path_length: mean(&|r| Some(r.travelled)).unwrap_or(0.0),
                occlusion_hits: mine.iter().map(|r| r.occlusion_hits as u64).sum(),
                light_hits: mine.iter().map(|r| r.light_hits as u64).sum(),
            });
        }
        let nees_interval = (task == Task::Metric).then(|| nees_interval(2, config.envs * config.world.targets, 0.95));
        tasks.push(TaskSummary { task, methods, nees_interval });
    }
    Summary { tasks, config: config.to_json() }
}
