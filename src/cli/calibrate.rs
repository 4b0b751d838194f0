//! `permap calibrate`: fits the perceptual factors' parameters to a measurement log (its own, from
//! simulated training environments, or a robot's with `--log`) and writes a `factors` block.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use permap::calibrate::{FitOptions, MeasurementLog, fit_log};
use permap::model::EstimatorKind;
use permap::sim::{ExperimentConfig, WorldKind};
use permap::{BackendChoice, Task};

use crate::cli::common::evaluator;
use crate::cli::output;

/// The power of Ψ a fit may choose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PowerChoice {
    /// Try `R·Ψ` and `R·Ψ²` and keep the more likely.
    Auto,
    /// `R·Ψ` (the paper's).
    #[value(name = "1")]
    One,
    /// `R·Ψ²`.
    #[value(name = "2")]
    Two,
}

/// The objective a log is fitted by (MODEL.md "Calibrated factors").
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectiveChoice {
    /// Metric: errors with ground truth, else innovations; semantic: truth, else next.
    Auto,
    /// Metric: the measurement errors under R·Ψ^p (ground truth).
    Errors,
    /// Metric: the innovations under H P Hᵀ + R·Ψ^p (the logged estimates).
    Innovations,
    /// Metric: the truth under the posteriors of the estimator (--estimator) replayed with R·Ψ^p
    /// (ground truth).
    Filter,
    /// Semantic: the true class after the tempered fusion (ground truth).
    Truth,
    /// Semantic: the next measurement's top class after the tempered fusion.
    Next,
}

/// Arguments of `permap calibrate`.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The task whose factors to fit.
    #[arg(long, value_enum)]
    pub task: Task,
    /// Fit this log (JSON Lines, docs/design/LOG.md) instead of simulating one.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Simulated training environments (without --log): Complete's runs in them are logged.
    #[arg(long, default_value_t = 20)]
    pub envs: usize,
    /// The seed of the simulated environments (without --log) and of the hold-out split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Planning steps per simulated run.
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    /// The simulated environments' kind.
    #[arg(long, value_enum, default_value_t = WorldKind::Circles)]
    pub world: WorldKind,
    /// Fit without the log's ground truth (metric: the innovations; semantic: the next class).
    #[arg(long)]
    pub no_truth: bool,
    /// What the fit maximises.
    #[arg(long, value_enum, default_value_t = ObjectiveChoice::Auto)]
    pub objective: ObjectiveChoice,
    /// The metric task's measurement update: the one the simulated runs (without --log) fuse with,
    /// and the one --objective filter replays: iekf (the iterated EKF, the experiment's default),
    /// ekf (the paper's filter) or ukf (the unscented update).
    #[arg(long, default_value_t = EstimatorKind::default())]
    pub estimator: EstimatorKind,
    /// Whether Ψ scales the variance (1), the standard deviation (2), or the fit chooses (auto).
    #[arg(long, value_enum, default_value_t = PowerChoice::Auto)]
    pub psi_power: PowerChoice,
    /// The level of the profile-likelihood intervals.
    #[arg(long, default_value_t = 0.95)]
    pub level: f64,
    /// The share of (run, target) groups held out for the consistency check.
    #[arg(long, default_value_t = 0.2)]
    pub held_out: f64,
    /// Where to write the fit (JSON: `task`, the `factors` block, `fit`).
    #[arg(long)]
    pub out: PathBuf,
    /// The evaluator that checks the fit's ln Ψ at the start and at the optimum (the fit itself
    /// reads each measurement's reduced geometry); `none` skips the check.
    #[arg(long, value_enum, default_value_t = CheckBackend::Auto)]
    pub backend: CheckBackend,
}

/// The evaluator that checks a fit's ln Ψ, or none.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CheckBackend {
    Auto,
    Gpu,
    Cpu,
    Reference,
    None,
}

impl CheckBackend {
    fn choice(self) -> Option<BackendChoice> {
        match self {
            CheckBackend::Auto => Some(BackendChoice::Auto),
            CheckBackend::Gpu => Some(BackendChoice::Gpu),
            CheckBackend::Cpu => Some(BackendChoice::Cpu),
            CheckBackend::Reference => Some(BackendChoice::Reference),
            CheckBackend::None => None,
        }
    }
}

