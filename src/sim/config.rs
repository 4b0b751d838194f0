//! What an experiment is configured by: the methods (the paper's ablations), the tasks, the path
//! that computes the planner's utilities, and the experiment's settings.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};
use crate::model::EstimatorKind;
use crate::scene::{FactorConfig, SensorConfig};
use crate::sim::building::FloorPlanConfig;
use crate::sim::truth::TruthModel;
use crate::sim::world::WorldConfig;
use crate::vocab::{BackendChoice, Task};

/// The paper's ablations, and the map's visibility factor alone and with them: which factor
/// families a method uses, in planning and in fusion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Ψ ≡ 1.
    Basic,
    Occlusions,
    Light,
    PreviousPoses,
    /// The visibility factor of the scene's map alone (MAPS.md); needs a map (`--world maps`).
    Visibility,
    /// The paper's three families.
    Complete,
    /// The paper's three families and the visibility factor; needs a map (`--world maps`).
    CompleteVisibility,
    /// The paper's three families with parameters (and the power of Ψ) fitted by `permap
    /// calibrate` on training environments disjoint from the evaluated ones
    /// ([`ExperimentConfig::calibration`]); opt-in, not in the default methods.
    Calibrated,
}

impl Method {
    /// The paper's five methods, in its order (the default on the circle worlds).
    pub const ALL: [Method; 5] = [Method::Basic, Method::Occlusions, Method::Light, Method::PreviousPoses, Method::Complete];

    /// The default methods on the floor-plan worlds (`--world maps`).
    pub const MAPS: [Method; 4] = [Method::Basic, Method::Visibility, Method::Complete, Method::CompleteVisibility];

    /// Every method.
    pub const EVERY: [Method; 8] = [
        Method::Basic,
        Method::Occlusions,
        Method::Light,
        Method::PreviousPoses,
        Method::Visibility,
        Method::Complete,
        Method::CompleteVisibility,
        Method::Calibrated,
    ];

    /// The name used in files (`Basic`, `Occlusions`, `Light`, `PreviousPoses`, `Visibility`,
    /// `Complete`, `CompleteVisibility`, `Calibrated`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Basic => "Basic",
            Method::Occlusions => "Occlusions",
            Method::Light => "Light",
            Method::PreviousPoses => "PreviousPoses",
            Method::Visibility => "Visibility",
            Method::Complete => "Complete",
            Method::CompleteVisibility => "CompleteVisibility",
            Method::Calibrated => "Calibrated",
        }
    }

    /// Whether the method uses the visibility factor, which needs the scene's map.
    pub fn uses_map(self) -> bool {
        matches!(self, Method::Visibility | Method::CompleteVisibility)
    }

    /// The method's factor switches, with the paper's parameters (δ_o = 3, δ_l = 2, w_l = 3,
    /// δ_p = 3, σ_p = 0.1) and MAPS.md's for visibility (δ_v = 3, K = 8 rays). `Calibrated` gets
    /// Complete's here; its fitted ones come from [`ExperimentConfig::factors_for`].
    pub fn factors(self) -> FactorConfig {
        let (o, l, p) = match self {
            Method::Basic | Method::Visibility => (false, false, false),
            Method::Occlusions => (true, false, false),
            Method::Light => (false, true, false),
            Method::PreviousPoses => (false, false, true),
            Method::Complete | Method::CompleteVisibility | Method::Calibrated => (true, true, true),
        };
        let mut f = FactorConfig::default().with_families(o, l, p);
        f.visibility.enabled = self.uses_map();
        f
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
        Method::EVERY.into_iter().find(|m| m.name().to_ascii_lowercase() == key).ok_or_else(|| {
            PermapError::InvalidRequest(format!(
                "unknown method {s:?}; expected Basic, Occlusions, Light, PreviousPoses, Visibility, Complete, CompleteVisibility or Calibrated"
            ))
        })
    }
}

/// Which random environments an experiment runs in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum WorldKind {
    /// The paper's: disc occluders in an open square.
    #[default]
    Circles,
    /// Floor plans: rooms, walls with doors and furniture, with their occupancy map.
    Maps,
}

