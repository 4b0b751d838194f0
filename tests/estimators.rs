//! The estimators: the EKF with `R·Ψ` and the categorical fusion with `α = 1/Ψ`.

mod common;
use common::measurements::{noisy_measurement, view_at};
use nalgebra::{DMatrix, DVector, Matrix3};
use permap::error::PermapError;
use permap::model::categorical::{entropy, fuse};
use permap::model::ekf::{Ekf, RangeBearing, is_spd, jacobian, measure};
use permap::scene::{SensorConfig, Vec3, Viewpoint};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn sensor() -> SensorConfig {
    SensorConfig { sigma_range: 0.3, sigma_bearing: 0.1, ..SensorConfig::default() }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn seeded(cases: u32, seed: u64) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(seed), failure_persistence: None, ..Config::default() }
}

/// Hand-checked 2D update with Ψ = 1.
///
/// Sensor at the origin, heading 0; estimate t = (3, 4), P = I; σ_d = 0.3, σ_b = 0.1, so
/// R = diag(0.09, 0.01). r = 5 and
///   H = [[3/5, 4/5], [−4/25, 3/25]] = [[0.6, 0.8], [−0.16, 0.12]].
/// H Hᵀ = diag(0.36 + 0.64, 0.0256 + 0.0144) = diag(1, 0.04) (the off-diagonal 0.6·(−0.16) + 0.8·0.12
/// is 0), so S = diag(1.09, 0.05) and K = Hᵀ S⁻¹ = [[0.6/1.09, −0.16/0.05], [0.8/1.09, 0.12/0.05]]
/// = [[0.5504587, −3.2], [0.7339450, 2.4]].
/// z = (5.1, atan2(4, 3) + 0.01): ν = (0.1, 0.01), K ν = (0.0550459 − 0.032, 0.0733945 + 0.024)
/// = (0.0230459, 0.0973945).
/// P′ = I − Hᵀ S⁻¹ H = I − r₀ᵀr₀/1.09 − r₁ᵀr₁/0.05, r₀ᵀr₀ = [[0.36, 0.48], [0.48, 0.64]],
/// r₁ᵀr₁ = [[0.0256, −0.0192], [−0.0192, 0.0144]]:
/// P′₀₀ = 1 − 0.3302752 − 0.512 = 0.1577248, P′₀₁ = −(0.4403670 − 0.384) = −0.0563670,
/// P′₁₁ = 1 − 0.5871560 − 0.288 = 0.1248440.
#[test]
fn ekf_2d_matches_hand_computed_textbook_update() {
    let mut ekf = Ekf::new(2, Vec3::new(3.0, 4.0, 0.0), Matrix3::identity()).unwrap();
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let z = RangeBearing { range: 5.1, azimuth: 4f64.atan2(3.0) + 0.01, elevation: 0.0 };
    ekf.update(&view, &z, &sensor(), 1.0).unwrap();
    let expected_mean = [3.0 + 0.1 * 0.6 / 1.09 - 0.032, 4.0 + 0.1 * 0.8 / 1.09 + 0.024];
    assert!((ekf.mean.x - 3.0230459).abs() < 1e-7 && (ekf.mean.x - expected_mean[0]).abs() < 1e-12);
    assert!((ekf.mean.y - 4.0973945).abs() < 1e-7 && (ekf.mean.y - expected_mean[1]).abs() < 1e-12);
    let p = ekf.covariance;
    assert!((p[(0, 0)] - (1.0 - 0.36 / 1.09 - 0.512)).abs() < 1e-12, "{p}");
    assert!((p[(0, 1)] - (-(0.48 / 1.09 - 0.384))).abs() < 1e-12, "{p}");
    assert!((p[(1, 0)] - p[(0, 1)]).abs() < 1e-15);
    assert!((p[(1, 1)] - (1.0 - 0.64 / 1.09 - 0.288)).abs() < 1e-12, "{p}");
    assert!((p[(0, 0)] - 0.1577248).abs() < 1e-7 && (p[(1, 1)] - 0.1248440).abs() < 1e-7);
    assert_eq!(ekf.mean.z, 0.0);
    assert_eq!(p[(2, 2)], 0.0);
}

