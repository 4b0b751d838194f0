//! The experiment loop of the paper's "Simulated Experiments": for every task, method and
//! environment, plan a next best view, move there, measure every visible target with the ground
//! truth of [`crate::sim::truth`], fuse with the method's Ψ, and record the metrics.
//!
//! Pairing: every method sees the same environments and the same priors; the candidates of step
//! `s` in environment `e` are drawn from the seed `(seed, e, s)` and the noise of target `k` from
//! `(seed, task, e, s, k)`, so that the same measurement situation draws the same noise whatever the
//! method. Planning uses an [`Evaluator`] (by default `auto`, which runs the paper's per-step
//! problem of 100 candidates × 10 targets on the fast CPU path, in well under a millisecond) or,
//! with [`Planner::Reference`], the `f64` reference ([`gain::utilities`], [`gain::best`]). Either
//! way the outputs do not depend on the thread count.

use std::fmt;
use std::str::FromStr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::backend::{BackendChoice, Evaluator, Task};
use crate::categorical;
use crate::ekf::{Ekf, RangeBearing};
use crate::error::{PermapError, Result};
use crate::gain;
use crate::nbv;
use crate::reference;
use crate::scene::{FactorConfig, Scene, SensorConfig, Vec3, Viewpoint};
use crate::sim::stats::nees_interval;
use crate::sim::truth::{Detection, TruthModel};
use crate::sim::world::{TargetBelief, World, WorldConfig, mix_seed};

/// The paper's ablations: which factor families a method uses, in planning and in fusion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Ψ ≡ 1.
    Basic,
    Occlusions,
    Light,
    PreviousPoses,
    /// All three families.
    Complete,
}

impl Method {
    /// All methods, in the paper's order.
    pub const ALL: [Method; 5] = [Method::Basic, Method::Occlusions, Method::Light, Method::PreviousPoses, Method::Complete];

    /// The name used in files (`Basic`, `Occlusions`, `Light`, `PreviousPoses`, `Complete`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Basic => "Basic",
            Method::Occlusions => "Occlusions",
            Method::Light => "Light",
            Method::PreviousPoses => "PreviousPoses",
            Method::Complete => "Complete",
        }
    }

    /// The method's factor switches, with the paper's parameters (δ_o = 3, δ_l = 2, w_l = 3,
    /// δ_p = 3, σ_p = 0.1).
    pub fn factors(self) -> FactorConfig {
        let (o, l, p) = match self {
            Method::Basic => (false, false, false),
            Method::Occlusions => (true, false, false),
            Method::Light => (false, true, false),
            Method::PreviousPoses => (false, false, true),
            Method::Complete => (true, true, true),
        };
        FactorConfig::default().with_families(o, l, p)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = PermapError;
    /// Case-insensitive; `previous-poses`, `previous_poses` and `previousposes` all work.
    fn from_str(s: &str) -> Result<Method> {
        let key: String = s.chars().filter(|c| c.is_ascii_alphanumeric()).collect::<String>().to_ascii_lowercase();
        Method::ALL.into_iter().find(|m| m.name().to_ascii_lowercase() == key).ok_or_else(|| {
            PermapError::InvalidRequest(format!(
                "unknown method {s:?}; expected Basic, Occlusions, Light, PreviousPoses or Complete"
            ))
        })
    }
}

/// Which tasks to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TaskSelection {
    Metric,
    Semantic,
    #[default]
    All,
}

impl TaskSelection {
    /// The tasks selected, metric first.
    pub fn tasks(self) -> Vec<Task> {
        match self {
            TaskSelection::Metric => vec![Task::Metric],
            TaskSelection::Semantic => vec![Task::Semantic],
            TaskSelection::All => vec![Task::Metric, Task::Semantic],
        }
    }
}

impl FromStr for TaskSelection {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<TaskSelection> {
        match s.to_ascii_lowercase().as_str() {
            "metric" => Ok(TaskSelection::Metric),
            "semantic" => Ok(TaskSelection::Semantic),
            "all" => Ok(TaskSelection::All),
            other => Err(PermapError::InvalidRequest(format!("unknown task {other:?}; expected metric, semantic or all"))),
        }
    }
}

