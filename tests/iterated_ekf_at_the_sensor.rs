//! The iterated EKF where its objective has no stationary point: a measurement that contradicts
//! the prior, taken with the prior behind or beside the sensor, puts the infimum of the MAP
//! objective at the sensor itself (MODEL.md "Estimators"). The measurements are the simulator's
//! own, copied from its measurement log (`permap experiment --task metric --estimator iekf`):
//! before the iteration checked its gradient, each of them sent the estimate to within 2e-7 m of
//! the sensor with a covariance 1e13 times too small.

use nalgebra::{Matrix3, SVector};
use permap::error::PermapError;
use permap::model::ekf::{Ekf, RangeBearing, is_spd};
use permap::model::iekf::map_objective;
use permap::model::{EstimatorKind, EstimatorSettings};
use permap::scene::{SensorConfig, Vec3, Viewpoint};
use permap::testkit::sim::nees_2d;

struct Case {
    what: &'static str,
    mean: [f64; 2],
    covariance: [f64; 3],
    view: (f64, f64, f64),
    z: (f64, f64),
    /// The method's Ψ at the view, as the simulator computed it.
    psi: f64,
    truth: [f64; 2],
}

/// Seed 100, Complete, environment 18, target 0: its first measurement (step 4), from 0.18 m,
/// with the prior mean 1.2 m away beside the sensor; then its second (step 5).
const COMPLETE_SEED_100: [Case; 2] = [
    Case {
        what: "seed 100 Complete env 18 step 4",
        mean: [9.767947148031588, 7.00390125583366],
        covariance: [0.25, 0.0, 0.25],
        view: (9.115664741442586, 6.093221575076292, 2.5619861724858053),
        z: (0.14049640076949868, 0.33327299951240175),
        psi: 1.0,
        truth: [8.947297704066802, 6.143840016168587],
    },
    Case {
        what: "seed 100 Complete env 18 step 5",
        mean: [9.767947148031588, 7.00390125583366],
        covariance: [0.25, 0.0, 0.25],
        view: (9.717868267583052, 5.470289305454856, 1.8521951895586122),
        z: (0.8065521961519356, 0.4681493325529327),
        psi: 1.0,
        truth: [8.947297704066802, 6.143840016168587],
    },
];

/// Seed 2, Basic, environment 41, step 3, target 9: the prior mean behind the sensor.
const BASIC_SEED_2: Case = Case {
    what: "seed 2 Basic env 41 step 3",
    mean: [2.632308920644964, 5.714752049113976],
    covariance: [0.02613001135447983, 0.005899900590241191, 0.06530725948591173],
    view: (3.732060639036467, 6.2315796048142404, 5.898910394022304),
    z: (0.8577842029796989, -0.27013999163099456),
    psi: 1.0,
    truth: [4.236707719571584, 5.668111447227226],
};

/// Seed 1, Calibrated (its fitted factors, Ψ² in the fusion), environment 20, step 4, target 0: the
/// first measurement, 0.29 m, with the prior mean 1.15 m away beside the sensor; this one update
/// made the run's average NEES 1.05e9.
const CALIBRATED_SEED_1: Case = Case {
    what: "seed 1 Calibrated env 20 step 4",
    mean: [5.660015211420092, 6.472372632751436],
    covariance: [0.25, 0.0, 0.25],
    view: (6.1576374232886275, 7.513591074749369, 2.9700618656809996),
    z: (0.2882321797262396, -0.6973866756325258),
    psi: 25.253240668677602,
    truth: [5.782918490819169, 7.874832135814007],
};

fn prior(c: &Case) -> Ekf {
    let [a, b, d] = c.covariance;
    Ekf::new(2, Vec3::new(c.mean[0], c.mean[1], 0.0), Matrix3::new(a, b, 0.0, b, d, 0.0, 0.0, 0.0, 0.0)).unwrap()
}

fn view(c: &Case) -> Viewpoint {
    Viewpoint::planar(c.view.0, c.view.1, c.view.2)
}

fn z(c: &Case) -> RangeBearing {
    RangeBearing { range: c.z.0, azimuth: c.z.1, elevation: 0.0 }
}

fn nees(e: &Ekf, c: &Case) -> f64 {
    nees_2d(&(e.mean - Vec3::new(c.truth[0], c.truth[1], 0.0)), &e.covariance)
}