impl WorldKind {
    pub const ALL: [WorldKind; 2] = [WorldKind::Circles, WorldKind::Maps];

    /// The name the command line, `summary.json` and [`FromStr`] use.
    pub fn name(self) -> &'static str {
        match self {
            WorldKind::Circles => "circles",
            WorldKind::Maps => "maps",
        }
    }

    /// The methods an experiment in these worlds runs unless told.
    pub fn default_methods(self) -> Vec<Method> {
        match self {
            WorldKind::Circles => Method::ALL.to_vec(),
            WorldKind::Maps => Method::MAPS.to_vec(),
        }
    }
}

impl FromStr for WorldKind {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<WorldKind> {
        crate::vocab::parse_named(&WorldKind::ALL, WorldKind::name, s, "world")
    }
}

/// Which tasks to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum TaskSelection {
    Metric,
    Semantic,
    #[default]
    All,
}

impl TaskSelection {
    /// Every selection.
    pub const ALL: [TaskSelection; 3] = [TaskSelection::Metric, TaskSelection::Semantic, TaskSelection::All];

    /// The name the command line, `summary.json` and [`FromStr`] use.
    pub fn name(self) -> &'static str {
        match self {
            TaskSelection::Metric => "metric",
            TaskSelection::Semantic => "semantic",
            TaskSelection::All => "all",
        }
    }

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
        crate::vocab::parse_named(&TaskSelection::ALL, TaskSelection::name, s, "task")
    }
}

/// The evaluator that computes the planner's utilities for sets of `candidates`: `auto` resolves
/// to the fast CPU path below the evaluator's GPU crossover, so that no GPU context is opened only
/// to go unused.
pub(crate) fn planner_backend(backend: BackendChoice, candidates: usize) -> BackendChoice {
    match backend {
        BackendChoice::Auto if candidates < crate::eval::AUTO_GPU_MIN_CANDIDATES => BackendChoice::Cpu,
        other => other,
    }
}

/// How the planner of `backend` is named in `summary.json`.
fn planner_description(backend: BackendChoice) -> &'static str {
    match backend {
        BackendChoice::Reference => "next best view, f64 reference utility (gain::utilities), horizon 1",
        BackendChoice::Auto => "next best view, Evaluator::best (auto), horizon 1",
        BackendChoice::Cpu => "next best view, Evaluator::best (fast CPU path), horizon 1",
        BackendChoice::Gpu => "next best view, Evaluator::best (GPU), horizon 1",
    }
}

/// How the `Calibrated` method gets its factors: given (`permap experiment --factors`), or fitted
/// by maximum likelihood (`crate::calibrate`) to the ground-truth log of the runs `views` names
/// (the paper's five methods' by default) in `train_envs` training environments. Those are drawn like the evaluated ones but from the seed
/// [`Calibration::training_seed`] of the run's seed, a stream of its own, so that no evaluated
/// environment is trained on.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub train_envs: usize,
    /// The metric task's objective (default: the measurement errors, the training log having
    /// ground truth).
    pub metric_objective: crate::calibrate::Objective,
    /// The semantic task's objective (default: the true class).
    pub semantic_objective: crate::calibrate::Objective,
    /// The metric task's factors, if given.
    pub metric: Option<FactorConfig>,
    /// The semantic task's factors, if given.
    pub semantic: Option<FactorConfig>,
    /// The training runs a fit is made on (default [`TrainingViews::Methods`]).
    pub views: TrainingViews,
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            train_envs: 20,
            metric_objective: crate::calibrate::Objective::MetricErrors,
            semantic_objective: crate::calibrate::Objective::SemanticTruth,
            metric: None,
            semantic: None,
            views: TrainingViews::Methods,
        }
    }
}

impl Calibration {
    /// The seed the training environments are drawn from: `mix_seed(seed, ["TRAINING"])`, so
    /// training environment `e` is `world_seed(training_seed(seed), e)` where evaluated environment
    /// `e` is `world_seed(seed, e)`.
    pub fn training_seed(seed: u64) -> u64 {
        crate::seeds::mix_seed(seed, &[0x5452_4149_4e49_4e47])
    }