/// The name of a task in files.
pub fn task_name(task: Task) -> &'static str {
    match task {
        Task::Metric => "metric",
        Task::Semantic => "semantic",
    }
}

/// Which path computes the planner's utilities each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Planner {
    /// The `f64` reference ([`gain::utilities`] and [`gain::best`]).
    Reference,
    /// An [`Evaluator`] ([`Evaluator::best`]): under `auto` the paper's small per-step sets run on
    /// the fast CPU path.
    #[default]
    Auto,
    Cpu,
    Gpu,
}

impl Planner {
    /// The backend of an evaluator-based planner for sets of `candidates` (`None` for the
    /// reference). `auto` resolves to the fast CPU path below the evaluator's GPU crossover, so
    /// that no GPU context is opened only to go unused.
    fn backend(self, candidates: usize) -> Option<BackendChoice> {
        match self {
            Planner::Reference => None,
            Planner::Auto if candidates < crate::backend::AUTO_GPU_MIN_CANDIDATES => Some(BackendChoice::Cpu),
            Planner::Auto => Some(BackendChoice::Auto),
            Planner::Cpu => Some(BackendChoice::Cpu),
            Planner::Gpu => Some(BackendChoice::Gpu),
        }
    }

    /// How the planner is named in `summary.json`.
    pub fn describe(self) -> &'static str {
        match self {
            Planner::Reference => "next best view, f64 reference utility (gain::utilities), horizon 1",
            Planner::Auto => "next best view, Evaluator::best (auto), horizon 1",
            Planner::Cpu => "next best view, Evaluator::best (fast CPU path), horizon 1",
            Planner::Gpu => "next best view, Evaluator::best (GPU), horizon 1",
        }
    }
}

impl FromStr for Planner {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Planner> {
        match s.to_ascii_lowercase().as_str() {
            "reference" => Ok(Planner::Reference),
            "auto" => Ok(Planner::Auto),
            "cpu" => Ok(Planner::Cpu),
            "gpu" => Ok(Planner::Gpu),
            other => Err(PermapError::InvalidRequest(format!(
                "unknown planner backend {other:?}; expected auto, cpu, gpu or reference"
            ))),
        }
    }
}

/// Everything an experiment depends on (defaults: the paper's setup).
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentConfig {
    pub task: TaskSelection,
    /// Number of environments (paper: 50).
    pub envs: usize,
    /// Planning steps per run (paper: 50).
    pub steps: usize,
    pub seed: u64,
    pub methods: Vec<Method>,
    /// Candidates per step (paper: 100).
    pub candidates: usize,
    /// Travel budget per step, metres (paper: 2).
    pub budget: f64,
    /// Stand-off: a candidate closer than this to some target's estimate is not a viewpoint the
    /// robot may take (metres; the authors' simulator uses a 1 m minimum sensing range, the paper
    /// is silent). Without it the planner drives onto the targets, where the bearing information
    /// `1/(r² σ_b²)` explodes and the range-bearing EKF is inconsistent even with an exact noise
    /// model (measured: average NEES 83 after 50 steps with γ ≡ 1 and no stand-off).
    pub standoff: f64,
    pub world: WorldConfig,
    pub truth: TruthModel,
    /// The planner's sensor model (range 5 m, 69° field of view, σ_d = 0.3, σ_b = 0.1).
    pub sensor: SensorConfig,
    /// Standard deviation of the metric prior, per axis, metres: the prior mean is drawn from
    /// `N(truth, σ₀² I)` and the prior covariance is `σ₀² I` (a consistent prior).
    pub prior_sigma: f64,
    /// Write the PNG plots (feature `cli`).
    pub plots: bool,
    /// Which path computes the planner's utilities.
    pub planner: Planner,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            task: TaskSelection::All,
            envs: 50,
            steps: 50,
            seed: 0,
            methods: Method::ALL.to_vec(),
            candidates: 100,
            budget: 2.0,
            standoff: 1.0,
            world: WorldConfig::default(),
            truth: TruthModel::default(),
            sensor: SensorConfig::default(),
            prior_sigma: 0.5,
            plots: true,
            planner: Planner::default(),
        }
    }
}