/// The MAP objective of case `c` at `x`.
fn objective(c: &Case, x: &Vec3) -> f64 {
    let p = prior(c);
    let p0 = nalgebra::Matrix2::new(p.covariance[(0, 0)], p.covariance[(0, 1)], p.covariance[(1, 0)], p.covariance[(1, 1)]);
    let s = SensorConfig::default();
    let r = [s.sigma_range.powi(2) * c.psi, s.sigma_bearing.powi(2) * c.psi, 0.0];
    map_objective::<2>(&SVector::from([x.x, x.y]), &SVector::from(c.mean), &p0.try_inverse().unwrap(), &view(c), &z(c), &r)
}

/// The cause: along the measured bearing's ray the objective falls all the way to the sensor, below
/// its value at the prior mean and at the EKF's update, so no interior minimum exists.
#[test]
fn the_objective_falls_to_the_sensor_along_the_measured_ray() {
    for c in [&COMPLETE_SEED_100[0], &BASIC_SEED_2, &CALIBRATED_SEED_1] {
        let v = view(c);
        let ray = |s: f64| v.position + Vec3::new((v.yaw + c.z.1).cos(), (v.yaw + c.z.1).sin(), 0.0) * s;
        let mut ekf = prior(c);
        ekf.update(&v, &z(c), &SensorConfig::default(), c.psi).unwrap();
        let near = objective(c, &ray(1e-6));
        assert!(near < objective(c, &prior(c).mean) && near < objective(c, &ekf.mean), "{}", c.what);
        // Monotone along the ray from the measured range down to the sensor.
        let along: Vec<f64> = (0..=20).map(|i| objective(c, &ray(1e-6 + c.z.0 * i as f64 / 20.0))).collect();
        assert!(along.windows(2).all(|w| w[0] <= w[1]), "{}: {along:?}", c.what);
    }
}

/// The iterated update refuses these measurements with a one-line error and keeps the state
/// (before the gradient check it returned a mean within 2e-7 m of the sensor and a NEES of
/// 1e13 and more); the EKF and the unscented update stay finite.
#[test]
fn the_iterated_update_refuses_a_measurement_whose_objective_has_no_stationary_point() {
    let sensor = SensorConfig::default();
    for c in [&COMPLETE_SEED_100[0], &BASIC_SEED_2, &CALIBRATED_SEED_1] {
        let mut iekf = prior(c);
        let before = iekf.clone();
        match iekf.update_with(EstimatorKind::Iekf, &view(c), &z(c), &sensor, c.psi) {
            Err(PermapError::Numerical(m)) => {
                assert!(m.contains("no stationary point") && m.contains("from the sensor") && !m.contains('\n'), "{m}")
            }
            other => panic!("{}: {other:?}, NEES {}", c.what, nees(&iekf, c)),
        }
        assert_eq!(iekf, before, "{}: the state changed", c.what);
        for kind in [EstimatorKind::Ekf, EstimatorKind::Ukf] {
            let mut e = prior(c);
            if e.update_with(kind, &view(c), &z(c), &sensor, c.psi).is_ok() {
                assert!(is_spd(&e.covariance, 2) && nees(&e, c).is_finite(), "{}: {kind}", c.what);
            }
        }
    }
}

/// The whole sequence of seed 100's target: the first measurement refused, the second fused at a
/// genuine minimum (gradient near 0) to a consistent estimate.
#[test]
fn the_measurement_sequence_after_a_refusal_stays_consistent() {
    let sensor = SensorConfig::default();
    let mut e = prior(&COMPLETE_SEED_100[0]);
    assert!(e.update_with(EstimatorKind::Iekf, &view(&COMPLETE_SEED_100[0]), &z(&COMPLETE_SEED_100[0]), &sensor, 1.0).is_err());
    let c = &COMPLETE_SEED_100[1];
    assert_eq!(e, prior(c), "the logged estimate before step 5 is the prior");
    let report =
        e.update_with_settings(&EstimatorSettings::of(EstimatorKind::Iekf), &view(c), &z(c), &sensor, 1.0).unwrap().unwrap();
    assert!(report.gradient <= 1e-4, "{report:?}");
    let n = nees(&e, c);
    println!("step 5: NEES {n:.3}, {report:?}");
    assert!(n < 13.8, "NEES {n} beyond the 99.9% quantile of a chi-square with 2 degrees of freedom");
}
