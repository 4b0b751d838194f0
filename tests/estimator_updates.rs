//! The iterated EKF and the unscented update (MODEL.md "Estimators"): agreement with the EKF where
//! the measurement is nearly linear, a lower MAP objective where it is not, consistency with the
//! true noise, angles across ±π, and every failure an error that keeps the state.

mod common;
use common::measurements::{noisy_measurement, view_at};
use nalgebra::{Matrix3, SMatrix, SVector};
use permap::error::PermapError;
use permap::model::ekf::{Ekf, RangeBearing, is_spd, measure};
use permap::model::iekf::map_objective;
use permap::model::{EstimatorKind, EstimatorSettings};
use permap::scene::{SensorConfig, Vec3, Viewpoint};
use permap::testkit::sim::nees_interval;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const KINDS: [EstimatorKind; 3] = [EstimatorKind::Ekf, EstimatorKind::Iekf, EstimatorKind::Ukf];

fn sensor() -> SensorConfig {
    SensorConfig { sigma_range: 0.3, sigma_bearing: 0.1, ..SensorConfig::default() }
}

fn wrap(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let y = a.rem_euclid(two_pi);
    if y > std::f64::consts::PI { y - two_pi } else { y }
}

fn planar_covariance(a: f64, b: f64, c: f64) -> Matrix3<f64> {
    Matrix3::new(a, b, 0.0, b, c, 0.0, 0.0, 0.0, 0.0)
}

/// The MAP objective of one 2D measurement at `x` for the prior of `prior`.
fn objective_2d(x: &Vec3, prior: &Ekf, view: &Viewpoint, z: &RangeBearing, s: &SensorConfig, psi: f64) -> f64 {
    let p0 = SMatrix::<f64, 2, 2>::from_fn(|i, j| prior.covariance[(i, j)]);
    let r = [s.sigma_range.powi(2) * psi, s.sigma_bearing.powi(2) * psi, 0.0];
    map_objective::<2>(
        &SVector::from([x.x, x.y]),
        &SVector::from([prior.mean.x, prior.mean.y]),
        &p0.try_inverse().unwrap(),
        view,
        z,
        &r,
    )
}

#[test]
fn names_parse_and_unknown_names_list_the_valid_ones() {
    for k in KINDS {
        assert_eq!(k.to_string().parse::<EstimatorKind>().unwrap(), k);
        assert_eq!(serde_json::to_string(&k).unwrap(), format!("\"{k}\""));
        assert_eq!(serde_json::from_str::<EstimatorKind>(&format!("\"{k}\"")).unwrap(), k);
    }
    assert_eq!("IEKF".parse::<EstimatorKind>().unwrap(), EstimatorKind::Iekf);
    let e = "kalman".parse::<EstimatorKind>().unwrap_err().to_string();
    assert!(e.contains("\"kalman\"") && e.contains("ekf, iekf or ukf") && !e.contains('\n'), "{e}");
    assert!(serde_json::from_str::<EstimatorKind>("\"kalman\"").is_err());
}

#[test]
fn bad_settings_are_rejected_by_name() {
    let mut ekf = Ekf::new(2, Vec3::new(3.0, 0.0, 0.0), Matrix3::identity()).unwrap();
    let before = ekf.clone();
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let z = RangeBearing { range: 3.0, azimuth: 0.0, elevation: 0.0 };
    let cases = [
        (EstimatorSettings { iekf_max_iterations: 0, ..EstimatorSettings::of(EstimatorKind::Iekf) }, "iekf_max_iterations"),
        (
            EstimatorSettings { iekf_step_tolerance: f64::NAN, ..EstimatorSettings::of(EstimatorKind::Iekf) },
            "iekf_step_tolerance",
        ),
        (EstimatorSettings { ukf_alpha: 0.0, ..EstimatorSettings::of(EstimatorKind::Ukf) }, "ukf_alpha"),
        (EstimatorSettings { ukf_beta: f64::INFINITY, ..EstimatorSettings::of(EstimatorKind::Ukf) }, "ukf_beta"),
        (EstimatorSettings { ukf_kappa: Some(f64::NAN), ..EstimatorSettings::of(EstimatorKind::Ukf) }, "ukf_kappa"),
    ];
    for (settings, field) in cases {
        match ekf.update_with_settings(&settings, &view, &z, &sensor(), 1.0) {
            Err(PermapError::InvalidRequest(m)) => assert!(m.starts_with(field), "{m}"),
            other => panic!("{field}: {other:?}"),
        }
        assert_eq!(ekf, before);
    }
}

