//! The iterated EKF's consistency gate (MODEL.md "Estimators"): a measurement whose MAP objective
//! at the posterior mode, `2 J(x̂)`, is above the `χ²_D` quantile contradicts the prior under the
//! noise model, and with the gate on (it is off by default) the update is then the EKF's single
//! step instead of the mode; so is it, with the minimum range guard on, when the mode is nearer the
//! view than the sensor's minimum range. The case is the simulator's own measurement, copied
//! from its measurement log (`permap experiment --task metric --seed 202 --methods Complete
//! --estimator iekf --log`): without the gate the iteration went to the mode of `J`, 2 m from the
//! truth, and that one target's NEES to 364.

use nalgebra::{Matrix2, Matrix3, SVector};
use permap::error::PermapError;
use permap::model::ekf::{Ekf, RangeBearing, measure};
use permap::model::iekf::map_objective;
use permap::model::{EstimatorKind, EstimatorSettings};
use permap::scene::{SensorConfig, Vec3, Viewpoint};
use permap::testkit::sim::nees_2d;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The 0.999 quantile of `χ²_D`, from tables: `−2 ln 0.001` for `D = 2`.
fn chi2_quantile(dof: f64, p: f64) -> f64 {
    assert_eq!(p, 0.999);
    if dof == 2.0 { 13.815_510_557_964_274 } else { 16.266_236_196_238_129 }
}

fn sensor() -> SensorConfig {
    SensorConfig { sigma_range: 0.3, sigma_bearing: 0.1, ..SensorConfig::default() }
}

/// Seed 202, Complete, environment 12, step 17, target 7: the target's first measurement, 0.61 m
/// measured where the truth is 2.13 m away, its bearing 1.28 rad off (the simulator's noise there
/// was 4.4 times the modelled standard deviation: `γ²/Ψ` = 19.7).
const PRIOR_MEAN: [f64; 2] = [7.984188106402427, 3.1497872715231168];
const VIEW: (f64, f64, f64) = (7.741987916831656, 5.541499536060292, 5.3471133306808625);
const Z: (f64, f64) = (0.6101082958413566, -1.3394339905418127);
const PSI: f64 = 1.2104862864861294;
const TRUTH: [f64; 2] = [8.902571312411396, 3.759238271163685];

fn prior() -> Ekf {
    Ekf::new(2, Vec3::new(PRIOR_MEAN[0], PRIOR_MEAN[1], 0.0), Matrix3::from_diagonal(&Vec3::new(0.25, 0.25, 0.0))).unwrap()
}

fn view() -> Viewpoint {
    Viewpoint::planar(VIEW.0, VIEW.1, VIEW.2)
}

fn z() -> RangeBearing {
    RangeBearing { range: Z.0, azimuth: Z.1, elevation: 0.0 }
}

fn nees(e: &Ekf) -> f64 {
    nees_2d(&(e.mean - Vec3::new(TRUTH[0], TRUTH[1], 0.0)), &e.covariance)
}

fn ungated() -> EstimatorSettings {
    EstimatorSettings::of(EstimatorKind::Iekf)
}

/// The χ² gate at 0.999.
fn gated() -> EstimatorSettings {
    EstimatorSettings { iekf_consistency_gate: Some(0.999), ..ungated() }
}

/// Both guards.
fn guarded() -> EstimatorSettings {
    EstimatorSettings { iekf_min_range_guard: true, ..gated() }
}

fn objective(x: &Vec3) -> f64 {
    let s = sensor();
    let r = [s.sigma_range.powi(2) * PSI, s.sigma_bearing.powi(2) * PSI, 0.0];
    let p0_inv = Matrix2::new(4.0, 0.0, 0.0, 4.0);
    map_objective::<2>(&SVector::from([x.x, x.y]), &SVector::from(PRIOR_MEAN), &p0_inv, &view(), &z(), &r)
}

