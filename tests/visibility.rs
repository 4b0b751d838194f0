//! The visibility factor (MAPS.md) on the three paths: random maps in 2D and 3D against the
//! reference (traversal boundary cases excluded and counted), a target behind a wall, one in the
//! open.

mod common;

use std::sync::Arc;

use permap::model::visibility;
use permap::planner::{self, PlanBatch};
use permap::scene::{Cell, OccupancyMap};
use permap::testkit::{verify, workloads};
use permap::{BackendChoice, Evaluator, PlanOptions, Scene, Task, Vec3, Viewpoint};

/// A random scene with a random map, every factor off but visibility (so `ln Ψ = ln f_v`).
fn map_scene(seed: u64, dims: usize) -> Scene {
    let scene = workloads::random_scene(seed, dims, 0, permap::scene::Profile::Paper);
    let mut scene = workloads::with_random_map(scene, seed ^ 0x77);
    scene.factors = scene.factors.with_families(false, false, false);
    scene.sensor.range = 8.0;
    scene
}

#[test]
fn random_maps_hide_targets_fully_partly_and_not_at_all() {
    let (mut none, mut partly, mut fully) = (0, 0, 0);
    for seed in 0..8 {
        let scene = map_scene(seed, 2 + (seed as usize % 2));
        for c in workloads::random_candidates(&scene, 200, seed) {
            for k in 0..scene.targets.len() {
                let h = visibility::hidden_fraction(&scene, k, &c.position);
                match h {
                    0.0 => none += 1,
                    1.0 => fully += 1,
                    _ => partly += 1,
                }
            }
        }
    }
    println!("h = 0: {none}, 0 < h < 1: {partly}, h = 1: {fully}");
    // The equivalence tests below mean something only if all three kinds are common.
    assert!(none > 500 && partly > 100 && fully > 500, "h = 0: {none}, partial: {partly}, h = 1: {fully}");
}

fn check_paths(ev: &mut Evaluator) {
    let mut all = verify::Comparison::default();
    for seed in 0..8 {
        let scene = map_scene(100 + seed, 2 + (seed as usize % 2));
        let cands = workloads::random_candidates(&scene, 400, seed);
        let c = verify::check_candidates(ev, &scene, &cands).unwrap();
        all.merge(c);
        for task in verify::tasks_of(&scene) {
            all.merge(verify::check_utilities(ev, &scene, &cands, task, None).unwrap());
        }
    }
    println!("{}: {}", ev.backend().name(), all.summary());
    assert!(all.passed(), "{}", all.summary());
}

#[test]
fn fast_cpu_visibility_matches_reference() {
    check_paths(&mut common::gpu::cpu_evaluator());
}

#[test]
fn gpu_visibility_matches_reference() {
    let Some(mut gpu) = common::gpu::shared_gpu("gpu_visibility_matches_reference") else {
        return;
    };
    check_paths(&mut gpu);
}

/// A 10 m × 6 m room at 0.1 m with a wall at x ∈ [4, 4.2), y < 4.5; target 0 behind it, target 1
/// in the open.
fn wall_scene() -> Scene {
    let (nx, ny) = (100, 60);
    let mut cells = vec![Cell::Free; nx * ny];
    for j in 0..45 {
        for i in 40..42 {
            cells[j * nx + i] = Cell::Occupied;
        }
    }
    let map = OccupancyMap::new(2, [nx, ny, 1], Vec3::zeros(), 0.1, cells).unwrap();
    let mut scene = Scene::from_json_str(
        r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [10, 6]},
            "targets": [{"position": [6.0, 2.0], "radius": 0.2, "covariance": [[0.5, 0], [0, 0.5]]},
                        {"position": [2.0, 5.2], "radius": 0.2, "covariance": [[0.5, 0], [0, 0.5]]}],
            "sensor": {"range": 8.0, "fov_deg": 360}}"#,
        "<wall>",
    )
    .unwrap();
    scene.map = Some(Arc::new(map));
    scene.factors = scene.factors.with_families(false, false, false);
    scene.factors.visibility.enabled = true;
    scene
}

