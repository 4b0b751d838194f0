//! The simulator: its ground-truth models, the NEES interval on a correctly modelled case,
//! determinism, and a short experiment end to end.

use std::f64::consts::PI;

use nalgebra::Matrix3;
use permap::model::ekf::{Ekf, RangeBearing};
use permap::scene::{Bounds, Occluder, SensorConfig, Vec3, Viewpoint};
use permap::sim::TrueTarget;
use permap::sim::TruthModel;
use permap::sim::{ExperimentConfig, Method, TaskSelection, World, run_experiment};
use permap::testkit::sim::nees_interval;
use permap::testkit::sim::{Detection, conditions, occlusion_fractions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// One target at (5, 5), the robot at (1, 5) looking at it, and occluders as given.
fn world_with(occluders: Vec<Occluder>) -> World {
    World {
        bounds: Bounds { min: Vec3::zeros(), max: Vec3::new(10.0, 10.0, 0.0) },
        targets: vec![TrueTarget {
            position: Vec3::new(5.0, 5.0, 0.0),
            radius: 0.25,
            class: 0,
            confusing_class: 1,
            confusing_direction: PI / 2.0,
            confusing_half_width: PI / 8.0,
        }],
        occluders,
        lights: vec![],
        start: Viewpoint::planar(1.0, 5.0, 0.0),
        classes: 3,
        plan: None,
    }
}

const VIEW: Viewpoint = Viewpoint { position: Vec3::new(1.0, 5.0, 0.0), yaw: 0.0, pitch: 0.0 };

#[test]
fn a_fully_hidden_target_is_never_detected() {
    // An occluder on the line of sight, wider in bearing than the target.
    let w = world_with(vec![Occluder { position: Vec3::new(3.0, 5.0, 0.0), radius: 0.3 }]);
    let (_, hidden) = occlusion_fractions(&w, 0, &VIEW.position);
    assert_eq!(hidden, 1.0);
    // Two occluders that each hide half: together they hide all.
    let w2 = world_with(vec![
        Occluder { position: Vec3::new(3.0, 5.08, 0.0), radius: 0.1 },
        Occluder { position: Vec3::new(3.0, 4.92, 0.0), radius: 0.1 },
    ]);
    let (per, hidden2) = occlusion_fractions(&w2, 0, &VIEW.position);
    assert_eq!(per.len(), 2);
    assert!(per.iter().all(|&(_, h)| h < 1.0));
    assert!(hidden2 >= 1.0 - 1e-12, "union {hidden2}");
    let m = TruthModel::default();
    let s = SensorConfig::default();
    for world in [&w, &w2] {
        for seed in 0..2000 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            assert!(matches!(m.measure_metric(world, &s, &VIEW, 0, &mut rng), Detection::Hidden(_)));
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            assert!(matches!(m.measure_semantic(world, &s, &VIEW, 0, &mut rng), Detection::Hidden(_)));
        }
    }
    // Unoccluded, the same draws detect it most of the time (the check above can fail).
    let clear = world_with(vec![]);
    let detected = (0..2000)
        .filter(|&seed| {
            matches!(m.measure_metric(&clear, &s, &VIEW, 0, &mut ChaCha8Rng::seed_from_u64(seed)), Detection::Detected(..))
        })
        .count();
    assert_eq!(detected, 2000, "γ = 1 never misses");
}

#[test]
fn noise_grows_with_the_hidden_fraction() {
    let m = TruthModel::default();
    let s = SensorConfig::default();
    // Slide a small occluder across the line of sight: the hidden fraction grows, and so does γ
    // and the spread of the range errors.
    let mut last_gamma = 0.0;
    let mut last_spread = 0.0;
    let mut last_fraction = -1.0;
    for offset in [0.6, 0.18, 0.12, 0.04] {
        let w = world_with(vec![Occluder { position: Vec3::new(3.0, 5.0 + offset, 0.0), radius: 0.08 }]);
        let c = conditions(&w, &m, 0, &VIEW.position);
        assert!(c.hidden_fraction > last_fraction || (c.hidden_fraction == 0.0 && last_fraction < 0.0));
        assert!(c.hidden_fraction < 1.0);
        assert!(c.gamma >= last_gamma);
        if c.hidden_fraction > 0.0 {
            assert!(c.gamma > 1.0 && c.occluded());
        } else {
            assert_eq!(c.gamma, 1.0);
        }
        // Empirical standard deviation of the range error over the detections.
        let errors: Vec<f64> = (0..4000)
            .filter_map(|seed| match m.measure_metric(&w, &s, &VIEW, 0, &mut ChaCha8Rng::seed_from_u64(seed)) {
                Detection::Detected(z, _) => Some(z.range - 4.0),
                _ => None,
            })
            .collect();
        let spread = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((spread / (0.3 * c.gamma) - 1.0).abs() < 0.1, "spread {spread} vs γσ = {}", 0.3 * c.gamma);
        assert!(spread > last_spread);
        last_gamma = c.gamma;
        last_spread = spread;
        last_fraction = c.hidden_fraction;
    }
    assert!(last_fraction > 0.5);
}