impl ExperimentConfig {
    /// Rejects configurations that cannot run.
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(PermapError::InvalidRequest(m));
        if self.envs == 0 || self.steps == 0 || self.candidates == 0 {
            return bad("envs, steps and candidates must be at least 1".into());
        }
        if self.methods.is_empty() {
            return bad("no methods to run".into());
        }
        if !(self.budget.is_finite() && self.budget > 0.0) {
            return bad(format!("the budget {} is not a positive distance", self.budget));
        }
        if !(self.standoff.is_finite() && self.standoff >= 0.0) {
            return bad(format!("the stand-off {} is not a distance >= 0", self.standoff));
        }
        if !(self.prior_sigma.is_finite() && self.prior_sigma > 0.0) {
            return bad(format!("the prior sigma {} is not positive", self.prior_sigma));
        }
        if self.world.targets == 0 {
            return bad("an environment needs at least one target".into());
        }
        Ok(())
    }

    /// The configuration as JSON (the `config` member of `summary.json`).
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.sensor;
        serde_json::json!({
            "task": match self.task { TaskSelection::Metric => "metric", TaskSelection::Semantic => "semantic", TaskSelection::All => "all" },
            "envs": self.envs,
            "steps": self.steps,
            "seed": self.seed,
            "methods": self.methods.iter().map(|m| m.name()).collect::<Vec<_>>(),
            "candidates": self.candidates,
            "budget": self.budget,
            "standoff": self.standoff,
            "prior_sigma": self.prior_sigma,
            "world": self.world,
            "truth": self.truth,
            "sensor": {
                "range": s.range, "fov_deg": s.fov_deg, "sigma_range": s.sigma_range, "sigma_bearing": s.sigma_bearing,
                "confidence_near": s.confidence_near, "confidence_far": s.confidence_far,
            },
            "factors": { "delta_o": 3.0, "delta_l": 2.0, "w_l": 3.0, "delta_p": 3.0, "sigma_p": 0.1, "occlusion_width": "2*(r_target + r_occluder)" },
            "planner": self.planner.describe(),
        })
    }
}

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
}

/// The end state of one run, for the environment picture.
#[derive(Clone, Debug, PartialEq)]
pub struct RunTrace {
    pub task: Task,
    pub method: Method,
    pub env: usize,
    /// Start pose, then the pose after each step.
    pub path: Vec<Viewpoint>,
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

/// What [`run_experiment`] returns (and writes as `summary.json`).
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
                        "occlusion_hits": m.occlusion_hits, "light_hits": m.light_hits,
                    }),
                    Task::Semantic => serde_json::json!({
                        "final_confidence": m.final_confidence, "final_accuracy": m.final_accuracy,
                        "occlusion_hits": m.occlusion_hits, "light_hits": m.light_hits,
                    }),
                };
                obj.insert(m.method.name().to_string(), v);
            }
            if let Some((lo, hi)) = t.nees_interval {
                obj.insert("nees_interval".into(), serde_json::json!([lo, hi]));
            }
            root.insert(task_name(t.task).into(), serde_json::Value::Object(obj));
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

/// The progress callback: `(runs done, runs in all)`, a run being one (task, method, environment).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Runs the experiment in memory (environments in parallel; the result does not depend on the
/// thread count).
pub fn simulate(config: &ExperimentConfig, progress: Option<Progress<'_>>) -> Result<ExperimentResults> {
    config.check()?;
    // One evaluator per worker thread, made before any run starts (so that e.g. `gpu` without an
    // adapter fails at once): every run on a thread reuses its pipelines and buffers.
    let evaluators: Vec<Mutex<Evaluator>> = match config.planner.backend(config.candidates) {
        Some(choice) => {
            (0..rayon::current_num_threads()).map(|_| Evaluator::new(choice).map(Mutex::new)).collect::<Result<_>>()?
        }
        None => Vec::new(),
    };
    let worlds = World::generate_many(&config.world, config.seed, config.envs)?;
    let mut jobs = Vec::new();
    for task in config.task.tasks() {
        for &method in &config.methods {
            for env in 0..config.envs {
                jobs.push((task, method, env));
            }
        }
    }
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    if let Some(p) = progress {
        p(0, total);
    }
    let runs: Vec<(Vec<StepRecord>, RunTrace)> = jobs
        .par_iter()
        .map(|&(task, method, env)| {
            // Each worker thread locks only its own evaluator, so the lock is never contended.
            let slot = rayon::current_thread_index().unwrap_or(0) % evaluators.len().max(1);
            let mut evaluator = evaluators.get(slot).map(|m| m.lock().unwrap_or_else(|poisoned| poisoned.into_inner()));
            let out = run_one(config, &worlds[env], task, method, env, evaluator.as_deref_mut());
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            if let Some(p) = progress {
                p(n, total);
            }
            out
        })
        .collect::<Result<Vec<_>>>()?;
    let mut records = Vec::with_capacity(runs.len() * (config.steps + 1));
    let mut traces = Vec::new();
    for (recs, trace) in runs {
        records.extend(recs);
        if trace.env == 0 {
            traces.push(trace);
        }
    }
    let summary = summarise(config, &records);
    Ok(ExperimentResults { config: config.clone(), worlds, records, traces, summary })
}