/// Without the gate the iteration converges to a genuine stationary point, the only minimum of `J`
/// within 3 m of the prior mean, and follows the measurement further than the EKF's single step:
/// both are far from the truth, the mode more so.
#[test]
fn without_the_gate_the_iteration_follows_a_contradicting_measurement_to_its_mode() {
    let mut iekf = prior();
    let report = iekf.update_with_settings(&ungated(), &view(), &z(), &sensor(), PSI).unwrap().unwrap();
    assert!(report.gradient < 1e-5 && !report.stalled, "{report:?}");
    let mode = iekf.mean;
    // The only local minimum of J on a 6 m square grid around the prior mean is next to the mode.
    let step = 0.02;
    let at = |i: i32, k: i32| objective(&Vec3::new(PRIOR_MEAN[0] + i as f64 * step, PRIOR_MEAN[1] + k as f64 * step, 0.0));
    let mut minima = Vec::new();
    for i in -149..150 {
        for k in -149..150 {
            let c = at(i, k);
            if (-1..=1).all(|a| (-1..=1).all(|b| (a, b) == (0, 0) || c <= at(i + a, k + b))) {
                minima.push(Vec3::new(PRIOR_MEAN[0] + i as f64 * step, PRIOR_MEAN[1] + k as f64 * step, 0.0));
            }
        }
    }
    assert_eq!(minima.len(), 1, "{minima:?}");
    assert!((minima[0] - mode).norm() < 2.0 * step, "grid minimum {} against the mode {mode}", minima[0]);
    assert!((mode - Vec3::new(TRUTH[0], TRUTH[1], 0.0)).norm() > 1.9, "{mode}");
    assert!(nees(&iekf) > 300.0, "{}", nees(&iekf));
    let mut ekf = prior();
    ekf.update(&view(), &z(), &sensor(), PSI).unwrap();
    assert!(nees(&ekf) > 100.0 && nees(&ekf) < nees(&iekf), "EKF {} against IEKF {}", nees(&ekf), nees(&iekf));
    // The gate's statistic: above the 0.999 quantile of χ²₂ (13.8).
    assert!((report.consistency - 2.0 * report.objective).abs() < 1e-12);
    assert!(report.consistency > chi2_quantile(2.0, 0.999) && report.consistency < 15.0, "{}", report.consistency);
}

/// With the gate the update is the EKF's step, bit for bit, and says so; the EKF's step is nearer
/// the truth than the mode. Both rules hold here: `2 J` is above the gate, and the mode is 0.97 m
/// from the view, nearer than the sensor's 1 m minimum range; each alone makes it fall back. The
/// default is neither.
#[test]
fn the_gate_takes_the_ekf_step() {
    let default = EstimatorSettings::default();
    assert_eq!((default.iekf_consistency_gate, default.iekf_min_range_guard), (None, false));
    let no_min = SensorConfig { min_range: 0.0, ..sensor() };
    let lax = EstimatorSettings { iekf_consistency_gate: Some(0.9999), ..guarded() };
    let mut mode = prior();
    mode.update_with_settings(&ungated(), &view(), &z(), &sensor(), PSI).unwrap();
    assert!((measure(&view(), &mode.mean, 2).range - 0.97).abs() < 0.01, "{}", mode.mean);
    let mut ekf = prior();
    ekf.update(&view(), &z(), &sensor(), PSI).unwrap();
    assert!(nees(&ekf) < nees(&mode) && (ekf.mean - mode.mean).norm() > 0.5, "{} against {}", nees(&ekf), nees(&mode));
    // (settings, sensor, whether it falls back): the χ² rule alone, the minimum range alone, both, neither.
    for (settings, s, falls_back) in [
        (gated(), no_min, true),
        (lax, sensor(), true),
        (guarded(), sensor(), true),
        (lax, no_min, false),
        (ungated(), sensor(), false),
    ] {
        let mut guarded_filter = prior();
        let report = guarded_filter.update_with_settings(&settings, &view(), &z(), &s, PSI).unwrap().unwrap();
        assert_eq!(report.fell_back_to_ekf, falls_back, "{settings:?} {s:?}");
        let mut ekf = prior();
        ekf.update(&view(), &z(), &s, PSI).unwrap();
        assert_eq!(guarded_filter, if falls_back { ekf } else { mode.clone() });
    }
}

