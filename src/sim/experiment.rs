//! The experiment loop of the paper's "Simulated Experiments": for every task, method and
//! environment, plan a next best view, move there, measure every visible target with the ground
//! truth of [`crate::sim::truth`], fuse with the method's Ψ, and record the metrics.
//!
//! Pairing: every method sees the same environments and the same priors; the candidates of step
//! `s` in environment `e` are drawn from the seed `(seed, e, s)` and the noise of target `k` from
//! `(seed, task, e, s, k)`, so that the same measurement situation draws the same noise whatever the
//! method. Planning uses an [`Evaluator`] (by default `auto`, which runs the paper's per-step
//! problem of 100 candidates × 10 targets on the fast CPU path; `reference` runs the `f64` model).
//! The outputs do not depend on the thread count.

use std::ops::Range;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::calibrate::{Estimate, LogMeasurement, MeasurementLog, Observation, Truth};
use crate::error::{PermapError, Result};
use crate::eval::Evaluator;
use crate::model::categorical;
use crate::model::ekf::{Ekf, RangeBearing};
use crate::model::factors;
use crate::scene::{FactorConfig, Scene, SensorConfig, Vec3, Viewpoint};
use crate::seeds::mix_seed;
use crate::sim::config::{ExperimentConfig, Method, TaskSelection, planner_backend};
use crate::sim::environments::environment;
use crate::sim::moves::candidate_moves;
use crate::sim::records::{ExperimentResults, RunTrace, StepRecord, Summary};
use crate::sim::sweep::{ExperimentPart, check_env_range, merge};
use crate::sim::truth::Detection;
use crate::sim::world::{TargetBelief, World};
use crate::vocab::Task;

/// The progress callback: `(runs done, runs in all)`, a run being one (task, method, environment).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Runs the experiment in memory (environments in parallel; the result does not depend on the
/// thread count).
pub fn simulate(config: &ExperimentConfig, progress: Option<Progress<'_>>) -> Result<ExperimentResults> {
    merge(vec![simulate_envs(config, 0..config.envs, progress)?])
}

/// Runs environments `envs` (indices into `0..config.envs`) of the experiment: the same runs, with
/// the same random streams, as those environments get in [`simulate`], so that [`merge`] of parts
/// covering every environment equals one run.
pub fn simulate_envs(config: &ExperimentConfig, envs: Range<usize>, progress: Option<Progress<'_>>) -> Result<ExperimentPart> {
    simulate_envs_logged(config, envs, progress, false).map(|(part, _)| part)
}

/// [`simulate_envs`], and with `log` the measurement log of every run (LOG.md; in run order, each
/// measurement with the scene its method planned that step with and the ground truth). A
/// `Calibrated` method without given factors is first fitted ([`calibrate_config`]).
pub fn simulate_envs_logged(
    config: &ExperimentConfig,
    envs: Range<usize>,
    progress: Option<Progress<'_>>,
    log: bool,
) -> Result<(ExperimentPart, MeasurementLog)> {
    config.check()?;
    check_env_range(&envs, config.envs)?;
    let resolved = calibrate_config(config)?;
    let config = &resolved;
    // One evaluator per worker thread, made before any run starts (so that e.g. `gpu` without an
    // adapter fails at once): every run on a thread reuses its pipelines and buffers.
    let choice = planner_backend(config.backend, config.candidates);
    let evaluators: Vec<Mutex<Evaluator>> =
        (0..rayon::current_num_threads()).map(|_| Evaluator::new(choice).map(Mutex::new)).collect::<Result<_>>()?;
    let worlds = envs.clone().map(|e| environment(config, e)).collect::<Result<Vec<_>>>()?;
    let mut jobs = Vec::new();
    for task in config.task.tasks() {
        for &method in &config.methods {
            for env in envs.clone() {
                jobs.push((task, method, env));
            }
        }
    }
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    if let Some(p) = progress {
        p(0, total);
    }
    let runs: Vec<(Vec<StepRecord>, RunTrace, Vec<LogMeasurement>)> = jobs
        .par_iter()
        .map(|&(task, method, env)| {
            // Each worker thread locks only its own evaluator, so the lock is never contended.
            let slot = rayon::current_thread_index().unwrap_or(0) % evaluators.len();
            let mut evaluator = evaluators[slot].lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            let out = run_one(config, &worlds[env - envs.start], task, method, env, &mut evaluator, log);
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            if let Some(p) = progress {
                p(n, total);
            }
            out
        })
        .collect::<Result<Vec<_>>>()?;
    let mut records = Vec::with_capacity(runs.len() * (config.steps + 1));
    let mut traces = Vec::new();
    let mut measurements = Vec::new();
    for (recs, trace, logged) in runs {
        records.extend(recs);
        measurements.extend(logged);
        if trace.env == 0 {
            traces.push(trace);
        }
    }
    Ok((ExperimentPart { config: config.clone(), envs, worlds, records, traces }, MeasurementLog { measurements }))
}