/// Runs the experiment and writes `steps.csv`, `means.csv`, `summary.json` and (feature `cli`,
/// `config.plots`) the PNG plots into `out_dir` (created if missing).
pub fn run_experiment(config: &ExperimentConfig, out_dir: &std::path::Path, progress: Option<Progress<'_>>) -> Result<Summary> {
    let results = simulate(config, progress)?;
    crate::sim::output::write_all(&results, out_dir)?;
    Ok(results.summary)
}

/// One target's estimator.
enum Estimator {
    Metric(Ekf),
    Semantic(Vec<f64>),
}

fn run_one(
    config: &ExperimentConfig,
    world: &World,
    task: Task,
    method: Method,
    env: usize,
    mut evaluator: Option<&mut Evaluator>,
) -> Result<(Vec<StepRecord>, RunTrace)> {
    let sensor = config.sensor;
    let factors = method.factors();
    let n = world.targets.len();
    let s0 = config.prior_sigma;
    let prior_cov = Matrix3::from_fn(|i, j| if i == j && i < 2 { s0 * s0 } else { 0.0 });
    let mut estimators: Vec<Estimator> = (0..n)
        .map(|k| match task {
            Task::Metric => {
                // The same prior for every method (a paired comparison).
                let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(config.seed, &[PRIOR, env as u64, k as u64]));
                let dx: f64 = StandardNormal.sample(&mut rng);
                let dy: f64 = StandardNormal.sample(&mut rng);
                let mean = world.targets[k].position + Vec3::new(s0 * dx, s0 * dy, 0.0);
                Ekf::new(2, mean, prior_cov).map(Estimator::Metric)
            }
            Task::Semantic => Ok(Estimator::Semantic(vec![1.0 / world.classes as f64; world.classes])),
        })
        .collect::<Result<_>>()?;
    let mut pose = world.start;
    let mut path = vec![pose];
    let mut records = Vec::with_capacity(config.steps + 1);
    let blank = StepRecord {
        task,
        method,
        env,
        step: 0,
        pose,
        utility: 0.0,
        in_view: 0,
        measured: 0,
        missed: 0,
        hidden: 0,
        occlusion_hits: 0,
        light_hits: 0,
        mean_psi: 1.0,
        mean_gamma: 1.0,
        mean_noise_ratio: 1.0,
        under_modelled: 0,
        rejected: 0,
        nees: None,
        rmse: None,
        confidence: None,
        accuracy: None,
    };
    records.push(with_metrics(blank.clone(), world, &estimators));
    for step in 1..=config.steps {
        let scene = scene_for(world, &estimators, &path, factors, sensor);
        let cands = candidates(config, &scene, &pose, env, step);
        let (index, utility) = match evaluator.as_mut() {
            _ if cands.is_empty() => (usize::MAX, 0.0),
            Some(ev) => {
                let best = ev.best(&scene, &cands, task)?;
                (best.index, best.utility)
            }
            None => gain::best(&gain::utilities(&scene, &cands, task)).unwrap_or((usize::MAX, 0.0)),
        };
        // No feasible candidate (never seen in practice): stay and look again.
        let view = cands.get(index).copied().unwrap_or(pose);
        let mut rec = StepRecord { step, pose: view, utility, ..blank.clone() };
        let (mut psi_sum, mut gamma_sum, mut ratio_sum) = (0.0, 0.0, 0.0);
        for (k, est) in estimators.iter_mut().enumerate() {
            let mut rng =
                ChaCha8Rng::seed_from_u64(mix_seed(config.seed, &[NOISE, task as u64, env as u64, step as u64, k as u64]));
            let detection = match task {
                Task::Metric => match config.truth.measure_metric(world, &sensor, &view, k, &mut rng) {
                    Detection::Detected(z, c) => Detection::Detected(Measurement::Metric(z.range, z.bearing), c),
                    Detection::Missed(c) => Detection::Missed(c),
                    Detection::Hidden(c) => Detection::Hidden(c),
                    Detection::OutOfView => Detection::OutOfView,
                },
                Task::Semantic => match config.truth.measure_semantic(world, &sensor, &view, k, &mut rng) {
                    Detection::Detected(z, c) => Detection::Detected(Measurement::Semantic(z), c),
                    Detection::Missed(c) => Detection::Missed(c),
                    Detection::Hidden(c) => Detection::Hidden(c),
                    Detection::OutOfView => Detection::OutOfView,
                },
            };
            let Some(cond) = detection.conditions() else { continue };
            rec.in_view += 1;
            gamma_sum += cond.gamma;
            rec.occlusion_hits += cond.occluded() as usize;
            rec.light_hits += cond.lit() as usize;
            match detection {
                Detection::Hidden(_) => rec.hidden += 1,
                Detection::Missed(_) => rec.missed += 1,
                Detection::Detected(z, c) => {
                    // The method's Ψ at the view, in the scene it planned with (the previous poses
                    // exclude the view itself).
                    let psi = reference::psi(&scene, k, &view.position);
                    let fused = match (est, z) {
                        (Estimator::Metric(ekf), Measurement::Metric(range, bearing)) => {
                            ekf.update(&view, &RangeBearing { range, azimuth: bearing, elevation: 0.0 }, &sensor, psi)
                        }
                        (Estimator::Semantic(belief), Measurement::Semantic(z)) => {
                            categorical::fuse(belief, &z, 1.0 / psi).map(|posterior| *belief = posterior)
                        }
                        _ => unreachable!("the measurement kind follows the task"),
                    };
                    match fused {
                        Ok(()) => {}
                        Err(PermapError::Numerical(_)) => {
                            rec.rejected += 1;
                            continue;
                        }
                        Err(e) => return Err(e),
                    }
                    psi_sum += psi;
                    ratio_sum += c.gamma * c.gamma / psi;
                    rec.under_modelled += (c.gamma * c.gamma > psi * (1.0 + 1e-9)) as usize;
                    rec.measured += 1;
                }
                Detection::OutOfView => {}
            }
        }
        if rec.measured > 0 {
            rec.mean_psi = psi_sum / rec.measured as f64;
            rec.mean_noise_ratio = ratio_sum / rec.measured as f64;
        }
        if rec.in_view > 0 {
            rec.mean_gamma = gamma_sum / rec.in_view as f64;
        }
        records.push(with_metrics(rec, world, &estimators));
        pose = view;
        path.push(view);
    }
    let beliefs = beliefs_of(world, &estimators);
    Ok((records, RunTrace { task, method, env, path, beliefs }))
}