/// The average NEES of `targets` estimates, each fused from `updates` measurements drawn from the
/// simulator's truth with γ ≡ 1 (no occluders, no lights), and the truth's noise scaled by
/// `noise_scale` (1: the filter's model is exact).
fn average_nees(seed: u64, targets: usize, updates: usize, noise_scale: f64) -> f64 {
    let mut truth = TruthModel::default();
    truth.sigma_range *= noise_scale;
    truth.sigma_bearing *= noise_scale;
    let sensor = SensorConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w = world_with(vec![]);
    let p0: f64 = 0.04;
    let mut total = 0.0;
    for _ in 0..targets {
        let dx: f64 = StandardNormal.sample(&mut rng);
        let dy: f64 = StandardNormal.sample(&mut rng);
        let mean = w.targets[0].position + Vec3::new(p0.sqrt() * dx, p0.sqrt() * dy, 0.0);
        let mut ekf = Ekf::new(2, mean, Matrix3::from_diagonal(&Vec3::new(p0, p0, 0.0))).unwrap();
        for _ in 0..updates {
            // A random pose 2–4 m away, looking at the target.
            let a: f64 = rng.random_range(0.0..2.0 * PI);
            let r: f64 = rng.random_range(2.0..4.0);
            let p = w.targets[0].position + Vec3::new(r * a.cos(), r * a.sin(), 0.0);
            let view = Viewpoint { position: p, yaw: a + PI, pitch: 0.0 };
            let mut stream = ChaCha8Rng::seed_from_u64(rng.random());
            if let Detection::Detected(z, c) = truth.measure_metric(&w, &sensor, &view, 0, &mut stream) {
                assert_eq!(c.gamma, 1.0);
                ekf.update(&view, &RangeBearing { range: z.range, azimuth: z.bearing, elevation: 0.0 }, &sensor, 1.0).unwrap();
            }
        }
        total += permap::testkit::sim::nees_2d(&(ekf.mean - w.targets[0].position), &ekf.covariance);
    }
    total / targets as f64
}

#[test]
fn nees_of_a_correctly_modelled_case_stays_inside_its_interval() {
    let n = 500;
    let (lo, hi) = nees_interval(2, n, 0.95);
    let runs = 20;
    let inside = (0..runs)
        .filter(|&s| {
            let v = average_nees(100 + s, n, 5, 1.0);
            v >= lo && v <= hi
        })
        .count();
    // Each run is inside with probability 0.95; 17 of 20 or more has probability 0.98.
    assert!(inside >= 17, "only {inside} of {runs} runs inside [{lo}, {hi}]");
    // With the truth twice as noisy as the filter believes, it is far above.
    let v = average_nees(7, n, 5, 2.0);
    assert!(v > hi * 1.5, "a misspecified filter gives {v}, interval [{lo}, {hi}]");
}

fn small_config() -> ExperimentConfig {
    ExperimentConfig { envs: 2, steps: 3, seed: 11, ..ExperimentConfig::default() }
}