/// Hand-checked 3D update with Ψ = 1: sensor at the origin (yaw 0, pitch 0), t = (2, 0, 0), P = I.
/// r = ρ = 2, H = diag(1, 1/ρ, 1/r) = diag(1, 0.5, 0.5); S = diag(1 + 0.09, 0.25 + 0.01, 0.25 + 0.01),
/// P′ = I − Hᵀ S⁻¹ H = diag(1 − 1/1.09, 1 − 0.25/0.26, 1 − 0.25/0.26) = diag(0.0825688, 0.0384615, 0.0384615).
/// z = (2.2, 0.02, −0.04): ν = z, K = Hᵀ S⁻¹ = diag(1/1.09, 0.5/0.26, 0.5/0.26), so the mean moves
/// by (0.2/1.09, 0.02·0.5/0.26, −0.04·0.5/0.26) = (0.1834862, 0.0384615, −0.0769231).
#[test]
fn ekf_3d_matches_hand_computed_textbook_update() {
    let mut ekf = Ekf::new(3, Vec3::new(2.0, 0.0, 0.0), Matrix3::identity()).unwrap();
    let view = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
    let z = RangeBearing { range: 2.2, azimuth: 0.02, elevation: -0.04 };
    ekf.update(&view, &z, &sensor(), 1.0).unwrap();
    let dm = [0.2 / 1.09, 0.02 * 0.5 / 0.26, -0.04 * 0.5 / 0.26];
    for (i, dmi) in dm.iter().enumerate() {
        let base = if i == 0 { 2.0 } else { 0.0 };
        assert!((ekf.mean[i] - base - dmi).abs() < 1e-12, "mean {}", ekf.mean);
    }
    let diag = [1.0 - 1.0 / 1.09, 1.0 - 0.25 / 0.26, 1.0 - 0.25 / 0.26];
    for (i, di) in diag.iter().enumerate() {
        for j in 0..3 {
            let e = if i == j { *di } else { 0.0 };
            assert!((ekf.covariance[(i, j)] - e).abs() < 1e-12, "{}", ekf.covariance);
        }
    }
    assert!((diag[0] - 0.0825688).abs() < 1e-7 && (diag[1] - 0.0384615).abs() < 1e-7);
}

/// A textbook EKF written independently (dynamic matrices, the standard `(I − K H) P` form,
/// explicit inverse), to compare with on random cases at Ψ = 1.
fn textbook_update(
    dims: usize,
    mean: &Vec3,
    p: &Matrix3<f64>,
    view: &Viewpoint,
    z: &RangeBearing,
    s: &SensorConfig,
) -> (DVector<f64>, DMatrix<f64>) {
    let h3 = jacobian(view, mean, dims).unwrap();
    let h = DMatrix::from_fn(dims, dims, |i, j| h3[(i, j)]);
    let p = DMatrix::from_fn(dims, dims, |i, j| p[(i, j)]);
    let mut r = DMatrix::zeros(dims, dims);
    r[(0, 0)] = s.sigma_range.powi(2);
    for i in 1..dims {
        r[(i, i)] = s.sigma_bearing.powi(2);
    }
    let pred = measure(view, mean, dims);
    let wrap = |a: f64| {
        let mut a = a;
        while a > std::f64::consts::PI {
            a -= 2.0 * std::f64::consts::PI;
        }
        while a <= -std::f64::consts::PI {
            a += 2.0 * std::f64::consts::PI;
        }
        a
    };
    let nu_all = [z.range - pred.range, wrap(z.azimuth - pred.azimuth), wrap(z.elevation - pred.elevation)];
    let nu = DVector::from_fn(dims, |i, _| nu_all[i]);
    let s_mat = &h * &p * h.transpose() + &r;
    let k = &p * h.transpose() * s_mat.try_inverse().unwrap();
    let x = DVector::from_fn(dims, |i, _| mean[i]) + &k * nu;
    let p_new = (DMatrix::identity(dims, dims) - &k * &h) * &p;
    (x, p_new)
}