/// A target 40 m away with a 5 cm prior: across the prior `h` is linear to about 1e-3 of the
/// noise, and all three updates agree to well inside the posterior's spread.
#[test]
fn iterated_and_unscented_equal_the_ekf_where_the_measurement_is_nearly_linear() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in 0..200 {
        let dims = 2 + case % 2;
        let mean = Vec3::new(40.0, rng.random_range(-5.0..5.0), if dims == 3 { rng.random_range(-3.0..3.0) } else { 0.0 });
        let p = Matrix3::from_fn(|i, j| if i < dims && j < dims { if i == j { 0.0025 } else { 0.0005 } } else { 0.0 });
        let view = Viewpoint { position: Vec3::zeros(), yaw: 0.1, pitch: if dims == 3 { 0.05 } else { 0.0 } };
        let clean = measure(&view, &mean, dims);
        let z = RangeBearing {
            range: clean.range + rng.random_range(-0.3..0.3),
            azimuth: clean.azimuth + rng.random_range(-0.003..0.003),
            elevation: if dims == 3 { clean.elevation + rng.random_range(-0.003..0.003) } else { 0.0 },
        };
        let s = SensorConfig { sigma_bearing: 0.002, ..sensor() };
        let mut reference = Ekf::new(dims, mean, p).unwrap();
        reference.update(&view, &z, &s, 1.0).unwrap();
        for kind in [EstimatorKind::Iekf, EstimatorKind::Ukf] {
            let mut e = Ekf::new(dims, mean, p).unwrap();
            e.update_with(kind, &view, &z, &s, 1.0).unwrap();
            let spread = reference.covariance.trace().sqrt();
            assert!((e.mean - reference.mean).norm() < 0.01 * spread, "{kind} case {case}: {} vs {}", e.mean, reference.mean);
            let rel = (e.covariance - reference.covariance).norm() / reference.covariance.norm();
            assert!(rel < 0.01, "{kind} case {case}: covariance off by {rel}");
        }
    }
}

/// A wide prior (1 m) on a target 1.5 m away, measured with a precise bearing: one linearisation
/// at the prior mean is far off at the posterior, and the iteration finds a lower MAP objective
/// than the EKF's step, in every one of 200 random cases (and never a higher one).
#[test]
fn iterated_update_lowers_the_map_objective_where_the_ekf_is_far_off() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let s = SensorConfig { sigma_range: 0.3, sigma_bearing: 0.02, ..SensorConfig::default() };
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let mut gains = Vec::new();
    for _ in 0..200 {
        let truth = Vec3::new(1.5, 0.0, 0.0);
        let prior_mean = truth + Vec3::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), 0.0);
        let prior = Ekf::new(2, prior_mean, planar_covariance(1.0, 0.0, 1.0)).unwrap();
        let clean = measure(&view, &truth, 2);
        let z = RangeBearing { range: clean.range + 0.1 * rng.random_range(-1.0..1.0), azimuth: clean.azimuth, elevation: 0.0 };
        let mut ekf = prior.clone();
        ekf.update(&view, &z, &s, 1.0).unwrap();
        let mut iekf = prior.clone();
        let report = iekf.update_with_settings(&EstimatorSettings::of(EstimatorKind::Iekf), &view, &z, &s, 1.0).unwrap().unwrap();
        let (j_ekf, j_iekf) =
            (objective_2d(&ekf.mean, &prior, &view, &z, &s, 1.0), objective_2d(&iekf.mean, &prior, &view, &z, &s, 1.0));
        assert!((report.objective - j_iekf).abs() <= 1e-12 * j_iekf.max(1.0));
        assert!(report.objective <= report.objective_at_prior);
        assert!(j_iekf <= j_ekf * (1.0 + 1e-12), "J {j_iekf} above the EKF's {j_ekf}");
        assert!(report.iterations >= 2);
        gains.push(j_ekf - j_iekf);
    }
    let median = {
        gains.sort_by(f64::total_cmp);
        gains[gains.len() / 2]
    };
    assert!(median > 0.1, "the iteration gains {median} in J (median): not a strongly nonlinear case");
}