#[test]
fn a_target_behind_a_wall_is_hidden_and_one_in_the_open_is_not() {
    let scene = wall_scene();
    let behind = Viewpoint::planar(2.0, 2.0, 0.0);
    let open = Viewpoint::planar(8.0, 2.0, 0.0);
    let ln4 = 4f64.ln();
    let mut evaluators = vec![Evaluator::new(BackendChoice::Reference).unwrap(), common::gpu::cpu_evaluator()];
    if let Some(gpu) = common::gpu::gpu_evaluator_with("visibility wall", common::gpu::test_options()) {
        evaluators.push(gpu);
    }
    for ev in &mut evaluators {
        let name = ev.backend().name();
        let l = ev.log_psi_candidates(&scene, &[behind, open]).unwrap();
        // From (2, 2) the wall hides target 0 completely; target 1 is in the open.
        assert!((l[0] as f64 - ln4).abs() < 1e-6, "{name}: ln Ψ behind the wall {}", l[0]);
        assert_eq!(l[1], 0.0, "{name}: target 1 from (2, 2)");
        assert_eq!(l[2], 0.0, "{name}: target 0 from (8, 2)");
        // Only target 1 gives a gain from behind the wall; target 0 alone from the open side.
        let only_1 = {
            let mut s = scene.clone();
            s.targets.remove(0);
            ev.utilities(&s, &[behind], Task::Metric).unwrap()[0]
        };
        let u = ev.utilities(&scene, &[behind, open], Task::Metric).unwrap();
        assert!((u[0] - only_1).abs() <= 1e-5 * only_1.abs().max(1.0), "{name}: {} vs {only_1}", u[0]);
        assert!(u[1] > 0.0, "{name}: the open side sees target 0");
    }
}

#[test]
fn the_planner_never_proposes_a_view_inside_a_wall() {
    let scene = wall_scene();
    let map = scene.map.clone().unwrap();
    // Beside the wall (x ∈ [4, 4.2)), in a free cell: a pose inside it is refused.
    let pose = Viewpoint::planar(3.7, 3.0, 0.0);
    let mut ev = common::gpu::cpu_evaluator();
    for clearance in [0.0, 0.25] {
        let options = PlanOptions { samples: 20_000, budget: 1.5, seed: 3, clearance };
        let mut seen = Vec::new();
        let mut keep = |batch: &PlanBatch<'_>| {
            seen.extend_from_slice(batch.candidates);
            Ok(())
        };
        let plan = planner::plan_streamed(&mut ev, &scene, &pose, &options, Task::Metric, Some((&mut keep, false))).unwrap();
        assert_eq!(seen.len(), 20_000);
        for c in seen.iter().chain([&plan.view]) {
            assert!(map.is_free_within(&c.position, clearance), "{:?} is in or within {clearance} m of a wall", c.position);
            // The wall is x ∈ [4, 4.2), y < 4.5: a candidate keeps the clearance from it.
            let gap_x = (4.0 - c.position.x).max(c.position.x - 4.2).max(0.0);
            let gap_y = (c.position.y - 4.5).max(0.0);
            assert!(gap_x.hypot(gap_y) >= clearance, "{:?}", c.position);
        }
    }
}

#[test]
fn gpu_visibility_from_the_storage_buffer_and_staged_matches_reference() {
    // The clearance field in the storage buffer rather than the texture, and the candidates
    // through staging buffers in chunks (a discrete GPU's path: the utility's pairs by packed row).
    let mut options = common::gpu::test_options().staging_only().max_binding_bytes(64 << 10);
    options.map_in_buffer = true;
    let Some(mut gpu) = common::gpu::gpu_evaluator_with("gpu_visibility_from_the_storage_buffer_and_staged", options) else {
        return;
    };
    check_paths(&mut gpu);
}

#[test]
fn rays_past_a_software_adapters_loop_limit_are_refused_and_auto_falls_back() {
    // 64 rays of up to 2 000 cells a pair: beyond the 65 535 loop iterations lavapipe allows a
    // shader, so its GPU path must refuse rather than return rays cut short.
    let mut scene = map_scene(3, 2);
    scene.sensor.range = 1000.0;
    scene.factors.visibility.rays = Some(64);
    let cands = workloads::random_candidates(&scene, 300, 3);
    let Some(mut gpu) = common::gpu::gpu_evaluator_with("rays_past_a_software_adapters_loop_limit", common::gpu::test_options())
    else {
        return;
    };
    if !gpu.gpu().is_some_and(|g| g.is_software()) {
        return; // a real GPU has no such limit
    }
    for err in [gpu.log_psi_candidates(&scene, &cands).err(), gpu.utilities(&scene, &cands, Task::Metric).err()] {
        match err {
            Some(permap::PermapError::DoesNotFit(m)) => assert!(m.contains("65 535"), "{m}"),
            other => panic!("expected DoesNotFit naming the loop limit, got {other:?}"),
        }
    }
    let mut auto = Evaluator::with_options(BackendChoice::Auto, common::gpu::test_options()).unwrap();
    let mut cpu = common::gpu::cpu_evaluator();
    assert_eq!(auto.log_psi_candidates(&scene, &cands).unwrap(), cpu.log_psi_candidates(&scene, &cands).unwrap());
}