#[test]
fn ekf_equals_textbook_on_random_cases_with_unit_psi() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let s = sensor();
    for case in 0..500 {
        let dims = if case % 2 == 0 { 2 } else { 3 };
        let mut mean = Vec3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), 0.0);
        if dims == 3 {
            mean.z = rng.random_range(-2.0..2.0);
        }
        let a = Matrix3::from_fn(|i, j| if i < dims && j < dims { rng.random_range(-1.0..1.0) } else { 0.0 });
        let mut p = a * a.transpose();
        for i in 0..dims {
            p[(i, i)] += 0.1;
        }
        let view = Viewpoint {
            position: Vec3::new(
                rng.random_range(-6.0..-4.0),
                rng.random_range(-1.0..1.0),
                if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 },
            ),
            yaw: rng.random_range(-3.0..3.0),
            pitch: if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 },
        };
        let pred = measure(&view, &mean, dims);
        let z = RangeBearing {
            range: pred.range + rng.random_range(-0.3..0.3),
            azimuth: pred.azimuth + rng.random_range(-0.2..0.2),
            elevation: if dims == 3 { pred.elevation + rng.random_range(-0.2..0.2) } else { 0.0 },
        };
        let (x_ref, p_ref) = textbook_update(dims, &mean, &p, &view, &z, &s);
        let mut ekf = Ekf::new(dims, mean, p).unwrap();
        ekf.update(&view, &z, &s, 1.0).unwrap();
        for i in 0..dims {
            assert!(close(ekf.mean[i], x_ref[i], 1e-9), "case {case}: mean {} vs {x_ref}", ekf.mean);
            for j in 0..dims {
                assert!(close(ekf.covariance[(i, j)], p_ref[(i, j)], 1e-8), "case {case}: P {} vs {p_ref}", ekf.covariance);
            }
        }
    }
}

#[test]
fn bearing_innovation_is_wrapped() {
    // The target is straight behind the heading-0 sensor, at bearing π; a measurement of −π + 0.01
    // is 0.01 away from the prediction, not 2π − 0.01.
    let mean = Vec3::new(-3.0, 1e-12, 0.0);
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let mut ekf = Ekf::new(2, mean, Matrix3::identity()).unwrap();
    let z = RangeBearing { range: 3.0, azimuth: -std::f64::consts::PI + 0.01, elevation: 0.0 };
    ekf.update(&view, &z, &sensor(), 1.0).unwrap();
    assert!((ekf.mean - mean).norm() < 0.1, "moved to {}", ekf.mean);
}

#[test]
fn larger_psi_reduces_covariance_less() {
    for dims in [2, 3] {
        let mean = Vec3::new(2.0, 1.0, if dims == 3 { 0.5 } else { 0.0 });
        let p0 = Matrix3::from_fn(|i, j| if i < dims && j < dims { if i == j { 1.0 } else { 0.2 } } else { 0.0 });
        let view = Viewpoint { position: Vec3::zeros(), yaw: 0.3, pitch: 0.1 * (dims - 2) as f64 };
        let z = measure(&view, &mean, dims);
        let mut previous: Option<Matrix3<f64>> = None;
        for psi in [1.0, 2.0, 4.0, 16.0, 1e3] {
            let mut ekf = Ekf::new(dims, mean, p0).unwrap();
            ekf.update(&view, &z, &sensor(), psi).unwrap();
            let p = ekf.covariance;
            if let Some(prev) = previous {
                // P(ψ larger) − P(ψ smaller) is positive semi-definite, and the trace grows.
                let diff = p - prev;
                let d = DMatrix::from_fn(dims, dims, |i, j| diff[(i, j)]);
                let min_eig = d.symmetric_eigen().eigenvalues.min();
                assert!(min_eig > -1e-12, "dims {dims} psi {psi}: eigenvalue {min_eig}");
                assert!(p.trace() > prev.trace());
            }
            assert!(p.trace() < p0.trace());
            previous = Some(p);
        }
    }
}