#[test]
fn iteration_that_does_not_converge_is_an_error_and_keeps_the_state() {
    let s = SensorConfig { sigma_range: 0.3, sigma_bearing: 0.02, ..SensorConfig::default() };
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let mut e = Ekf::new(2, Vec3::new(1.2, 0.7, 0.0), planar_covariance(1.0, 0.0, 1.0)).unwrap();
    let before = e.clone();
    let z = RangeBearing { range: 1.5, azimuth: 0.0, elevation: 0.0 };
    let two = EstimatorSettings { iekf_max_iterations: 2, ..EstimatorSettings::of(EstimatorKind::Iekf) };
    match e.update_with_settings(&two, &view, &z, &s, 1.0) {
        Err(PermapError::Numerical(m)) => assert!(m.contains("did not converge in 2 iterations") && !m.contains('\n'), "{m}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(e, before);
    // The default cap converges on the same case.
    let report = e.update_with_settings(&EstimatorSettings::of(EstimatorKind::Iekf), &view, &z, &s, 1.0).unwrap().unwrap();
    assert!(report.iterations > 2 && report.iterations <= 20, "{report:?}");
}

/// Draws a target's estimate from `N(truth, P₀)` and fuses `updates` measurements from random
/// views 1.2–3 m away, each with the noise `R·psi` exactly (the filter's model is the truth);
/// returns the average NEES over `tracks` tracks.
fn monte_carlo_nees(kind: EstimatorKind, dims: usize, tracks: usize, updates: usize, seed: u64) -> (f64, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = sensor();
    let sigma0 = 0.5;
    let truth = Vec3::new(0.0, 0.0, 0.0);
    let mut total = 0.0;
    let mut failed = 0;
    for _ in 0..tracks {
        let n = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
        let mut mean = truth;
        for i in 0..dims {
            mean[i] += sigma0 * n(&mut rng);
        }
        let p0 = Matrix3::from_fn(|i, j| if i == j && i < dims { sigma0 * sigma0 } else { 0.0 });
        let mut e = Ekf::new(dims, mean, p0).unwrap();
        for _ in 0..updates {
            let (d, a) = (rng.random_range(1.2..3.0), rng.random_range(-std::f64::consts::PI..std::f64::consts::PI));
            let height = if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 };
            let position = Vec3::new(d * a.cos(), d * a.sin(), height);
            let yaw = (truth.y - position.y).atan2(truth.x - position.x) + rng.random_range(-0.3..0.3);
            let view = Viewpoint { position, yaw, pitch: 0.0 };
            let psi: f64 = if rng.random_bool(0.3) { 9.0 } else { 1.0 };
            let clean = measure(&view, &truth, dims);
            let k = psi.sqrt();
            let z = RangeBearing {
                range: clean.range + k * s.sigma_range * n(&mut rng),
                azimuth: clean.azimuth + k * s.sigma_bearing * n(&mut rng),
                elevation: if dims == 3 { clean.elevation + k * s.sigma_bearing * n(&mut rng) } else { 0.0 },
            };
            if e.update_with(kind, &view, &z, &s, psi).is_err() {
                failed += 1;
            }
        }
        let err = e.mean - truth;
        let p = SMatrix::<f64, 3, 3>::from_fn(|i, j| {
            if i < dims && j < dims {
                e.covariance[(i, j)]
            } else if i == j {
                1.0
            } else {
                0.0
            }
        });
        let nees = (err.transpose() * p.try_inverse().unwrap() * err)[(0, 0)];
        total += nees;
    }
    (total / tracks as f64, failed)
}

#[test]
fn iterated_and_unscented_are_far_less_overconfident_than_the_ekf_with_the_true_noise() {
    let tracks = 1000;
    for dims in [2, 3] {
        let (lo, hi) = nees_interval(dims, tracks, 0.95);
        let mut line = format!("dims {dims}: interval [{lo:.3}, {hi:.3}]");
        let mut ekf_nees = None;
        for kind in KINDS {
            let (nees, failed) = monte_carlo_nees(kind, dims, tracks, 8, 0xa11ce + dims as u64);
            line += &format!(", {kind} {nees:.3} ({failed} of {} updates failed)", tracks * 8);
            assert!(failed * 100 < tracks * 8, "{kind}: {failed} updates failed");
            if kind != EstimatorKind::Ekf {
                // Measured (1000 tracks of 8 updates, 1.2-3 m): 2D ekf 5.44, iekf 2.19, ukf 2.10
                // (interval [1.88, 2.13]); 3D ekf 4.44, iekf 3.14 (interval [2.85, 3.15]). So
                // this checks the step from the EKF, not consistency to the interval everywhere
                // (the simulator's diagnostic measures that, docs/experiments.md).
                assert!(nees < ekf_nees.unwrap_or(f64::INFINITY) && nees > lo, "{line}");
            } else {
                ekf_nees = Some(nees);
                assert!(nees > hi, "{line}");
            }
        }
        println!("{line}");
    }
}

/// The same geometry seen with the heading turned by π: bearings near ±π (the prior's sigma points
/// straddle the cut) give the same estimate as bearings near 0.
#[test]
fn bearings_across_plus_minus_pi_give_the_same_update_as_near_zero() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for case in 0..100 {
        let dims = 2 + case % 2;
        let mean = Vec3::new(-2.0, rng.random_range(-0.05..0.05), if dims == 3 { rng.random_range(-0.2..0.2) } else { 0.0 });
        let p = Matrix3::from_fn(|i, j| if i < dims && j < dims { if i == j { 0.3 } else { 0.05 } } else { 0.0 });
        let z_behind =
            measure(&Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 }, &(mean + Vec3::new(0.1, 0.08, 0.0)), dims);
        assert!(z_behind.azimuth.abs() > 3.0);
        let z_ahead = RangeBearing { azimuth: wrap(z_behind.azimuth - std::f64::consts::PI), ..z_behind };
        for kind in KINDS {
            let mut behind = Ekf::new(dims, mean, p).unwrap();
            behind
                .update_with(kind, &Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 }, &z_behind, &sensor(), 2.0)
                .unwrap();
            let mut ahead = Ekf::new(dims, mean, p).unwrap();
            let turned = Viewpoint { position: Vec3::zeros(), yaw: std::f64::consts::PI, pitch: 0.0 };
            ahead.update_with(kind, &turned, &z_ahead, &sensor(), 2.0).unwrap();
            assert!((behind.mean - ahead.mean).norm() < 1e-9, "{kind} case {case}: {} vs {}", behind.mean, ahead.mean);
            assert!((behind.covariance - ahead.covariance).norm() < 1e-9, "{kind} case {case}");
            assert!((behind.mean - mean).norm() < 0.5, "{kind} case {case}: moved to {}", behind.mean);
        }
    }
}