    /// The given factors of `task`.
    pub fn given(&self, task: Task) -> Option<FactorConfig> {
        match task {
            Task::Metric => self.metric,
            Task::Semantic => self.semantic,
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
    /// The kind of environment: the paper's circles (default) or floor plans.
    pub world_kind: WorldKind,
    /// The environment generator's parameters (for floor plans: the side, targets, lights and
    /// classes; its occluder fields are not used).
    pub world: WorldConfig,
    /// The floor-plan generator's parameters (`world_kind = Maps` only).
    pub floorplan: FloorPlanConfig,
    pub truth: TruthModel,
    /// The planner's sensor model (range 5 m, 69° field of view, σ_d = 0.3, σ_b = 0.1), and the
    /// simulated sensor's range, field of view and minimum range (`min_range`, 1 m: a target closer
    /// than it is not measured, and the planner takes no view that close to a target's estimate;
    /// the authors' simulator has the same 1 m, the paper is silent). Without a minimum range the
    /// planner drives onto the targets, where the bearing information `1/(r² σ_b²)` explodes and
    /// the range-bearing EKF is inconsistent even with an exact noise model (measured: average NEES
    /// 83 after 50 steps with γ ≡ 1 and none).
    pub sensor: SensorConfig,
    /// Standard deviation of the metric prior, per axis, metres: the prior mean is drawn from
    /// `N(truth, σ₀² I)` and the prior covariance is `σ₀² I` (a consistent prior).
    pub prior_sigma: f64,
    /// Write the PNG plots (feature `cli`).
    pub plots: bool,
    /// Which evaluator computes the planner's utilities ([`crate::Evaluator::best`]; under `auto`
    /// the paper's small per-step sets run on the fast CPU path).
    pub backend: BackendChoice,
    /// The `Calibrated` method's factors (used only when it runs).
    pub calibration: Calibration,
    /// The metric task's measurement update (every method's; MODEL.md "Estimators").
    pub estimator: EstimatorKind,
    /// The iterated EKF's optional guards (MODEL.md "Estimators"; both off by default): the
    /// consistency gate's probability and the minimum range guard.
    pub iekf_consistency_gate: Option<f64>,
    pub iekf_min_range_guard: bool,
    /// A diagnostic: the metric task fuses each measurement with the simulator's exact noise
    /// (`R = diag(σ_d², σ_b²)·γ²` of [`TruthModel`]) instead of the method's `R·Ψ`, so that only
    /// the estimator's own approximation is left to make it inconsistent. Planning still uses Ψ.
    pub exact_noise: bool,
    /// The planner's horizon and search (default: horizon 1, the paper's next best view); above
    /// horizon 1 the tree of [`crate::planner::tree`] over the experiment's candidates.
    pub planner: crate::planner::HorizonOptions,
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
            world_kind: WorldKind::default(),
            world: WorldConfig::default(),
            floorplan: FloorPlanConfig::default(),
            truth: TruthModel::default(),
            sensor: SensorConfig::default(),
            prior_sigma: 0.5,
            plots: true,
            backend: BackendChoice::default(),
            calibration: Calibration::default(),
            estimator: EstimatorKind::default(),
            iekf_consistency_gate: None,
            iekf_min_range_guard: false,
            exact_noise: false,
            planner: crate::planner::HorizonOptions::default(),
        }
    }
}

impl ExperimentConfig {
    /// How the planner is named in `summary.json` and the run's summary line.
    pub fn planner_description(&self) -> String {
        let flat = planner_description(self.backend);
        match self.planner.horizon {
            1 => flat.to_string(),
            h => {
                flat.replace("horizon 1", &format!("horizon {h} ({} tree search, its first view executed)", self.planner.search))
            }
        }
    }

    /// The factors `method` runs `task` with: Calibrated's given ones, or the method's own.
    pub fn factors_for(&self, method: Method, task: Task) -> FactorConfig {
        match (method, self.calibration.given(task)) {
            (Method::Calibrated, Some(f)) => f,
            _ => method.factors(),
        }
    }