#[test]
fn singular_innovation_is_an_error_and_state_is_untouched() {
    // A noiseless sensor and a prior that is (numerically) certain across the line of sight: S has
    // a subnormal entry, so S⁻¹ overflows.
    let s = SensorConfig { sigma_range: 0.0, sigma_bearing: 0.0, ..sensor() };
    let p = Matrix3::from_diagonal(&Vec3::new(1.0, 1e-310, 0.0));
    let mut ekf = Ekf::new(2, Vec3::new(3.0, 0.0, 0.0), p).unwrap();
    let before = ekf.clone();
    let view = Viewpoint::planar(0.0, 0.0, 0.0);
    let z = RangeBearing { range: 3.0, azimuth: 0.0, elevation: 0.0 };
    assert!(matches!(ekf.update(&view, &z, &s, 1.0), Err(PermapError::Numerical(_))));
    assert_eq!(ekf, before);
    // Ψ that is not finite, or not positive.
    assert!(ekf.update(&view, &z, &sensor(), f64::NAN).is_err());
    assert!(ekf.update(&view, &z, &sensor(), 0.0).is_err());
    // The target estimate at the sensor.
    let at = Viewpoint::planar(3.0, 0.0, 0.0);
    assert!(matches!(ekf.update(&at, &z, &sensor(), 1.0), Err(PermapError::Numerical(_))));
    assert_eq!(ekf, before);
    // 3D: straight above the sensor (ρ = 0) the azimuth is undefined.
    let mut e3 = Ekf::new(3, Vec3::new(0.0, 0.0, 2.0), Matrix3::identity()).unwrap();
    let before3 = e3.clone();
    let v3 = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 1.0 };
    assert!(e3.update(&v3, &RangeBearing { range: 2.0, azimuth: 0.0, elevation: 1.5 }, &sensor(), 1.0).is_err());
    assert_eq!(e3, before3);
}