/// The measurement log of Complete's runs of `task` in `envs` environments drawn from `seed`
/// (with ground truth), the rest of the experiment as `config`.
pub fn training_log(config: &ExperimentConfig, task: Task, envs: usize, seed: u64) -> Result<MeasurementLog> {
    let train = ExperimentConfig {
        task: match task {
            Task::Metric => TaskSelection::Metric,
            Task::Semantic => TaskSelection::Semantic,
        },
        envs,
        seed,
        methods: vec![Method::Complete],
        plots: false,
        ..config.clone()
    };
    simulate_envs_logged(&train, 0..envs, None, true).map(|(_, log)| log)
}

/// `config` with the `Calibrated` method's factors fitted for every task that has none given: on
/// the log of the runs its `calibration.views` name in `calibration.train_envs` environments from
/// [`crate::sim::Calibration::training_seed`] (disjoint from the evaluated ones), by the
/// calibration's objective, without intervals (`training_views`). Unchanged when Calibrated does
/// not run.
pub fn calibrate_config(config: &ExperimentConfig) -> Result<ExperimentConfig> {
    let mut out = config.clone();
    if !config.methods.contains(&Method::Calibrated) {
        return Ok(out);
    }
    for task in config.task.tasks() {
        if config.calibration.given(task).is_some() {
            continue;
        }
        let run_logged = |c: &ExperimentConfig| simulate_envs_logged(c, 0..c.envs, None, true).map(|(_, log)| log);
        let f = crate::sim::training_views::fitted_factors(&run_logged, config, task)?;
        match task {
            Task::Metric => out.calibration.metric = Some(f),
            Task::Semantic => out.calibration.semantic = Some(f),
        }
    }
    Ok(out)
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
    evaluator: &mut Evaluator,
    log: bool,
) -> Result<(Vec<StepRecord>, RunTrace, Vec<LogMeasurement>)> {
    let sensor = config.sensor;
    let factors = config.factors_for(method, task);
    let mut logged = Vec::new();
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
    let mut seen = vec![false; n];
    let mut travelled = 0.0;
    let mut route = vec![pose.position];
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
        seen: 0,
        travelled: 0.0,
    };
    records.push(with_metrics(blank.clone(), world, &estimators));
    for step in 1..=config.steps {
        let scene = scene_for(world, &estimators, &path, factors, sensor);
        // The chosen move (its view and the path there), or none: stay and look again.
        let (chosen, utility) = if config.planner.horizon > 1 {
            let draw = |scene: &Scene, pose: &Viewpoint, node: u64| candidate_moves(config, world, scene, pose, env, step, node);
            crate::sim::horizon::next_view(config, &draw, &scene, &pose, env, step, evaluator, task)?
                .map_or((None, 0.0), |(m, u)| (Some(m), u))
        } else {
            let moves = candidate_moves(config, world, &scene, &pose, env, step, 0);
            if moves.is_empty() {
                (None, 0.0) // no feasible candidate (never seen in practice)
            } else {
                let views: Vec<Viewpoint> = moves.iter().map(|m| m.view).collect();
                let best = evaluator.best(&scene, &views, task)?;
                (moves.into_iter().nth(best.index), best.utility)
            }
        };
        let view = chosen.as_ref().map_or(pose, |m| m.view);
        if let Some(m) = &chosen {
            travelled += crate::scene::geodesic::path_length(&m.path);
            route.extend(m.path.iter().skip(1).copied());
        }
        let mut rec = StepRecord { step, pose: view, utility, travelled, ..blank.clone() };
        let logged_scene = log.then(|| std::sync::Arc::new(scene.clone()));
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
                    let psi = factors::psi(&scene, k, &view.position);
                    if let Some(logged_scene) = &logged_scene {
                        logged.push(log_entry(logged_scene, world, est, &z, task, method, env, step, k, &view));
                    }
                    let fused = match (est, z) {
                        (Estimator::Metric(ekf), Measurement::Metric(range, bearing)) => {
                            let z = RangeBearing { range, azimuth: bearing, elevation: 0.0 };
                            let (noise, scale) = fusion_noise(config, &sensor, psi, c.gamma);
                            ekf.update_with_settings(&config.estimator_settings(), &view, &z, &noise, scale).map(|_| ())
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
                    seen[k] = true;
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
        rec.seen = seen.iter().filter(|&&s| s).count();
        records.push(with_metrics(rec, world, &estimators));
        pose = view;
        path.push(view);
    }
    let beliefs = beliefs_of(world, &estimators);
    Ok((records, RunTrace { task, method, env, path, route, beliefs }, logged))
}

/// The sensor noise and the factor a metric measurement is fused with: the method's `R·Ψ`, or
/// under [`ExperimentConfig::exact_noise`] the truth's own variances times `γ²`.
fn fusion_noise(config: &ExperimentConfig, sensor: &SensorConfig, psi: f64, gamma: f64) -> (SensorConfig, f64) {
    if config.exact_noise {
        let t = &config.truth;
        (SensorConfig { sigma_range: t.sigma_range, sigma_bearing: t.sigma_bearing, ..*sensor }, gamma * gamma)
    } else {
        (*sensor, psi)
    }
}

/// The log line of target `k`'s measurement `z` at `step` (its estimate before the fusion).
#[allow(clippy::too_many_arguments)]
fn log_entry(
    scene: &std::sync::Arc<Scene>,
    world: &World,
    est: &Estimator,
    z: &Measurement,
    task: Task,
    method: Method,
    env: usize,
    step: usize,
    k: usize,
    view: &Viewpoint,
) -> LogMeasurement {
    let run = format!("{}/{}/{env}", task.name(), method.name());
    let (estimate, z, truth) = match (est, z) {
        (Estimator::Metric(ekf), Measurement::Metric(range, bearing)) => (
            Estimate::Metric { position: ekf.mean, covariance: ekf.covariance },
            Observation::RangeBearing { range: *range, bearing: *bearing, elevation: 0.0 },
            Truth::Position(world.targets[k].position),
        ),
        (Estimator::Semantic(b), Measurement::Semantic(z)) => (
            Estimate::Semantic { class_probs: b.clone() },
            Observation::Confidences(z.clone()),
            Truth::Class(world.targets[k].class),
        ),
        _ => unreachable!("the measurement kind follows the task"),
    };
    LogMeasurement {
        task,
        scene_id: format!("{run}/{step}"),
        run,
        step,
        target: k,
        view: *view,
        estimate,
        z,
        truth: Some(truth),
        scene: scene.clone(),
    }
}

const PRIOR: u64 = 0x50_5249_4f52;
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