#[test]
fn sigma_point_failures_are_errors_that_keep_the_state() {
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let z = RangeBearing { range: 1.0, azimuth: 0.1, elevation: 0.0 };
    let mut e = Ekf::new(2, Vec3::new(1.0, 0.0, 0.0), planar_covariance(0.5, 0.1, 0.5)).unwrap();
    let before = e.clone();
    let ukf = |alpha, beta, kappa| EstimatorSettings {
        ukf_alpha: alpha,
        ukf_beta: beta,
        ukf_kappa: Some(kappa),
        ..EstimatorSettings::of(EstimatorKind::Ukf)
    };
    // κ = −n: no spread at all; κ < −n: a negative "covariance" c·P.
    for kappa in [-2.0, -3.0] {
        match e.update_with_settings(&ukf(1.0, 2.0, kappa), &view, &z, &sensor(), 1.0) {
            Err(PermapError::Numerical(m)) => assert!(m.contains("spread") && !m.contains('\n'), "{m}"),
            other => panic!("kappa {kappa}: {other:?}"),
        }
        assert_eq!(e, before);
    }
    // A sigma point on the sensor.
    let mut near = Ekf::new(2, Vec3::new(0.3, 0.0, 0.0), planar_covariance(1.0, 0.0, 1.0)).unwrap();
    let before_near = near.clone();
    let wide = EstimatorSettings { ukf_alpha: 0.3 / (3.0f64).sqrt(), ..EstimatorSettings::of(EstimatorKind::Ukf) };
    assert!(matches!(near.update_with_settings(&wide, &view, &z, &sensor(), 1.0), Err(PermapError::Numerical(_))));
    assert_eq!(near, before_near);
}

