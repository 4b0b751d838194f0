//! The calibration's replayed-filter objective (`--objective filter`) replays the estimator it is
//! given: the same updates as the filter fed with `R·Ψ` by hand, the estimator recorded in the
//! fit, the experiment's Calibrated fit replaying the run's own estimator, and a bad name refused.

mod common;

use std::collections::BTreeMap;

use common::s;
use permap::calibrate::{FitOptions, MeasurementLog, Objective, Observation, Truth, fit_log_with};
use permap::model::EstimatorKind;
use permap::model::ekf::{Ekf, RangeBearing};
use permap::sim::{ExperimentConfig, Method, TaskSelection, TrainingViews};
use permap::testkit::calibrate::{factors_with, log_likelihood, paper_theta, reduce};
use permap::{BackendChoice, Task};

fn small(steps: usize) -> ExperimentConfig {
    ExperimentConfig { steps, plots: false, backend: BackendChoice::Cpu, ..ExperimentConfig::default() }
}

/// The log-likelihood of the truth under the posteriors of `kind` run through every
/// `(run, target)` sequence of `log` from its first logged estimate, with `R·Ψ(θ)`: written out
/// here from the public estimator API, independently of the calibration's replay.
fn replay_by_hand(log: &MeasurementLog, kind: EstimatorKind, theta: &[f64; 5]) -> f64 {
    let mut sequences: BTreeMap<(String, usize), Vec<usize>> = BTreeMap::new();
    for (i, m) in log.measurements.iter().enumerate() {
        sequences.entry((m.run.clone(), m.target)).or_default().push(i);
    }
    let mut total = 0.0;
    for members in sequences.values() {
        let first = &log.measurements[members[0]];
        let permap::calibrate::Estimate::Metric { position, covariance } = &first.estimate else { panic!("a metric log") };
        let mut filter = Ekf::new(first.scene.dims, *position, *covariance).unwrap();
        for &i in members {
            let m = &log.measurements[i];
            let mut scene = (*m.scene).clone();
            scene.factors = factors_with(&scene.factors, theta, 1);
            let psi = permap::model::factors::psi(&scene, m.target, &m.view.position);
            let Observation::RangeBearing { range, bearing, elevation } = m.z else { panic!("range-bearing") };
            let z = RangeBearing { range, azimuth: bearing, elevation };
            if filter.update_with(kind, &m.view, &z, &scene.sensor, psi).is_err() {
                continue;
            }
            let Some(Truth::Position(x)) = m.truth else { panic!("ground truth") };
            let e = filter.mean - x;
            let c = filter.covariance;
            let det = c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(1, 0)];
            let q = (c[(1, 1)] * e.x * e.x - 2.0 * c[(0, 1)] * e.x * e.y + c[(0, 0)] * e.y * e.y) / det;
            total += -0.5 * (2.0 * (2.0 * std::f64::consts::PI).ln() + det.ln() + q);
        }
    }
    total
}

#[test]
fn the_filter_objective_replays_the_estimator_it_is_given() {
    let log = permap::sim::training_log(&small(12), Task::Metric, 2, 4).unwrap();
    let theta = paper_theta();
    let mut values = Vec::new();
    for kind in EstimatorKind::ALL {
        let data = reduce(&log, Task::Metric, Objective::MetricFilter, kind).unwrap();
        let got = log_likelihood(&data, &theta, 1);
        let want = replay_by_hand(&log, kind, &theta);
        assert!((got - want).abs() <= 1e-9 * want.abs().max(1.0), "{kind}: replay {got} vs by hand {want}");
        values.push(got);
    }
    // The three updates differ on this log, so the objective does read the estimator.
    assert!(values[0] != values[1] && values[1] != values[2] && values[0] != values[2], "{values:?}");
}