/// 100 random tracks of 100 updates each: 10,000 updates, random Ψ in [1, 1000], random views,
/// noisy measurements; the covariance stays symmetric positive definite and finite.
#[test]
fn covariance_stays_spd_over_10000_random_updates() {
    let strategy = (
        prop::bool::ANY,
        prop::collection::vec(
            (
                (-8.0f64..8.0, -8.0f64..8.0, -3.0f64..3.0),
                (-4.0f64..4.0, -1.5f64..1.5),
                (0.0f64..3.0),
                (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
            ),
            100,
        ),
    );
    let applied = std::sync::atomic::AtomicUsize::new(0);
    let mut runner = proptest::test_runner::TestRunner::new(seeded(100, 0x5eed));
    runner
        .run(&strategy, |(three_d, steps)| {
            let dims = if three_d { 3 } else { 2 };
            let mut ekf =
                Ekf::new(dims, Vec3::new(1.0, 2.0, if three_d { 0.5 } else { 0.0 }), Matrix3::identity() * 4.0).unwrap();
            let truth = Vec3::new(1.3, 1.8, if three_d { 0.2 } else { 0.0 });
            let s = sensor();
            for (position, angles, log_psi, noise) in steps {
                let view = view_at(three_d, position, angles);
                let z = noisy_measurement(&view, &truth, dims, noise);
                let before = ekf.clone();
                match ekf.update(&view, &z, &s, 10f64.powf(log_psi)) {
                    Ok(()) => {
                        applied.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    Err(PermapError::Numerical(_)) => prop_assert_eq!(&ekf, &before),
                    Err(e) => return Err(TestCaseError::fail(format!("unexpected error {e}"))),
                }
                prop_assert!(is_spd(&ekf.covariance, dims), "not SPD: {}", ekf.covariance);
                prop_assert!(ekf.mean.iter().all(|v| v.is_finite()));
                let c = ekf.covariance;
                prop_assert_eq!(c, c.transpose());
            }
            Ok(())
        })
        .unwrap();
    // The property is about updates that happen: nearly all of the 10,000 must have been applied.
    let applied = applied.into_inner();
    assert!(applied >= 9_900, "only {applied} of 10,000 updates were applied");
}

// ------------------------------------------------------------------------------------------------
// Categorical fusion.

#[test]
fn alpha_one_is_bayes_rule() {
    // x = (0.5, 0.3, 0.2), z = (0.2, 0.5, 0.3): x·z = (0.1, 0.15, 0.06), sum 0.31.
    let y = fuse(&[0.5, 0.3, 0.2], &[0.2, 0.5, 0.3], 1.0).unwrap();
    let expected = [0.1 / 0.31, 0.15 / 0.31, 0.06 / 0.31];
    for i in 0..3 {
        assert!((y[i] - expected[i]).abs() < 1e-15, "{y:?}");
    }
    assert!((y[0] - 0.3225806).abs() < 1e-7);
}

#[test]
fn alpha_to_zero_leaves_the_belief_unchanged() {
    let x = [0.6, 0.25, 0.1, 0.05];
    let z = [0.01, 0.9, 0.05, 0.04];
    // α = 0 exactly: z^0 = 1, the belief comes back as it was (up to the normalisation).
    let unchanged = fuse(&x, &z, 0.0).unwrap();
    assert!(unchanged.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-15), "{unchanged:?}");
    let mut last_change = f64::INFINITY;
    for alpha in [1.0, 0.1, 1e-3, 1e-6, 1e-9] {
        let y = fuse(&x, &z, alpha).unwrap();
        let change = y.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(change < last_change, "alpha {alpha}: change {change} not below {last_change}");
        last_change = change;
    }
    assert!(last_change < 1e-8);
}

#[test]
fn fusion_with_smaller_alpha_keeps_more_entropy() {
    let x = [0.4, 0.3, 0.2, 0.1];
    let z = [0.7, 0.1, 0.1, 0.1];
    let h: Vec<f64> = [1.0, 0.5, 0.25].iter().map(|&a| entropy(&fuse(&x, &z, a).unwrap())).collect();
    assert!(h[0] < h[1] && h[1] < h[2] && h[2] < entropy(&x), "{h:?}");
}

#[test]
fn fusion_posterior_sums_to_one() {
    let strategy = (prop::collection::vec((1e-12f64..1.0, 1e-12f64..1.0), 1..=16), 0.0f64..=1.0);
    let mut runner = proptest::test_runner::TestRunner::new(seeded(2000, 0xf05e));
    runner
        .run(&strategy, |(pairs, alpha)| {
            let s: f64 = pairs.iter().map(|p| p.0).sum();
            let x: Vec<f64> = pairs.iter().map(|p| p.0 / s).collect();
            let z: Vec<f64> = pairs.iter().map(|p| p.1).collect();
            let y = fuse(&x, &z, alpha).unwrap();
            prop_assert!((y.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(y.iter().all(|v| v.is_finite() && *v >= 0.0));
            Ok(())
        })
        .unwrap();
}

#[test]
fn fusion_errors_instead_of_underflow_or_nan() {
    // Disjoint supports: no mass left.
    assert!(matches!(fuse(&[1.0, 0.0], &[0.0, 1.0], 1.0), Err(PermapError::Numerical(_))));
    assert!(fuse(&[0.5, 0.5], &[f64::NAN, 0.5], 1.0).is_err());
    assert!(fuse(&[0.5, 0.5], &[0.5, 0.5], -1.0).is_err());
    // Tiny but representable numbers: fine in log space where a linear product would be 0.
    let y = fuse(&[1e-300, 1e-300], &[1e-300, 2e-300], 1.0).unwrap();
    assert!((y[1] - 2.0 / 3.0).abs() < 1e-12);
}
