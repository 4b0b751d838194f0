//! The information gain: the reference and closed forms agree, never go negative, shrink as Ψ grows,
//! and the utilities of a candidate set match the one-candidate form.

mod common;

use common::random_scene_json;
use nalgebra::Matrix3;
use permap::Task;
use permap::model::ekf::{Ekf, measure};
use permap::model::gain;
use permap::planner;
use permap::scene::{Scene, Vec3, Viewpoint};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};
use serde_json::{Value, json};

fn seeded(cases: u32, seed: u64) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(seed), failure_persistence: None, ..Config::default() }
}

fn scene(value: Value) -> Scene {
    Scene::from_json_str(&value.to_string(), "<test>").unwrap()
}

/// A view at `q` looking at `t` (plus an angular offset).
fn looking_at(q: Vec3, t: Vec3, dyaw: f64, dpitch: f64) -> Viewpoint {
    let d = t - q;
    let yaw = d.y.atan2(d.x) + dyaw;
    let pitch = d.z.atan2((d.x * d.x + d.y * d.y).sqrt()) + dpitch;
    Viewpoint { position: q, yaw, pitch }
}

// ------------------------------------------------------------------------------------------------
// The gain.

fn random_spd(dims: usize, entries: &[f64; 9], extra: f64) -> Matrix3<f64> {
    let a = Matrix3::from_fn(|i, j| if i < dims && j < dims { entries[3 * i + j] } else { 0.0 });
    let mut p = a * a.transpose();
    for i in 0..dims {
        p[(i, i)] += extra;
    }
    p
}

/// One target and no minimum range: the closed forms are checked down to 1 cm from the target.
fn one_target_scene(dims: usize) -> Scene {
    let sensor = json!({"min_range": 0.0});
    if dims == 2 {
        scene(json!({"dims": 2, "targets": [{"position": [0.5, -0.2], "class_probs": [0.5, 0.3, 0.2]}], "sensor": sensor}))
    } else {
        scene(json!({"dims": 3, "targets": [{"position": [0.5, -0.2, 0.3], "class_probs": [0.5, 0.3, 0.2]}], "sensor": sensor}))
    }
}

/// The metric closed form `½ ln det(I + P J/Ψ)` equals `½ ln(det P / det P′)` with nalgebra's
/// general inverse and determinant, and equals the entropy drop of an actual EKF update with `R·Ψ`.
#[test]
fn metric_closed_form_equals_general_form_and_the_ekf() {
    let strategy = (
        prop::bool::ANY,
        prop::array::uniform9(-1.0f64..1.0),
        0.01f64..1.0,
        (0.3f64..4.8, -3.2f64..3.2, -0.6f64..0.6),
        (-0.5f64..0.5, -0.3f64..0.3),
        0.0f64..3.0,
    );
    let mut runner = TestRunner::new(seeded(3000, 101));
    runner
        .run(&strategy, |(three_d, entries, extra, (r, az, el), (dyaw, dpitch), log_psi)| {
            let dims = if three_d { 3 } else { 2 };
            let mut s = one_target_scene(dims);
            s.targets[0].covariance = random_spd(dims, &entries, extra);
            let t = s.targets[0].position;
            let el = if three_d { el } else { 0.0 };
            let q = t + Vec3::new(r * el.cos() * az.cos(), r * el.cos() * az.sin(), r * el.sin());
            let view = looking_at(q, t, dyaw, if three_d { dpitch } else { 0.0 });
            let view = Viewpoint { pitch: if three_d { view.pitch } else { 0.0 }, ..view };
            prop_assume!(permap::model::sensor::is_visible(&s, &view, &t));
            let psi = 10f64.powf(log_psi);
            let general = gain::metric_gain(&s, 0, &view, psi);
            let closed = gain::metric_gain_closed_form_at(&s, 0, &view, psi);
            prop_assert!(general > 0.0);
            prop_assert!((general - closed).abs() <= 1e-9 * general.max(1.0), "general {} closed {}", general, closed);
            // The EKF's posterior covariance is P′ (for any measurement: it does not depend on z).
            let mut ekf = Ekf::new(dims, t, s.targets[0].covariance).unwrap();
            let z = measure(&view, &t, dims);
            ekf.update(&view, &z, &s.sensor, psi).unwrap();
            let det = |m: &Matrix3<f64>| {
                if dims == 2 { m.fixed_view::<2, 2>(0, 0).determinant() } else { m.determinant() }
            };
            let ekf_gain = 0.5 * (det(&s.targets[0].covariance) / det(&ekf.covariance)).ln();
            prop_assert!((general - ekf_gain).abs() <= 1e-7 * general.max(1.0), "general {} ekf {}", general, ekf_gain);
            Ok(())
        })
        .unwrap();
}

/// The semantic closed form (through `S = Σ x ln x`) equals the long way, up to 16 classes.
#[test]
fn semantic_closed_form_equals_long_form() {
    let strategy = (prop::collection::vec(1e-6f64..1.0, 2..=16), 0.0f64..5.0, 0.0f64..3.0, prop::bool::ANY);
    let mut runner = TestRunner::new(seeded(2000, 202));
    runner
        .run(&strategy, |(weights, distance, log_psi, three_d)| {
            let dims = if three_d { 3 } else { 2 };
            let mut s = one_target_scene(dims);
            let total: f64 = weights.iter().sum();
            s.targets[0].class_probs = Some(weights.iter().map(|w| w / total).collect());
            let t = s.targets[0].position;
            let view = looking_at(t - Vec3::new(distance.max(0.01), 0.0, 0.0), t, 0.0, 0.0);
            let psi = 10f64.powf(log_psi);
            let long = gain::semantic_gain(&s, 0, &view, psi);
            let closed = gain::semantic_gain_closed_form_at(&s, 0, &view, psi);
            prop_assert!(long > 0.0, "gain {}", long);
            prop_assert!((long - closed).abs() <= 1e-10 * long.max(1.0), "long {} closed {}", long, closed);
            Ok(())
        })
        .unwrap();
}

