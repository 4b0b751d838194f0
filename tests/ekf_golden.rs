//! The plain EKF update, bit for bit: `Ekf::update` (and `update_with(EstimatorKind::Ekf, ..)`)
//! against recorded outputs (`tests/data/ekf_update_golden.txt`, 2000 updates; rewritten by this
//! test with `PERMAP_WRITE_EKF_GOLDEN=1`). The recording was made when the iterated and unscented
//! updates were added, from an `Ekf::update` whose experiment outputs (every NEES and RMSE of
//! `steps.csv`, printed to full precision) equal the earlier release's bit for bit; any later
//! change to the EKF's arithmetic shows here.

use nalgebra::Matrix3;
use permap::model::EstimatorKind;
use permap::model::ekf::{Ekf, RangeBearing, measure};
use permap::scene::{SensorConfig, Vec3, Viewpoint};
use rand::{Rng, SeedableRng};

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ekf_update_golden.txt");

/// 200 random tracks of 10 updates each (2D and 3D, Ψ in [1, 100]); after every update, the bits
/// of the mean and covariance (or `err`), one line per update.
fn outputs(update: &dyn Fn(&mut Ekf, &Viewpoint, &RangeBearing, &SensorConfig, f64) -> bool) -> Vec<String> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x901d);
    let sensor = SensorConfig::default();
    let mut lines = Vec::new();
    for case in 0..200 {
        let dims = if case % 2 == 0 { 2 } else { 3 };
        let truth = Vec3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 },
        );
        let a = Matrix3::from_fn(|i, j| if i < dims && j < dims { rng.random_range(-0.7..0.7) } else { 0.0 });
        let mut p = a * a.transpose();
        for i in 0..dims {
            p[(i, i)] += 0.05;
        }
        let mut ekf = Ekf::new(dims, truth + Vec3::new(0.2, -0.1, if dims == 3 { 0.1 } else { 0.0 }), p).unwrap();
        for _ in 0..10 {
            let view = Viewpoint {
                position: Vec3::new(
                    rng.random_range(-6.0..6.0),
                    rng.random_range(-6.0..6.0),
                    if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 },
                ),
                yaw: rng.random_range(-4.0..4.0),
                pitch: if dims == 3 { rng.random_range(-1.0..1.0) } else { 0.0 },
            };
            let clean = measure(&view, &truth, dims);
            let z = RangeBearing {
                range: clean.range + rng.random_range(-0.4..0.4),
                azimuth: clean.azimuth + rng.random_range(-0.3..0.3),
                elevation: if dims == 3 { clean.elevation + rng.random_range(-0.3..0.3) } else { 0.0 },
            };
            let psi = 10f64.powf(rng.random_range(0.0..2.0));
            if update(&mut ekf, &view, &z, &sensor, psi) {
                let bits: Vec<String> =
                    ekf.mean.iter().chain(ekf.covariance.iter()).map(|v| format!("{:016x}", v.to_bits())).collect();
                lines.push(bits.join(" "));
            } else {
                lines.push("err".into());
            }
        }
    }
    lines
}

#[test]
fn ekf_update_reproduces_the_recorded_outputs_bit_for_bit() {
    let plain = outputs(&|e, v, z, s, psi| e.update(v, z, s, psi).is_ok());
    if std::env::var_os("PERMAP_WRITE_EKF_GOLDEN").is_some() {
        std::fs::write(GOLDEN, plain.join("\n") + "\n").unwrap();
    }
    let recorded: Vec<String> = std::fs::read_to_string(GOLDEN).unwrap().lines().map(String::from).collect();
    assert_eq!(recorded.len(), 2000);
    assert!(recorded.iter().filter(|l| *l != "err").count() > 1900, "the recording is mostly failures");
    for (i, (a, b)) in plain.iter().zip(&recorded).enumerate() {
        assert_eq!(a, b, "update {i} differs from the recording");
    }
    let through_kind = outputs(&|e, v, z, s, psi| e.update_with(EstimatorKind::Ekf, v, z, s, psi).is_ok());
    assert_eq!(through_kind, recorded);
}
