//! `permap experiment`: the paper's simulated experiments (crate::sim), with a progress bar on a
//! terminal.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use permap::BackendChoice;
use permap::model::EstimatorKind;
use permap::sim::{ExperimentConfig, Method, MethodSummary, Summary, TaskSelection, WorldKind};

use crate::cli::output;

/// Arguments of `permap experiment`.
#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Which tasks to run.
    #[arg(long, value_enum, default_value_t = TaskSelection::All)]
    pub task: TaskSelection,
    /// The environments: circles (the paper's: 10 × 10 m, 10 targets, 10 disc occluders, 2 lights)
    /// or maps (10 × 10 m floor plans: rooms, walls with doors, furniture, 10 targets, 2 lights, and
    /// their 5 cm occupancy map).
    #[arg(long, value_enum, default_value_t = WorldKind::Circles)]
    pub world: WorldKind,
    /// Number of random environments.
    #[arg(long, default_value_t = 50)]
    pub envs: usize,
    /// Planning steps per run.
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    /// The seed of the environments and of every random stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The methods, comma-separated: Basic, Occlusions, Light, PreviousPoses, Complete, Calibrated
    /// (factors fitted on --train-envs training environments, or read from --factors), and with
    /// --world maps also Visibility and CompleteVisibility (default: the paper's five on circles;
    /// Basic, Visibility, Complete, CompleteVisibility on maps).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Candidates per planning step.
    #[arg(long, default_value_t = 100)]
    pub candidates: usize,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Which path computes the planner's utilities: auto (a GPU for large candidate sets, else the
    /// fast CPU path: the paper's 100 candidates run on the CPU), gpu, cpu, or the f64 reference.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// The folder to write steps.csv, means.csv, summary.json and the plots into.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the measurement log of every run (JSON Lines, docs/design/LOG.md) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// The Calibrated method's factors from a `permap calibrate` output (its task) or a scene
    /// (every task): repeat it for the metric and the semantic file. A task without one is fitted.
    #[arg(long)]
    pub factors: Vec<PathBuf>,
    /// The number of training environments the Calibrated method is fitted on (their seed stream
    /// is derived from --seed and disjoint from the evaluated environments').
    #[arg(long, default_value_t = 20)]
    pub train_envs: usize,
    /// The objective the Calibrated method's metric factors are fitted by: errors (the default:
    /// the measurement errors, with ground truth), innovations or filter (the run's --estimator replayed).
    #[arg(long, value_enum, default_value_t = MetricObjective::Errors)]
    pub calibrate_metric: MetricObjective,
    /// The metric task's measurement update: iekf (the iterated EKF, the default), ekf (the
    /// paper's filter) or ukf (the unscented update).
    #[arg(long, default_value_t = EstimatorKind::default())]
    pub estimator: EstimatorKind,
    /// The iterated EKF's consistency gate: take the EKF's step where 2 J at the posterior mode is
    /// above the chi-square quantile at this probability (in (0, 1); off without it).
    #[arg(long, value_name = "P")]
    pub iekf_gate: Option<f64>,
    /// The iterated EKF's minimum range guard: take the EKF's step where the posterior mode is
    /// nearer the view than the sensor's minimum range.
    #[arg(long)]
    pub iekf_min_range_guard: bool,
    /// A diagnostic: fuse metric measurements with the simulator's exact noise (its variances
    /// times gamma squared) instead of R·Psi, leaving only the estimator's own error.
    #[arg(long)]
    pub exact_noise: bool,
    /// The planner's horizon and search (the rollouts' seeds come from --seed).
    #[command(flatten)]
    pub horizon: crate::cli::plan_horizon::HorizonArgs,
    /// The training runs the Calibrated method is fitted on: methods (the paper's five methods',
    /// the default: measured best of the three, docs/experiments.md), complete (Complete's) or
    /// refit (Complete's, then rounds of Calibrated with the current fit, refitted on all;
    /// --refit-rounds).
    #[arg(long, value_enum, default_value_t = CalibrationViews::Methods)]
    pub calibration_views: CalibrationViews,
    /// Rounds of plan-and-refit with --calibration-views refit.
    #[arg(long, default_value_t = 2)]
    pub refit_rounds: usize,
}

/// The training runs of `--calibration-views` (MODEL.md "Calibrated factors").
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CalibrationViews {
    Complete,
    Methods,
    Refit,
}

/// The metric objectives of `--calibrate-metric` (MODEL.md "Calibrated factors").
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MetricObjective {
    Errors,
    Innovations,
    Filter,
}