#[test]
fn a_short_experiment_runs_end_to_end_and_writes_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let calls = std::sync::Mutex::new(Vec::new());
    let progress = |done: usize, total: usize| calls.lock().unwrap().push((done, total));
    let summary = run_experiment(&small_config(), dir.path(), Some(&progress)).unwrap();
    let calls = calls.into_inner().unwrap();
    assert_eq!(calls.last().map(|c| c.1), Some(20));
    assert!(calls.iter().any(|c| c.0 == 20));

    let steps = std::fs::read_to_string(dir.path().join("steps.csv")).unwrap();
    let lines: Vec<&str> = steps.lines().collect();
    assert!(lines[0].starts_with("task,method,env,step,"));
    // 2 tasks × 5 methods × 2 environments × (3 steps + the priors).
    assert_eq!(lines.len(), 1 + 2 * 5 * 2 * 4);
    assert!(std::fs::metadata(dir.path().join("means.csv")).unwrap().len() > 0);

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    for m in Method::ALL {
        let metric = &json["metric"][m.name()];
        for key in ["final_nees", "final_rmse"] {
            assert!(metric[key].as_f64().unwrap().is_finite(), "{m} {key}");
        }
        for key in ["occlusion_hits", "light_hits"] {
            assert!(metric[key].is_u64());
            assert!(json["semantic"][m.name()][key].is_u64());
        }
        for key in ["final_confidence", "final_accuracy"] {
            let v = json["semantic"][m.name()][key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{m} {key} = {v}");
        }
    }
    let interval = json["metric"]["nees_interval"].as_array().unwrap();
    assert!(interval[0].as_f64().unwrap() < 2.0 && interval[1].as_f64().unwrap() > 2.0);
    assert_eq!(json["config"]["envs"], 2);
    assert!(summary.task(permap::Task::Metric).is_some());

    #[cfg(feature = "cli")]
    for name in [
        "metric_nees.png",
        "metric_rmse.png",
        "semantic_confidence.png",
        "semantic_accuracy.png",
        "metric_hits.png",
        "semantic_hits.png",
        "env_metric_Basic.png",
        "env_metric_Complete.png",
        "env_semantic_Basic.png",
        "env_semantic_Complete.png",
    ] {
        let bytes = std::fs::read(dir.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
    }
}

#[test]
fn the_same_seed_gives_the_same_steps_csv_whatever_the_thread_count() {
    let cfg = ExperimentConfig { plots: false, task: TaskSelection::All, ..small_config() };
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    run_experiment(&cfg, a.path(), None).unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    one_thread.install(|| run_experiment(&cfg, b.path(), None)).unwrap();
    for name in ["steps.csv", "means.csv", "summary.json"] {
        let x = std::fs::read(a.path().join(name)).unwrap();
        let y = std::fs::read(b.path().join(name)).unwrap();
        assert!(x == y, "{name} differs between runs of the same seed");
    }
    // A different seed gives different steps.
    let c = tempfile::tempdir().unwrap();
    run_experiment(&ExperimentConfig { seed: 12, ..cfg }, c.path(), None).unwrap();
    assert_ne!(std::fs::read(a.path().join("steps.csv")).unwrap(), std::fs::read(c.path().join("steps.csv")).unwrap());
}

#[test]
fn methods_share_environments_and_priors() {
    let cfg = ExperimentConfig {
        plots: false,
        task: TaskSelection::Metric,
        methods: vec![Method::Basic, Method::Complete],
        ..small_config()
    };
    let r = permap::sim::simulate(&cfg, None).unwrap();
    let prior = |m: Method| r.records.iter().find(|x| x.method == m && x.step == 0 && x.env == 1).unwrap().clone();
    let (a, b) = (prior(Method::Basic), prior(Method::Complete));
    assert_eq!((a.nees, a.rmse, a.pose), (b.nees, b.rmse, b.pose));
    // Every move stays within the travel budget.
    for pair in r.records.windows(2) {
        if pair[1].step > 0 && (pair[0].method, pair[0].env) == (pair[1].method, pair[1].env) {
            assert!((pair[1].pose.position - pair[0].pose.position).norm() <= cfg.budget + 1e-9);
        }
    }
}

/// The simulated sensor takes no measurement of a target closer than its minimum range (metric and
/// semantic), and does at the minimum range and beyond; with the minimum range 0 it measures at
/// 0.5 m too.
#[test]
fn no_measurement_inside_the_minimum_range() {
    let w = world_with(vec![]);
    let m = TruthModel::default();
    let s = SensorConfig::default();
    assert_eq!(s.min_range, 1.0);
    let at = |d: f64| Viewpoint::planar(5.0 - d, 5.0, 0.0);
    let measured = |s: &SensorConfig, d: f64| {
        (0..50).any(|seed| {
            let metric = m.measure_metric(&w, s, &at(d), 0, &mut ChaCha8Rng::seed_from_u64(seed));
            let semantic = m.measure_semantic(&w, s, &at(d), 0, &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!(metric.conditions().is_some(), semantic.conditions().is_some(), "both tasks see the same");
            metric.conditions().is_some()
        })
    };
    for d in [0.3, 0.5, 0.99] {
        assert!(!measured(&s, d), "measured at {d} m, inside the 1 m minimum range");
        assert!(measured(&SensorConfig { min_range: 0.0, ..s }, d), "not measured at {d} m without a minimum range");
    }
    for d in [1.0, 1.5, 4.0] {
        assert!(measured(&s, d), "not measured at {d} m");
    }
}