#[test]
fn target_at_the_sensor_and_bad_inputs_are_errors_for_every_kind() {
    for kind in [EstimatorKind::Iekf, EstimatorKind::Ukf] {
        let mut e = Ekf::new(2, Vec3::new(1.0, 1.0, 0.0), Matrix3::identity()).unwrap();
        let before = e.clone();
        let z = RangeBearing { range: 1.0, azimuth: 0.0, elevation: 0.0 };
        assert!(matches!(
            e.update_with(kind, &Viewpoint::planar(1.0, 1.0, 0.0), &z, &sensor(), 1.0),
            Err(PermapError::Numerical(_))
        ));
        assert!(
            e.update_with(kind, &Viewpoint::planar(0.0, 0.0, 0.0), &RangeBearing { range: f64::NAN, ..z }, &sensor(), 1.0)
                .is_err()
        );
        assert!(e.update_with(kind, &Viewpoint::planar(0.0, 0.0, 0.0), &z, &sensor(), f64::INFINITY).is_err());
        assert!(e.update_with(kind, &Viewpoint::planar(0.0, 0.0, 0.0), &z, &sensor(), 0.0).is_err());
        assert_eq!(e, before, "{kind}");
        // 3D: straight above the sensor.
        let mut e3 = Ekf::new(3, Vec3::new(0.0, 0.0, 2.0), Matrix3::identity() * 1e-4).unwrap();
        let before3 = e3.clone();
        let v3 = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 1.0 };
        assert!(e3.update_with(kind, &v3, &RangeBearing { range: 2.0, azimuth: 0.0, elevation: 0.5 }, &sensor(), 1.0).is_err());
        assert_eq!(e3, before3, "{kind}");
    }
}

fn seeded(cases: u32, seed: u64) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(seed), failure_persistence: None, ..Config::default() }
}

/// 40 random tracks of 100 updates for each kind, with random views (some very close to the
/// target), Ψ in [1, 1000] and random sigma-point parameters: every update either succeeds with a
/// finite mean and a symmetric positive definite covariance, or fails and keeps the state.
#[test]
fn no_nan_ever_and_the_covariance_stays_spd() {
    let strategy = (
        prop::bool::ANY,
        0usize..3,
        (0.2f64..1.5, -0.5f64..1.5),
        prop::collection::vec(
            (
                (-4.0f64..4.0, -4.0f64..4.0, -2.0f64..2.0),
                (-4.0f64..4.0, -1.5f64..1.5),
                0.0f64..3.0,
                (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
            ),
            100,
        ),
    );
    let applied = std::sync::atomic::AtomicUsize::new(0);
    let mut runner = proptest::test_runner::TestRunner::new(seeded(120, 0xbad5eed));
    runner
        .run(&strategy, |(three_d, kind, (alpha, kappa), steps)| {
            let dims = if three_d { 3 } else { 2 };
            let settings = EstimatorSettings { ukf_alpha: alpha, ukf_kappa: Some(kappa), ..EstimatorSettings::of(KINDS[kind]) };
            let mut e = Ekf::new(dims, Vec3::new(1.0, 2.0, if three_d { 0.5 } else { 0.0 }), Matrix3::identity() * 4.0).unwrap();
            let truth = Vec3::new(1.3, 1.8, if three_d { 0.2 } else { 0.0 });
            for (position, angles, log_psi, noise) in steps {
                let view = view_at(three_d, position, angles);
                let z = noisy_measurement(&view, &truth, dims, noise);
                let before = e.clone();
                match e.update_with_settings(&settings, &view, &z, &sensor(), 10f64.powf(log_psi)) {
                    Ok(_) => {
                        applied.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    Err(PermapError::Numerical(m)) => {
                        prop_assert!(!m.contains('\n'));
                        prop_assert_eq!(&e, &before)
                    }
                    Err(other) => return Err(TestCaseError::fail(format!("unexpected error {other}"))),
                }
                prop_assert!(is_spd(&e.covariance, dims), "not SPD: {}", e.covariance);
                prop_assert!(e.mean.iter().chain(e.covariance.iter()).all(|v| v.is_finite()));
            }
            Ok(())
        })
        .unwrap();
    let applied = applied.into_inner();
    assert!(applied >= 9_000, "only {applied} of 12,000 updates were applied");
}