#[test]
fn a_filter_fit_records_its_estimator_and_others_none() {
    let log = permap::sim::training_log(&small(10), Task::Metric, 2, 9).unwrap();
    let options = |estimator| FitOptions { intervals: false, powers: [true, false], estimator, ..FitOptions::default() };
    assert_eq!(FitOptions::default().estimator, EstimatorKind::default(), "the experiment's default");
    let ekf = fit_log_with(&log, Task::Metric, Objective::MetricFilter, &options(EstimatorKind::Ekf)).unwrap();
    let iekf = fit_log_with(&log, Task::Metric, Objective::MetricFilter, &options(EstimatorKind::Iekf)).unwrap();
    assert_eq!(ekf.estimator, Some(EstimatorKind::Ekf));
    assert_eq!(iekf.to_json()["fit"]["estimator"], "iekf");
    assert_ne!(ekf.held_out_log_likelihood, iekf.held_out_log_likelihood);
    let errors = fit_log_with(&log, Task::Metric, Objective::MetricErrors, &options(EstimatorKind::Ekf)).unwrap();
    assert_eq!(errors.estimator, None);
    assert!(errors.to_json()["fit"].get("estimator").is_none());
}

#[test]
fn the_calibrated_methods_filter_fit_replays_the_runs_estimator() {
    // The Calibrated method's fit (views: Complete's, in the training environments) equals the fit
    // of those runs' log by the run's estimator, and not by another.
    for kind in [EstimatorKind::Ekf, EstimatorKind::Iekf] {
        let mut config = small(8);
        config.task = TaskSelection::Metric;
        config.envs = 1;
        config.methods = vec![Method::Complete, Method::Calibrated];
        config.estimator = kind;
        config.calibration.train_envs = 2;
        config.calibration.metric_objective = Objective::MetricFilter;
        // Complete's views: the runs `training_log` logs.
        config.calibration.views = TrainingViews::Complete;
        let fitted = permap::sim::calibrate_config(&config).unwrap().calibration.metric.unwrap();
        let seed = permap::sim::Calibration::training_seed(config.seed);
        let log = permap::sim::training_log(&config, Task::Metric, 2, seed).unwrap();
        let fit = |estimator| {
            let options = FitOptions { intervals: false, seed, estimator, ..FitOptions::default() };
            fit_log_with(&log, Task::Metric, Objective::MetricFilter, &options).unwrap().factors
        };
        assert_eq!(fitted, fit(kind), "{kind}");
        let other = if kind == EstimatorKind::Ekf { EstimatorKind::Iekf } else { EstimatorKind::Ekf };
        assert_ne!(fitted, fit(other), "{kind} against {other}");
    }
}

#[test]
fn the_cli_replays_the_named_estimator_and_refuses_an_unknown_one() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.jsonl");
    let exp = dir.path().join("exp");
    let o = common::permap_with_env(
        &[
            "experiment",
            "--task",
            "metric",
            "--envs",
            "1",
            "--steps",
            "8",
            "--methods",
            "Complete",
            "--no-plots",
            "--backend",
            "cpu",
            "--out",
            s(&exp),
            "--log",
            s(&log),
        ],
        &[],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("fit.json");
    let calibrate = |extra: &[&str]| {
        let base = ["calibrate", "--task", "metric", "--log", s(&log), "--objective", "filter", "--backend", "none"];
        common::permap_with_env(&[&base[..], &["--psi-power", "1", "--out", s(&out)], extra].concat(), &[])
    };
    for (extra, name) in [(&[][..], "iekf"), (&["--estimator", "ukf"][..], "ukf"), (&["--estimator", "EKF"][..], "ekf")] {
        let o = calibrate(extra);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains(&format!("(estimator {name})")), "{text}");
        let fit: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(fit["fit"]["estimator"], name);
    }
    std::fs::remove_file(&out).unwrap();
    let o = calibrate(&["--estimator", "kalman"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted an unknown estimator");
    assert!(err.contains("--estimator") && err.contains("kalman") && err.contains("ekf, iekf or ukf"), "{err}");
    assert!(!out.exists(), "nothing written");
}