impl ExperimentArgs {
    /// The simulator's configuration for these arguments (checked).
    pub fn config(&self) -> Result<ExperimentConfig> {
        let methods = if self.methods.is_empty() {
            self.world.default_methods()
        } else {
            self.methods
                .iter()
                .map(|m| m.trim().parse::<Method>().map_err(|e| anyhow::anyhow!("--methods: {e}")))
                .collect::<Result<Vec<_>>>()?
        };
        if let Some(p) = self.iekf_gate.filter(|p| !(*p > 0.0 && *p < 1.0)) {
            anyhow::bail!("--iekf-gate: {p}; expected a probability strictly between 0 and 1");
        }
        use permap::calibrate::Objective;
        let metric_objective = match self.calibrate_metric {
            MetricObjective::Innovations => Objective::MetricInnovations,
            MetricObjective::Errors => Objective::MetricErrors,
            MetricObjective::Filter => Objective::MetricFilter,
        };
        let views = match self.calibration_views {
            CalibrationViews::Complete => permap::sim::TrainingViews::Complete,
            CalibrationViews::Methods => permap::sim::TrainingViews::Methods,
            CalibrationViews::Refit => permap::sim::TrainingViews::Refit(self.refit_rounds),
        };
        let mut calibration =
            permap::sim::Calibration { train_envs: self.train_envs, metric_objective, views, ..Default::default() };
        for path in &self.factors {
            let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
            let (task, f) = permap::calibrate::parse_factors(&text, &path.display().to_string())?;
            if matches!(task, None | Some(permap::Task::Metric)) {
                calibration.metric = Some(f);
            }
            if matches!(task, None | Some(permap::Task::Semantic)) {
                calibration.semantic = Some(f);
            }
        }
        let config = ExperimentConfig {
            calibration,
            task: self.task,
            envs: self.envs,
            steps: self.steps,
            seed: self.seed,
            methods,
            world_kind: self.world,
            candidates: self.candidates,
            plots: !self.no_plots,
            backend: self.backend,
            estimator: self.estimator,
            iekf_consistency_gate: self.iekf_gate,
            iekf_min_range_guard: self.iekf_min_range_guard,
            exact_noise: self.exact_noise,
            planner: self.horizon.options(0)?,
            ..ExperimentConfig::default()
        };
        config.check()?;
        Ok(config)
    }
}

/// Runs a checked configuration into `out` (a progress bar on a terminal when `show_progress`).
/// The files are written into a temporary folder next to `out` and moved in once all are
/// complete, so a failure leaves no half-written file in `out`.
pub fn run_config(config: &ExperimentConfig, out: &Path, show_progress: bool) -> Result<Summary> {
    run_config_logged(config, out, show_progress, None)
}

/// [`run_config`], and with `log` the measurement log of every run written (atomically) to it.
pub fn run_config_logged(config: &ExperimentConfig, out: &Path, show_progress: bool, log: Option<&Path>) -> Result<Summary> {
    output::check_output_dir(out)?;
    let simulate = |progress: Option<permap::sim::Progress<'_>>| -> Result<(permap::sim::ExperimentResults, Option<Vec<u8>>)> {
        let (part, logged) = permap::sim::simulate_envs_logged(config, 0..config.envs, progress, log.is_some())?;
        let bytes = match log {
            Some(_) => {
                let mut bytes = Vec::new();
                logged.write(&mut bytes)?;
                Some(bytes)
            }
            None => None,
        };
        Ok((permap::sim::merge(vec![part])?, bytes))
    };
    let results = if show_progress && std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs, {elapsed} (eta {eta})")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar.set_message("experiment");
        let update = |done: usize, total: usize| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        };
        let r = simulate(Some(&update));
        bar.finish_and_clear();
        r?
    } else {
        simulate(None)?
    };
    let (results, log_bytes) = results;
    let staging = output::staging_dir(out)?;
    let written = permap::sim::write_all(&results, &staging);
    let moved = written.map_err(anyhow::Error::from).and_then(|()| output::move_contents(&staging, out));
    let _ = std::fs::remove_dir_all(&staging);
    moved?;
    if let (Some(path), Some(bytes)) = (log, log_bytes) {
        output::write_atomic(path, &bytes)?;
    }
    Ok(results.summary)
}

/// The final values as a table, one line per (task, method).
pub fn summary_table(summary: &Summary) -> String {
    let mut s = String::new();
    let f = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
    // The method column: 14 wide, or the longest name.
    let w = summary.tasks.iter().flat_map(|t| &t.methods).map(|m| m.method.name().len()).max().unwrap_or(0).max(14);
    for t in &summary.tasks {
        // The heading, and the names and final values of the task's two metrics.
        type Finals = fn(&MethodSummary) -> [Option<f64>; 2];
        let (heading, names, finals): (String, [&str; 2], Finals) = match t.task {
            permap::Task::Metric => (
                format!(
                    "metric{}",
                    t.nees_interval.map(|(lo, hi)| format!(" (95% NEES interval [{lo:.3}, {hi:.3}])")).unwrap_or_default()
                ),
                ["NEES", "RMSE"],
                |m| [m.final_nees, m.final_rmse],
            ),
            permap::Task::Semantic => ("semantic".into(), ["confidence", "accuracy"], |m| [m.final_confidence, m.final_accuracy]),
        };
        let [a, b] = names;
        s.push_str(&format!(
            "{heading}\n  {:<w$} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
            "method", a, b, "occl.hits", "light hits", "seen", "path (m)"
        ));
        for m in &t.methods {
            let [x, y] = finals(m);
            s.push_str(&format!(
                "  {:<w$} {:>10} {:>10} {:>10} {:>10} {:>10.3} {:>10.1}\n",
                m.method.name(),
                f(x),
                f(y),
                m.occlusion_hits,
                m.light_hits,
                m.targets_seen,
                m.path_length
            ));
        }
    }
    s
}

/// `permap experiment`.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    let config = args.config()?;
    output::check_output_dir(&args.out)?;
    if let Some(log) = &args.log {
        output::check_output_file(log, "--log", &["jsonl"])?;
    }
    let start = std::time::Instant::now();
    let summary = run_config_logged(&config, &args.out, true, args.log.as_deref())?;
    println!(
        "experiment: {} environments{} × {} steps × {} methods, seed {} ({:.1} s; planner: {})",
        config.envs,
        if config.world_kind == WorldKind::Maps { " (floor plans)" } else { "" },
        config.steps,
        config.methods.len(),
        config.seed,
        start.elapsed().as_secs_f64(),
        config.planner_description()
    );
    print!("{}", summary_table(&summary));
    println!("wrote {}", args.out.display());
    Ok(())
}