/// `config.candidates` candidates around `pose` ([`nbv::sample_candidates`]), keeping the stand-off
/// from every target estimate: drawn in rounds of 4× the count, the first feasible ones kept.
fn candidates(config: &ExperimentConfig, scene: &Scene, pose: &Viewpoint, env: usize, step: usize) -> Vec<Viewpoint> {
    let far_enough = |c: &Viewpoint| {
        scene.targets.iter().all(|t| {
            let d = t.position - c.position;
            d.x * d.x + d.y * d.y >= config.standoff * config.standoff
        })
    };
    let mut out = Vec::with_capacity(config.candidates);
    for round in 0..8u64 {
        let seed = mix_seed(config.seed, &[CANDIDATES, env as u64, step as u64, round]);
        let drawn = nbv::sample_candidates(scene, pose, config.budget, 4 * config.candidates, seed);
        out.extend(drawn.into_iter().filter(|c| far_enough(c)).take(config.candidates - out.len()));
        if out.len() == config.candidates {
            break;
        }
    }
    out
}

const PRIOR: u64 = 0x50_5249_4f52;
const CANDIDATES: u64 = 0x4341_4e44;
const NOISE: u64 = 0x4e_4f49_5345;

enum Measurement {
    Metric(f64, f64),
    Semantic(Vec<f64>),
}

