//! The estimators inside the simulator: `ekf` reproduces the paper's filter, and the diagnostic
//! that fuses the simulator's exact noise tells the estimators apart: the iterated EKF is
//! consistent with the true noise where the EKF is not (docs/experiments.md, "Estimators").

use permap::model::EstimatorKind;
use permap::sim::{ExperimentConfig, Method, TaskSelection, simulate};

fn diagnostic(estimator: EstimatorKind, seed: u64, envs: usize, steps: usize) -> (f64, (f64, f64), usize) {
    let config = ExperimentConfig {
        task: TaskSelection::Metric,
        envs,
        steps,
        seed,
        methods: vec![Method::Basic, Method::Complete],
        plots: false,
        estimator,
        exact_noise: true,
        ..ExperimentConfig::default()
    };
    let results = simulate(&config, None).unwrap();
    let task = &results.summary.tasks[0];
    let complete = task.methods.iter().find(|m| m.method == Method::Complete).unwrap();
    let rejected = results.records.iter().map(|r| r.rejected).sum();
    (complete.final_nees.unwrap(), task.nees_interval.unwrap(), rejected)
}

/// Fused with the simulator's exact variance, the default estimator's final NEES (the iterated
/// EKF's) is inside the 95% interval on seeds 0 and 1, and the EKF's is above it (the
/// once-linearised filter is overconfident by itself). At 25 environments × 50 steps (250
/// estimates) this separates them; the full-size numbers over seeds 0-3, which chose the default,
/// are in docs/experiments.md.
#[test]
fn the_default_estimator_is_consistent_with_the_true_noise_and_the_ekf_is_not() {
    let default = EstimatorKind::default();
    assert_eq!(default, EstimatorKind::Iekf, "docs/experiments.md measured the iterated EKF");
    for seed in [0, 1] {
        let (ekf, (lo, hi), _) = diagnostic(EstimatorKind::Ekf, seed, 25, 50);
        let (ours, _, rejected) = diagnostic(default, seed, 25, 50);
        println!("seed {seed}: interval [{lo:.3}, {hi:.3}], ekf {ekf:.3}, {default} {ours:.3} ({rejected} rejected)");
        assert!(ours >= lo && ours <= hi, "seed {seed}: {default} NEES {ours} outside [{lo}, {hi}]");
        assert!(ekf > hi, "seed {seed}: the EKF's NEES {ekf} is not above {hi}: the diagnostic does not discriminate");
        assert!(ekf > ours);
    }
}

/// The iterated and unscented updates never produce NaN in an experiment's outputs, and their
/// failed updates are counted in `rejected`.
#[test]
fn every_estimator_runs_the_experiment_without_nan() {
    for estimator in EstimatorKind::ALL {
        let config = ExperimentConfig {
            task: TaskSelection::Metric,
            envs: 4,
            steps: 20,
            seed: 7,
            plots: false,
            estimator,
            ..ExperimentConfig::default()
        };
        let results = simulate(&config, None).unwrap();
        assert_eq!(results.summary.config["estimator"], estimator.name());
        for r in &results.records {
            assert!(r.nees.unwrap().is_finite() && r.rmse.unwrap().is_finite(), "{estimator}: {r:?}");
        }
    }
}

/// Writes `docs/experiment/estimators_nees.png`: seed 0 at the paper's size, Basic, Complete and
/// Calibrated, the iterated EKF solid and `ekf` dashed (run with `--ignored`).
#[cfg(feature = "plots")]
#[test]
#[ignore]
fn write_the_estimators_figure() {
    let methods = vec![Method::Basic, Method::Complete, Method::Calibrated];
    let run = |estimator| {
        let config = ExperimentConfig {
            task: TaskSelection::Metric,
            methods: methods.clone(),
            plots: false,
            estimator,
            ..ExperimentConfig::default()
        };
        simulate(&config, None).unwrap()
    };
    let (ours, ekf) = (run(EstimatorKind::Iekf), run(EstimatorKind::Ekf));
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/experiment/estimators_nees.png");
    permap::testkit::sim::estimators_nees_plot(&path, &ours, &ekf, &methods).unwrap();
}