#[test]
fn larger_psi_gives_smaller_gain() {
    for dims in [2, 3] {
        let s = one_target_scene(dims);
        let t = s.targets[0].position;
        let view = looking_at(t - Vec3::new(2.0, 0.5, 0.0), t, 0.1, 0.0);
        for f in [gain::metric_gain, gain::semantic_gain] {
            let g: Vec<f64> = [1.0, 2.0, 10.0, 1e3, 1e9].iter().map(|&p| f(&s, 0, &view, p)).collect();
            assert!(g.windows(2).all(|w| w[0] > w[1]), "dims {dims}: {g:?}");
            assert!(g[4] < 1e-6 && g[4] >= 0.0);
        }
    }
}

/// Gains are finite and never negative, on random scenes, both tasks, 2D and 3D.
#[test]
fn gains_are_never_negative() {
    let strategy = (
        prop::bool::ANY,
        any::<u64>(),
        prop::collection::vec((-6.0f64..6.0, -6.0f64..6.0, -6.0f64..6.0, 0.0f64..6.3, -1.5f64..1.5), 50),
    );
    let mut runner = TestRunner::new(seeded(2000, 303));
    runner
        .run(&strategy, |(three_d, seed, views)| {
            let dims = if three_d { 3 } else { 2 };
            let s = match Scene::from_json_str(&random_scene_json(dims, seed).to_string(), "<random>") {
                Ok(s) => s,
                Err(_) => return Ok(()), // e.g. a target on an occluder: rejected at load time
            };
            for (x, y, z, yaw, pitch) in views {
                let v = Viewpoint {
                    position: Vec3::new(x, y, if three_d { z } else { 0.0 }),
                    yaw,
                    pitch: if three_d { pitch } else { 0.0 },
                };
                for task in [Task::Metric, Task::Semantic] {
                    for g in gain::target_gains(&s, &v, task) {
                        prop_assert!(g.is_finite() && g >= 0.0, "gain {}", g);
                    }
                }
            }
            Ok(())
        })
        .unwrap();
}

/// A target out of range, behind the sensor, or (3D) above the vertical field of view adds exactly 0.
#[test]
fn invisible_targets_add_exactly_zero() {
    for dims in [2, 3] {
        let z = |v: f64| if dims == 3 { vec![v] } else { vec![] };
        let pos = |x: f64, y: f64, h: f64| -> Vec<f64> { [vec![x, y], z(h)].concat() };
        let seen = json!({"position": pos(2.0, 0.1, 0.05), "class_probs": [0.6, 0.4]});
        let far = json!({"position": pos(5.5, 0.0, 0.0), "class_probs": [0.5, 0.5]});
        let behind = json!({"position": pos(-1.0, 0.0, 0.0), "class_probs": [0.5, 0.5]});
        let side = json!({"position": pos(1.0, 1.0, 0.0), "class_probs": [0.5, 0.5]}); // 45° > 34.5°
        let mut others = vec![far, behind, side];
        if dims == 3 {
            others.push(json!({"position": [2.0, 0.0, 1.0], "class_probs": [0.5, 0.5]})); // 26.6° > 21°
        }
        let base = json!({"dims": dims, "bounds": {"min": vec![-6.0; dims], "max": vec![6.0; dims]}});
        let mut alone = base.clone();
        alone["targets"] = json!([seen.clone()]);
        let mut all = base.clone();
        all["targets"] = Value::Array([vec![seen], others].concat());
        let (alone, all) = (scene(alone), scene(all));
        let view = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
        for task in [Task::Metric, Task::Semantic] {
            let g = gain::target_gains(&all, &view, task);
            assert!(g[0] > 0.0);
            assert!(g[1..].iter().all(|&x| x == 0.0), "dims {dims} {task:?}: {g:?}");
            assert_eq!(gain::utility(&all, &view, task), gain::utility(&alone, &view, task));
            for k in 1..all.targets.len() {
                assert_eq!(gain::metric_gain(&all, k, &view, 1.0), 0.0);
                assert_eq!(gain::semantic_gain(&all, k, &view, 1.0), 0.0);
            }
        }
    }
}

#[test]
fn utilities_match_utility_and_best_takes_lowest_index() {
    let s = scene(random_scene_json(2, 5));
    let cands = planner::sample_candidates(&s, &Viewpoint::planar(0.0, 0.0, 0.0), 3.0, 500, 9);
    let u = gain::utilities(&s, &cands, Task::Metric);
    for (c, &uc) in cands.iter().zip(&u) {
        assert_eq!(uc, gain::utility(&s, c, Task::Metric));
    }
    // Duplicating the best candidate later never moves the choice.
    let (i, ui) = gain::best(&u).unwrap();
    assert!(u.iter().all(|&x| x <= ui));
    let mut dup = cands.clone();
    dup.push(cands[i]);
    assert_eq!(gain::best(&gain::utilities(&s, &dup, Task::Metric)).unwrap().0, i);
}