fn beliefs_of(world: &World, estimators: &[Estimator]) -> Vec<TargetBelief> {
    estimators
        .iter()
        .zip(&world.targets)
        .map(|(e, t)| match e {
            Estimator::Metric(ekf) => TargetBelief { position: ekf.mean, covariance: ekf.covariance, class_probs: None },
            Estimator::Semantic(b) => TargetBelief {
                position: t.position,
                covariance: Matrix3::from_fn(|i, j| if i == j && i < 2 { 0.01 } else { 0.0 }),
                class_probs: Some(b.clone()),
            },
        })
        .collect()
}

fn scene_for(world: &World, estimators: &[Estimator], path: &[Viewpoint], factors: FactorConfig, sensor: SensorConfig) -> Scene {
    world.to_scene(&beliefs_of(world, estimators), path, factors, sensor)
}

/// The NEES `eᵀ P⁻¹ e` of a 2D estimate (the 2×2 block).
pub fn nees_2d(error: &Vec3, covariance: &Matrix3<f64>) -> f64 {
    let (a, b, c) = (covariance[(0, 0)], covariance[(0, 1)], covariance[(1, 1)]);
    let det = a * c - b * b;
    (c * error.x * error.x - 2.0 * b * error.x * error.y + a * error.y * error.y) / det
}

fn with_metrics(mut rec: StepRecord, world: &World, estimators: &[Estimator]) -> StepRecord {
    let n = estimators.len() as f64;
    match estimators.first() {
        Some(Estimator::Metric(_)) => {
            let (mut nees, mut sq) = (0.0, 0.0);
            for (e, t) in estimators.iter().zip(&world.targets) {
                if let Estimator::Metric(ekf) = e {
                    let err = ekf.mean - t.position;
                    nees += nees_2d(&err, &ekf.covariance);
                    sq += err.x * err.x + err.y * err.y;
                }
            }
            rec.nees = Some(nees / n);
            rec.rmse = Some((sq / n).sqrt());
        }
        Some(Estimator::Semantic(_)) => {
            let (mut conf, mut correct) = (0.0, 0.0);
            for (e, t) in estimators.iter().zip(&world.targets) {
                if let Estimator::Semantic(b) = e {
                    conf += b[t.class];
                    if b.iter().enumerate().all(|(c, &p)| c == t.class || p < b[t.class]) {
                        correct += 1.0;
                    }
                }
            }
            rec.confidence = Some(conf / n);
            rec.accuracy = Some(correct / n);
        }
        None => {}
    }
    rec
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

fn summarise(config: &ExperimentConfig, records: &[StepRecord]) -> Summary {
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
                occlusion_hits: mine.iter().map(|r| r.occlusion_hits as u64).sum(),
                light_hits: mine.iter().map(|r| r.light_hits as u64).sum(),
            });
        }
        let nees_interval = (task == Task::Metric).then(|| nees_interval(2, config.envs * config.world.targets, 0.95));
        tasks.push(TaskSummary { task, methods, nees_interval });
    }
    Summary { tasks, config: config.to_json() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        assert_eq!("previous-poses".parse::<Method>().unwrap(), Method::PreviousPoses);
        assert!("nothing".parse::<Method>().is_err());
    }

    #[test]
    fn basic_has_no_factors_and_complete_all() {
        let b = Method::Basic.factors();
        assert!(!b.occlusion.enabled && !b.light.enabled && !b.redundancy.enabled);
        let c = Method::Complete.factors();
        assert!(c.occlusion.enabled && c.light.enabled && c.redundancy.enabled);
    }

    #[test]
    fn nees_of_a_unit_error() {
        let p = Matrix3::from_diagonal(&Vec3::new(4.0, 1.0, 0.0));
        assert!((nees_2d(&Vec3::new(2.0, 1.0, 0.0), &p) - 2.0).abs() < 1e-12);
    }
}