/// Fed measurements drawn from its own model, the gate takes the EKF's step for about one in a
/// thousand (its probability), in 2D and 3D, and its statistic has the χ²_D mean; every other
/// update is the ungated one.
#[test]
fn the_gate_falls_back_for_about_one_consistent_measurement_in_a_thousand() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x6a7e);
    let n = 10_000;
    for dims in [2usize, 3] {
        let (mut fell_back_count, mut sum) = (0usize, 0.0);
        let view = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
        let mean = Vec3::new(3.0, 0.5, if dims == 3 { 0.4 } else { 0.0 });
        let sd = 0.1;
        for _ in 0..n {
            let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
            let mut truth = mean;
            for i in 0..dims {
                truth[i] += sd * normal();
            }
            let clean = measure(&view, &truth, dims);
            let s = sensor();
            let z = RangeBearing {
                range: clean.range + s.sigma_range * normal(),
                azimuth: clean.azimuth + s.sigma_bearing * normal(),
                elevation: if dims == 3 { clean.elevation + s.sigma_bearing * normal() } else { 0.0 },
            };
            let cov = Matrix3::from_diagonal(&Vec3::new(sd * sd, sd * sd, if dims == 3 { sd * sd } else { 0.0 }));
            let mut e = Ekf::new(dims, mean, cov).unwrap();
            let report = ungated_statistic(&mut e, &view, &z);
            sum += report;
            let mut guarded_filter = Ekf::new(dims, mean, cov).unwrap();
            let fell_back = guarded_filter.update_with_settings(&gated(), &view, &z, &s, 1.0).unwrap().unwrap().fell_back_to_ekf;
            assert_eq!(fell_back, report > chi2_quantile(dims as f64, 0.999), "{report}");
            if fell_back {
                let mut ekf = Ekf::new(dims, mean, cov).unwrap();
                ekf.update(&view, &z, &s, 1.0).unwrap();
                assert_eq!(guarded_filter, ekf);
                fell_back_count += 1;
            } else {
                assert_eq!(guarded_filter, e);
            }
        }
        let mean_statistic = sum / n as f64;
        assert!((mean_statistic - dims as f64).abs() < 0.1, "{dims}D: mean 2J {mean_statistic}");
        // Binomial(10 000, 0.001): 10 ± 3.2; a wider band for the mild nonlinearity.
        assert!((2..=25).contains(&fell_back_count), "{dims}D: {fell_back_count} of {n} fell back");
    }
}

/// `2 J` at the mode of the ungated update.
fn ungated_statistic(e: &mut Ekf, view: &Viewpoint, z: &RangeBearing) -> f64 {
    e.update_with_settings(&ungated(), view, z, &sensor(), 1.0).unwrap().unwrap().consistency
}

#[test]
fn a_gate_outside_zero_to_one_is_refused_by_name() {
    for p in [0.0, 1.0, -0.5, f64::NAN] {
        let settings = EstimatorSettings { iekf_consistency_gate: Some(p), ..gated() };
        match settings.check() {
            Err(PermapError::InvalidRequest(m)) => assert!(m.contains("iekf_consistency_gate") && !m.contains('\n'), "{m}"),
            other => panic!("{p}: {other:?}"),
        }
    }
}

/// Seed 303, Complete, environment 9, step 3, target 0: the first measurement, a range of 0.08 m
/// where the truth is 1.66 m away, with the prior mean 1.0 m from the view. The measurement agrees
/// with the prior well enough (`2 J` at the mode is below the gate), but the mode is next to the
/// sensor, nearer than its minimum range, where the sensor could not have detected the target and
/// the covariance at the mode is far too narrow across the ray.
#[test]
fn a_mode_nearer_than_the_minimum_range_takes_the_ekf_step_with_the_guard() {
    let s = SensorConfig { min_range: 1.0, ..sensor() };
    let prior = || {
        Ekf::new(2, Vec3::new(4.990960253151437, 4.157392847837281, 0.0), Matrix3::from_diagonal(&Vec3::new(0.25, 0.25, 0.0)))
            .unwrap()
    };
    let view = Viewpoint::planar(3.9944883404036116, 4.32189296900957, 5.701273844342473);
    let z = RangeBearing { range: 0.08199342228577655, azimuth: 0.17603146988346197, elevation: 0.0 };
    let psi = 1.0236988219286929;
    let truth = Vec3::new(4.906873311339247, 2.928464224097226, 0.0);
    let nees = |e: &Ekf| nees_2d(&(e.mean - truth), &e.covariance);
    let mut mode = prior();
    let report = mode.update_with_settings(&ungated(), &view, &z, &s, psi).unwrap().unwrap();
    assert!(report.consistency < chi2_quantile(2.0, 0.999), "{report:?}");
    assert!(measure(&view, &mode.mean, 2).range < s.min_range, "{}", mode.mean);
    let mut guarded_filter = prior();
    assert!(guarded_filter.update_with_settings(&guarded(), &view, &z, &s, psi).unwrap().unwrap().fell_back_to_ekf);
    let mut chi2_only = prior();
    assert!(!chi2_only.update_with_settings(&gated(), &view, &z, &s, psi).unwrap().unwrap().fell_back_to_ekf);
    let mut ekf = prior();
    ekf.update(&view, &z, &s, psi).unwrap();
    assert_eq!(guarded_filter, ekf);
    assert!(nees(&mode) > 500.0 && nees(&ekf) < 0.25 * nees(&mode), "mode {} against the EKF's step {}", nees(&mode), nees(&ekf));
    // Without a minimum range the mode is kept.
    let mut anywhere = prior();
    let no_min = SensorConfig { min_range: 0.0, ..s };
    assert!(!anywhere.update_with_settings(&guarded(), &view, &z, &no_min, psi).unwrap().unwrap().fell_back_to_ekf);
    assert_eq!(anywhere, mode);
}