    /// The configuration as JSON (the `config` member of `summary.json`).
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.sensor;
        let mut json = serde_json::json!({
            "task": self.task.name(),
            "envs": self.envs,
            "steps": self.steps,
            "seed": self.seed,
            "methods": self.methods.iter().map(|m| m.name()).collect::<Vec<_>>(),
            "candidates": self.candidates,
            "budget": self.budget,
            "prior_sigma": self.prior_sigma,
            "world": self.world,
            "truth": self.truth,
            "sensor": {
                "range": s.range, "min_range": s.min_range, "fov_deg": s.fov_deg, "sigma_range": s.sigma_range, "sigma_bearing": s.sigma_bearing,
                "confidence_near": s.confidence_near, "confidence_far": s.confidence_far,
            },
            "factors": { "delta_o": 3.0, "delta_l": 2.0, "w_l": 3.0, "delta_p": 3.0, "sigma_p": 0.1, "occlusion_width": "2*(r_target + r_occluder)" },
            "planner": self.planner_description(),
        });
        json["world_kind"] = self.world_kind.name().into();
        json["estimator"] = self.estimator.name().into();
        if let Some(p) = self.iekf_consistency_gate {
            json["iekf_consistency_gate"] = p.into();
        }
        if self.iekf_min_range_guard {
            json["iekf_min_range_guard"] = true.into();
        }
        if self.exact_noise {
            json["fusion_noise"] = "exact: the simulator's diag(sigma_range^2, sigma_bearing^2)*gamma^2 (a diagnostic)".into();
        }
        if self.planner.horizon > 1 {
            json["horizon_planner"] = self.planner.to_json();
        }
        if self.methods.contains(&Method::Calibrated) {
            let mut c = serde_json::json!({
                "train_envs": self.calibration.train_envs,
                "training_seed": Calibration::training_seed(self.seed),
                "gathered_by": self.calibration.views.describe(),
                "metric_objective": self.calibration.metric_objective.describe(),
                "semantic_objective": self.calibration.semantic_objective.describe(),
            });
            for task in self.task.tasks() {
                if let Some(f) = self.calibration.given(task) {
                    c[task.name()] = crate::calibrate::factors_block(&f);
                }
            }
            json["calibration"] = c;
        }
        if self.world_kind == WorldKind::Maps {
            // The floor plans use neither the disc occluders nor their radii.
            if let Some(world) = json["world"].as_object_mut() {
                world.remove("occluders");
                world.remove("occluder_radius");
            }
            json["floorplan"] = serde_json::to_value(self.floorplan).unwrap_or_default();
            json["factors"]["delta_v"] = 3.0.into();
            json["factors"]["visibility_rays"] = 8.into();
            json["factors"]["occluders"] = "discs covering each wall and furniture block (floorplan.disc_pitch)".into();
        }
        json
    }
}

/// Which runs in the training environments the `Calibrated` method's factors are fitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainingViews {
    /// Complete's.
    Complete,
    /// The paper's five methods' (Basic, Occlusions, Light, PreviousPoses, Complete): views that
    /// ignore each factor or weigh it, Basic's among them close to previous poses and inside the
    /// parabolas. The default: at 50 environments × 50 steps over seeds 0-3, 101 and 202 its
    /// Calibrated had the lowest median final NEES of the three (2.25, Complete's views 2.43,
    /// two refit rounds 2.70) and a confidence and accuracy no lower than Complete's on every seed
    /// (docs/experiments.md).
    Methods,
    /// Complete's, then this many rounds of: plan with the current fit (the `Calibrated` method)
    /// in the training environments, add its runs to the log, and fit again.
    Refit(usize),
}

impl TrainingViews {
    pub fn describe(self) -> String {
        match self {
            TrainingViews::Complete => "Complete".into(),
            TrainingViews::Methods => "Basic, Occlusions, Light, PreviousPoses, Complete".into(),
            TrainingViews::Refit(n) => format!("Complete, then {n} round(s) of Calibrated with the current fit, refitted on all"),
        }
    }
}
