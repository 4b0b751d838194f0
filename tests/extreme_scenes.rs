//! Extreme but valid scenes: a million previous poses, ten thousand occluders, targets a
//! millimetre apart, coordinates a thousand kilometres from the origin. Each runs on every path,
//! stays finite where the maths is finite, and the fast paths keep MODEL.md's tolerance against the
//! reference.

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use permap::scene::{Light, Occluder, Profile};
use permap::testkit::{verify, workloads};
use permap::{BackendChoice, Evaluator, PermapError, Scene, Task, Vec3, Viewpoint};

/// Runs `check` on the fast CPU evaluator and, where there is an adapter, the GPU one.
fn on_fast_paths(test: &str, mut check: impl FnMut(&mut Evaluator)) {
    check(&mut common::gpu::cpu_evaluator());
    if let Some(mut gpu) = common::gpu::shared_gpu(test) {
        check(&mut gpu);
    }
}

/// A random 2D scene of the test kit, every factor family on.
fn base_scene(seed: u64) -> Scene {
    let mut scene = workloads::random_scene(seed, 2, 7, Profile::Paper);
    scene.factors = scene.factors.with_families(true, true, true);
    scene
}

fn random_point(rng: &mut ChaCha8Rng, scene: &Scene) -> Vec3 {
    let (a, b) = (scene.bounds.min, scene.bounds.max);
    Vec3::new(rng.random_range(a.x..=b.x), rng.random_range(a.y..=b.y), 0.0)
}

/// Checks ln Ψ of every pair and both tasks' utilities on every fast path, and that every value of
/// the reference is finite.
fn check_everywhere(test: &str, scene: &Scene, cands: &[Viewpoint]) {
    scene.validate(test).unwrap();
    let reference = permap::model::factors::log_psi_candidates(scene, cands);
    assert!(reference.iter().all(|v| v.is_finite()), "{test}: the reference's ln Ψ is finite");
    on_fast_paths(test, |ev| {
        let mut all = match verify::check_candidates(ev, scene, cands) {
            Ok(c) => c,
            // lavapipe ends a shader's loops after 65 535 iterations: the GPU path says it cannot
            // (and `auto` retries on the fast CPU path, tests/gpu_faults.rs).
            Err(PermapError::DoesNotFit(m)) if ev.backend() == BackendChoice::Gpu && m.contains("65 535") => {
                println!("{test} on gpu: refused: {m}");
                assert!(matches!(ev.utilities(scene, cands, Task::Metric), Err(PermapError::DoesNotFit(_))));
                return;
            }
            Err(e) => panic!("{test} on {}: {e}", ev.backend().name()),
        };
        for task in verify::tasks_of(scene) {
            let u = ev.utilities(scene, cands, task).unwrap();
            assert!(u.iter().all(|v| v.is_finite()), "{test}: utilities are finite");
            all.merge(verify::check_utilities(ev, scene, cands, task, None).unwrap());
        }
        println!("{test} on {}: {}", ev.backend().name(), all.summary());
        // MODEL.md excludes points near a parabola boundary, at most 0.1% on random scenes; with
        // thousands of factors a pair, each a boundary, the share grows with their count.
        let share = all.excluded as f64 / (all.compared + all.excluded) as f64;
        assert!(all.failed == 0 && all.compared > 0 && share <= 0.01, "{test} on {}: {}", ev.backend().name(), all.summary());
    });
}

#[test]
fn a_million_previous_poses() {
    let mut scene = base_scene(11);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // A robot's long trajectory: a random walk of 10^6 poses 5 mm apart, kept in the bounds.
    let mut p = random_point(&mut rng, &scene);
    scene.previous_poses = (0..1_000_000)
        .map(|_| {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let next = p + Vec3::new(a.cos(), a.sin(), 0.0) * 0.005;
            if scene.bounds.contains(&next, 2) {
                p = next;
            }
            Viewpoint::planar(p.x, p.y, a)
        })
        .collect();
    let cands = workloads::random_candidates(&scene, 48, 11);
    check_everywhere("a_million_previous_poses", &scene, &cands);
}

#[test]
fn ten_thousand_occluders() {
    let mut scene = base_scene(12);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let targets: Vec<Vec3> = scene.targets.iter().map(|t| t.position).collect();
    scene.occluders = (0..10_000)
        .filter_map(|_| {
            let position = random_point(&mut rng, &scene);
            let radius = rng.random_range(0.005..0.05);
            targets.iter().all(|t| (t - position).norm() > 0.6).then_some(Occluder { position, radius })
        })
        .collect();
    assert!(scene.occluders.len() > 5_000);
    let cands = workloads::random_candidates(&scene, 200, 12);
    check_everywhere("ten_thousand_occluders", &scene, &cands);
}

#[test]
fn targets_a_millimetre_apart() {
    let mut scene = base_scene(13);
    let first = scene.targets[0].clone();
    scene.targets.truncate(1);
    for i in 1..4 {
        let mut t = first.clone();
        t.position.x += 1e-3 * i as f64;
        scene.targets.push(t);
    }
    let cands = workloads::random_candidates(&scene, 400, 13);
    check_everywhere("targets_a_millimetre_apart", &scene, &cands);
}

/// `scene` moved by `offset` (every position, the bounds and the map).
fn translated(mut scene: Scene, offset: Vec3) -> Scene {
    scene.bounds.min += offset;
    scene.bounds.max += offset;
    scene.targets.iter_mut().for_each(|t| t.position += offset);
    scene.occluders.iter_mut().for_each(|o| o.position += offset);
    scene.previous_poses.iter_mut().for_each(|p| p.position += offset);
    for l in &mut scene.lights {
        if let Light::Point { position } = l {
            *position += offset;
        }
    }
    scene
}

#[test]
fn coordinates_a_thousand_kilometres_from_the_origin() {
    for seed in 0..4 {
        let scene = base_scene(20 + seed);
        let offset = Vec3::new(1e6, -1e6, 0.0);
        let far = translated(scene.clone(), offset);
        let cands: Vec<Viewpoint> = workloads::random_candidates(&scene, 300, seed)
            .into_iter()
            .map(|mut c| {
                c.position += offset;
                c
            })
            .collect();
        check_everywhere(&format!("far from the origin, seed {seed}"), &far, &cands);
    }
}
