//! The estimators inside the simulator: `ekf` reproduces the paper's filter, and the diagnostic
//! that fuses the simulator's exact noise tells the estimators apart: the iterated EKF is
//! consistent with the true noise where the EKF is not (docs/experiments.md, "Estimators").

use permap::model::EstimatorKind;
use permap::sim::{ExperimentConfig, Method, TaskSelection, simulate};

/// The final NEES of Basic and Complete, the interval and the refused updates of an exact-noise run.
struct Diagnostic {
    nees: [(&'static str, f64); 2],
    interval: (f64, f64),
    rejected: usize,
}

fn diagnostic(estimator: EstimatorKind, seed: u64, envs: usize, steps: usize) -> Diagnostic {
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
    let nees = |method: Method| task.methods.iter().find(|m| m.method == method).unwrap().final_nees.unwrap();
    Diagnostic {
        nees: [("Basic", nees(Method::Basic)), ("Complete", nees(Method::Complete))],
        interval: task.nees_interval.unwrap(),
        rejected: results.records.iter().map(|r| r.rejected).sum(),
    }
}

/// Fused with the simulator's exact variance, the default estimator's final NEES (the iterated
/// EKF's) is inside the 95% interval for Basic and Complete on every seed 0-3 (50 environments ×
/// 50 steps, the size that chose the default), and the EKF's is inside less often (the
/// once-linearised filter is overconfident by itself; with the sensor's 1 m minimum range it was
/// inside on 3 of these 8, the iterated EKF on 8: docs/experiments.md).
#[test]
fn the_default_estimator_is_consistent_with_the_true_noise_and_the_ekf_is_less_so() {
    let default = EstimatorKind::default();
    assert_eq!(default, EstimatorKind::Iekf, "docs/experiments.md measured the iterated EKF");
    let (mut ours_inside, mut ekf_inside) = (0, 0);
    for seed in 0..4 {
        let ekf = diagnostic(EstimatorKind::Ekf, seed, 50, 50);
        let ours = diagnostic(default, seed, 50, 50);
        let (lo, hi) = ours.interval;
        println!(
            "seed {seed}: interval [{lo:.3}, {hi:.3}], ekf {:?}, {default} {:?} ({} rejected)",
            ekf.nees, ours.nees, ours.rejected
        );
        for (name, nees) in ours.nees {
            assert!(nees >= lo && nees <= hi, "seed {seed}, {name}: {default} NEES {nees} outside [{lo}, {hi}]");
            ours_inside += 1;
        }
        ekf_inside += ekf.nees.iter().filter(|(_, n)| *n >= lo && *n <= hi).count();
    }
    assert!(
        ekf_inside < ours_inside,
        "the EKF is inside on {ekf_inside} of 8 like the default: the diagnostic does not discriminate"
    );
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