/// `permap calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<()> {
    output::check_output_file(&args.out, "--out", &["json"])?;
    if !(args.held_out >= 0.0 && args.held_out < 1.0) {
        bail!("--held-out {} is not in [0, 1)", args.held_out);
    }
    let start = std::time::Instant::now();
    let mut log = match &args.log {
        Some(path) => MeasurementLog::load(path)?,
        None => {
            let config = ExperimentConfig {
                steps: args.steps,
                world_kind: args.world,
                plots: false,
                estimator: args.estimator,
                ..ExperimentConfig::default()
            };
            config.check()?;
            permap::sim::training_log(&config, args.task, args.envs, args.seed)?
        }
    };
    if args.no_truth {
        log.measurements.iter_mut().for_each(|m| m.truth = None);
    }
    let powers = match args.psi_power {
        PowerChoice::Auto => [true, true],
        PowerChoice::One => [true, false],
        PowerChoice::Two => [false, true],
    };
    let options = FitOptions {
        level: args.level,
        held_out: args.held_out,
        seed: args.seed,
        intervals: true,
        powers,
        estimator: args.estimator,
    };
    use permap::calibrate::Objective;
    let objective = match args.objective {
        ObjectiveChoice::Auto => None,
        ObjectiveChoice::Errors => Some(Objective::MetricErrors),
        ObjectiveChoice::Innovations => Some(Objective::MetricInnovations),
        ObjectiveChoice::Filter => Some(Objective::MetricFilter),
        ObjectiveChoice::Truth => Some(Objective::SemanticTruth),
        ObjectiveChoice::Next => Some(Objective::SemanticNext),
    };
    let mut fit = match objective {
        None => fit_log(&log, args.task, &options)?,
        Some(o) => permap::calibrate::fit_log_with(&log, args.task, o, &options)?,
    };
    if let Some(choice) = args.backend.choice() {
        let mut ev = evaluator(choice)?;
        fit.evaluator = Some(permap::calibrate::check_with_evaluator(&log, &fit, &mut ev)?);
    }
    let text = serde_json::to_string_pretty(&fit.to_json())? + "\n";
    output::write_text(&args.out, &text)?;
    println!(
        "calibrate: {} task, {} measurements ({} held out), psi_power {} ({:.1} s)\n  objective: {}{}",
        args.task,
        fit.train + fit.held_out,
        fit.held_out,
        fit.factors.psi_power,
        start.elapsed().as_secs_f64(),
        fit.objective.describe(),
        fit.estimator.map(|k| format!(" (estimator {k})")).unwrap_or_default()
    );
    for p in &fit.parameters {
        let end = |v: f64, b: bool| if b { format!("{v:.3} (bound)") } else { format!("{v:.3}") };
        println!(
            "  {:<18} {:>8.3}  {:.0}% interval [{}, {}]",
            p.name,
            p.value,
            100.0 * fit.level,
            end(p.interval.0, p.at_bound.0),
            end(p.interval.1, p.at_bound.1)
        );
    }
    println!("  log-likelihood (training): paper's factors {:.1}, fitted {:.1}", fit.log_likelihood.0, fit.log_likelihood.1);
    println!(
        "  log-likelihood (held out):  paper's factors {:.1}, fitted {:.1}",
        fit.held_out_log_likelihood.0, fit.held_out_log_likelihood.1
    );
    if let Some((b, a, (lo, hi))) = fit.held_out_nis {
        println!(
            "  held-out average NIS: paper's factors {b:.3}, fitted {a:.3} ({:.0}% interval [{lo:.3}, {hi:.3}])",
            100.0 * fit.level
        );
    }
    if let Some(c) = &fit.evaluator {
        println!(
            "  ln Ψ through the evaluator ({}): {} measurements in {} scenes, worst relative difference {:.1e} at the start \
             and {:.1e} at the fit ({} and {} beyond 1e-4); log-likelihood at the fit {:.3} (reduced) / {:.3} (evaluator)",
            c.path,
            c.measurements,
            c.scenes,
            c.at_start.worst_rel_error,
            c.at_fit.worst_rel_error,
            c.at_start.beyond_tolerance,
            c.at_fit.beyond_tolerance,
            c.at_fit.log_likelihood.0,
            c.at_fit.log_likelihood.1
        );
        println!(
            "  time per ln Ψ(θ) of every measurement: reduced geometry {:.1} µs, evaluator {:.1} ms",
            1e6 * c.seconds_reduced,
            1e3 * c.seconds_evaluator
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
