//! The GPU path splits work that exceeds the binding size or the workgroups-per-dimension limit:
//! a grid and candidate sets under tiny limits equal the unsplit run, and a request that cannot be
//! split small enough is `DoesNotFit`.

mod common;

use permap::GpuOptions;
use permap::testkit::{verify, workloads};
use permap::{Grid, PermapError, Reduction, TargetSelection, Task};

fn tiny() -> GpuOptions {
    // 4 KiB bindings (1024 floats) and 3 workgroups per dimension: many chunks, 2D dispatches.
    common::gpu::test_options().max_binding_bytes(4096).max_workgroups_per_dim(3)
}

#[test]
fn split_runs_equal_the_unsplit_run() {
    let Some(mut whole) = common::gpu::shared_gpu("split_runs_equal_the_unsplit_run") else {
        return;
    };
    let Some(mut split) = common::gpu::gpu_evaluator_with("split_runs_equal_the_unsplit_run", tiny()) else {
        return;
    };
    assert_eq!(split.gpu().unwrap().max_binding_bytes(), 4096);
    for i in 0..4 {
        let (mut scene, _, _, _) = verify::workload(5, i);
        if scene.map.is_some() {
            // The map's clearance field goes into a texture, outside the storage-binding limit:
            // the split run (its visibility pairs in chunks too) equals the whole one.
            let cands = workloads::random_candidates(&scene, 300, 17);
            assert_eq!(split.log_psi_candidates(&scene, &cands).unwrap(), whole.log_psi_candidates(&scene, &cands).unwrap());
            // In the storage buffer it is bound whole: under 4 KiB bindings it does not fit, and says so.
            let mut options = tiny();
            options.map_in_buffer = true;
            let mut buffered = common::gpu::gpu_evaluator_with("split_runs_equal_the_unsplit_run", options).unwrap();
            let err = buffered.log_psi_candidates(&scene, &cands).unwrap_err();
            assert!(matches!(&err, PermapError::DoesNotFit(m) if m.contains("map's cells")), "{err}");
            scene.map = None;
            scene.factors.visibility.enabled = false;
        }
        // 100 x 90 cells = 9000 values: 9 chunks of at most 1024, each a 2D dispatch.
        let grid = Grid::new(scene.dims, scene.bounds, 100, 30, 3).unwrap();
        for sel in [TargetSelection::Target(0), TargetSelection::Reduce(Reduction::Mean)] {
            let a = whole.log_psi_grid(&scene, &grid, sel).unwrap();
            let b = split.log_psi_grid(&scene, &grid, sel).unwrap();
            assert_eq!(a.len(), grid.cell_count());
            assert_eq!(a, b, "grid {sel:?} of scene {i}: the split run differs");
        }
        let cands = workloads::random_candidates(&scene, 3001, 17);
        let a = whole.log_psi_candidates(&scene, &cands).unwrap();
        let b = split.log_psi_candidates(&scene, &cands).unwrap();
        assert_eq!(a.len(), cands.len() * scene.targets.len());
        assert_eq!(a, b, "candidates of scene {i}: the split run differs");
        for task in verify::tasks_of(&scene) {
            let a = whole.utilities(&scene, &cands, task).unwrap();
            let b = split.utilities(&scene, &cands, task).unwrap();
            assert_eq!(a, b, "utilities {task:?} of scene {i}: the split run differs");
            let best_a = whole.best(&scene, &cands, task).unwrap();
            let best_b = split.best(&scene, &cands, task).unwrap();
            assert_eq!(best_a, best_b, "best {task:?} of scene {i}");
            let fast = permap::vocab::argmax(&a).unwrap();
            assert_eq!(best_a.index, fast.index, "the GPU argmax is the argmax of its utilities");
        }
    }
}

/// Where the adapter shares the host's memory (lavapipe does) the buffers are mapped directly; the
/// staging path of discrete GPUs, forced here, gives the same bits, split into chunks or not, and
/// so does the in-order use of mapped buffers of integrated GPUs.
#[test]
fn staged_and_mapped_transfers_agree() {
    let Some(mut mapped) = common::gpu::shared_gpu("staged_and_mapped_transfers_agree") else {
        return;
    };
    let staging = common::gpu::test_options().staging_only();
    let Some(mut staged) = common::gpu::gpu_evaluator_with("staged_and_mapped_transfers_agree", staging) else {
        return;
    };
    let Some(mut staged_split) = common::gpu::gpu_evaluator_with("staged_and_mapped_transfers_agree", tiny().staging_only())
    else {
        return;
    };
    let in_order = common::gpu::test_options().in_order_mapping();
    let Some(mut in_order) = common::gpu::gpu_evaluator_with("staged_and_mapped_transfers_agree", in_order) else {
        return;
    };
    assert!(!staged.gpu().unwrap().maps_buffers_directly());
    if mapped.gpu().unwrap().is_software() {
        assert!(mapped.gpu().unwrap().maps_buffers_directly(), "lavapipe shares the host's memory: buffers are mapped");
    }
    for i in 0..2 {
        let (scene, _, _, _) = verify::workload(5, i);
        let grid = Grid::new(scene.dims, scene.bounds, 100, 30, 3).unwrap();
        let a = mapped.log_psi_grid(&scene, &grid, TargetSelection::Target(0)).unwrap();
        let cands = workloads::random_candidates(&scene, 3001, 17);
        let b = mapped.log_psi_candidates(&scene, &cands).unwrap();
        let task = verify::tasks_of(&scene)[0];
        let c = mapped.utilities(&scene, &cands, task).unwrap();
        for ev in [&mut staged, &mut staged_split, &mut in_order] {
            assert_eq!(ev.log_psi_grid(&scene, &grid, TargetSelection::Target(0)).unwrap(), a, "grid of scene {i}");
            assert_eq!(ev.log_psi_candidates(&scene, &cands).unwrap(), b, "candidates of scene {i}");
            assert_eq!(ev.utilities(&scene, &cands, task).unwrap(), c, "utilities of scene {i}");
        }
    }
}

/// A grid of a scene with many targets: a chunk that spans two rows takes a whole plane of
/// blocks, whose reach masks (a word a target a block) outgrow a 4 KiB binding long before the
/// chunk's values do, so the chunks shrink to fit them.
#[test]
fn grid_chunks_shrink_to_fit_their_masks() {
    let Some(mut whole) = common::gpu::shared_gpu("grid_chunks_shrink_to_fit_their_masks") else {
        return;
    };
    // 4 KiB bindings, but the adapter's workgroup limit: the masks, not the dispatch, bound the chunks.
    let options = common::gpu::test_options().max_binding_bytes(4096);
    let Some(mut split) = common::gpu::gpu_evaluator_with("grid_chunks_shrink_to_fit_their_masks", options) else {
        return;
    };
    // 40 targets of one parabola each: arrays within 4 KiB, 41 or more mask words a block.
    let (mut scene, _, _, _) = verify::workload(5, 1);
    assert_eq!(scene.dims, 3);
    scene.factors.occlusion.enabled = true;
    scene.occluders.truncate(1);
    scene.lights.clear();
    let t = scene.targets[0].clone();
    scene.targets = (0..40)
        .map(|j| {
            let mut t = t.clone();
            t.position.x += 0.01 * j as f64;
            t
        })
        .collect();
    let grid = Grid::new(3, scene.bounds, 40, 40, 12).unwrap();
    let sel = TargetSelection::Reduce(Reduction::Max);
    let a = whole.log_psi_grid(&scene, &grid, sel).unwrap();
    let b = split.log_psi_grid(&scene, &grid, sel).unwrap();
    assert_eq!(a.len(), grid.cell_count());
    assert_eq!(a, b, "the split run differs");
}

#[test]
fn a_request_that_cannot_fit_is_does_not_fit() {
    let Some(mut split) = common::gpu::gpu_evaluator_with("a_request_that_cannot_fit_is_does_not_fit", tiny()) else {
        return;
    };
    // 5 targets x 4 bytes fit in 4 KiB, but a scene with more parabolas than a binding holds does not.
    let (mut scene, _, _, _) = verify::workload(5, 1);
    let t = scene.targets[0].clone();
    scene.factors.occlusion.enabled = true;
    scene.occluders.clear();
    for j in 0..200 {
        scene.occluders.push(permap::scene::Occluder {
            position: t.position + permap::scene::Vec3::new(0.01 * (j + 1) as f64, 0.3, 0.0),
            radius: 0.1,
        });
    }
    let cands = workloads::random_candidates(&scene, 10, 1);
    match split.log_psi_candidates(&scene, &cands) {
        Err(PermapError::DoesNotFit(msg)) => {
            assert!(msg.contains("binding"), "the message says why: {msg}")
        }
        other => panic!("expected DoesNotFit, got {other:?}"),
    }
    // Many targets: their array (and one candidate's outputs) exceed a binding.
    let (mut scene, _, _, _) = verify::workload(5, 0);
    scene.occluders.clear();
    let t = scene.targets[0].clone();
    scene.targets = (0..1100).map(|_| t.clone()).collect();
    let cands = workloads::random_candidates(&scene, 10, 1);
    match split.log_psi_candidates(&scene, &cands) {
        Err(PermapError::DoesNotFit(msg)) => {
            assert!(msg.contains("binding limit"), "the message says why: {msg}")
        }
        other => panic!("expected DoesNotFit, got {other:?}"),
    }
    let _ = Task::Metric;
}

/// `log_psi_candidates_into` (and `log_psi_grid_into`) a vector reused across calls of other
/// lengths (and holding stale values) gives the values of a fresh call, on the fast CPU path and on the GPU (mapped, staged
/// in chunks, and mapped but used in order, in chunks), and leaves the vector empty after an error.
#[test]
fn psi_into_a_reused_vector_equals_a_fresh_call() {
    let name = "psi_into_a_reused_vector_equals_a_fresh_call";
    let (Some(mut mapped), Some(mut split), Some(mut in_order)) = (
        common::gpu::gpu_evaluator_with(name, common::gpu::test_options()),
        common::gpu::gpu_evaluator_with(name, tiny().staging_only()),
        common::gpu::gpu_evaluator_with(name, tiny().in_order_mapping()),
    ) else {
        return;
    };
    let mut cpu = common::gpu::cpu_evaluator();
    let (scene, _, _, _) = verify::workload(7, 3);
    for ev in [&mut cpu, &mut mapped, &mut split, &mut in_order] {
        let mut out = vec![f32::NAN; 17];
        for (n, seed) in [(3000, 1), (700, 2), (3000, 3), (0, 4), (1200, 5)] {
            let cands = workloads::random_candidates(&scene, n, seed);
            ev.log_psi_candidates_into(&scene, &cands, &mut out).unwrap();
            let fresh = ev.log_psi_candidates(&scene, &cands).unwrap();
            assert_eq!(out.len(), n * scene.targets.len());
            assert!(out.iter().zip(&fresh).all(|(a, b)| a.to_bits() == b.to_bits()), "{}: {n} candidates", ev.describe());
        }
        // Grids likewise, into the same vector (of another length).
        for (nx, ny) in [(90, 40), (30, 20), (90, 40)] {
            let grid = Grid::new(scene.dims, scene.bounds, nx, ny, 3).unwrap();
            for sel in [TargetSelection::Target(1), TargetSelection::Reduce(Reduction::Max)] {
                ev.log_psi_grid_into(&scene, &grid, sel, &mut out).unwrap();
                let fresh = ev.log_psi_grid(&scene, &grid, sel).unwrap();
                assert_eq!(out.len(), grid.cell_count());
                assert!(out.iter().zip(&fresh).all(|(a, b)| a.to_bits() == b.to_bits()), "{}: grid {nx} x {ny}", ev.describe());
            }
        }
    }
    // An error leaves nothing half-written: a scene with more factors than 4 KiB bindings hold.
    let (mut big, _, _, _) = verify::workload(5, 0);
    let t = big.targets[0].clone();
    big.targets = (0..1100).map(|_| t.clone()).collect();
    let mut out = vec![1.0f32; 50];
    assert!(split.log_psi_candidates_into(&big, &workloads::random_candidates(&big, 10, 1), &mut out).is_err());
    assert!(out.is_empty(), "a failed call leaves the vector empty");
    let grid = Grid::new(big.dims, big.bounds, 20, 20, 3).unwrap();
    out.push(1.0);
    assert!(split.log_psi_grid_into(&big, &grid, TargetSelection::Target(0), &mut out).is_err());
    assert!(out.is_empty(), "a failed grid leaves the vector empty");
    out.push(1.0);
    assert!(mapped.log_psi_grid_into(&scene, &grid, TargetSelection::Target(99), &mut out).is_err(), "no target 99");
    assert!(out.is_empty(), "a refused grid leaves the vector empty");
}

#[test]
fn a_planning_loop_creates_nothing_new_after_the_first_call() {
    let Some(mut gpu) =
        common::gpu::gpu_evaluator_with("a_planning_loop_creates_nothing_new_after_the_first_call", common::gpu::test_options())
    else {
        return;
    };
    let (scene, _, _, _) = verify::workload(8, 2);
    let task = verify::tasks_of(&scene)[0];
    let sets: Vec<Vec<permap::Viewpoint>> = (0..8).map(|s| workloads::random_candidates(&scene, 100, s)).collect();
    let first = gpu.best(&scene, &sets[0], task).unwrap();
    let _ = gpu.utilities(&scene, &sets[0], task).unwrap();
    let _ = gpu.log_psi_candidates(&scene, &sets[0]).unwrap();
    let created = gpu.gpu().unwrap().buffers_created();
    let bind_groups = gpu.gpu().unwrap().bind_groups_created();
    let pipelines = gpu.gpu().unwrap().pipeline_sets_built();
    assert!(created > 0 && bind_groups > 0 && pipelines > 0);
    let mut last = first;
    for i in 0..2000 {
        last = gpu.best(&scene, &sets[i % sets.len()], task).unwrap();
        if i % 100 == 0 {
            let _ = gpu.utilities(&scene, &sets[i % sets.len()], task).unwrap();
            let _ = gpu.log_psi_candidates(&scene, &sets[i % sets.len()]).unwrap();
        }
    }
    assert_eq!(gpu.gpu().unwrap().buffers_created(), created, "the loop created new buffers");
    assert_eq!(gpu.gpu().unwrap().bind_groups_created(), bind_groups, "the loop created new bind groups");
    assert_eq!(gpu.gpu().unwrap().pipeline_sets_built(), pipelines, "the loop built new pipelines");
    // And the loop's answers are real: the same set gives the same best.
    assert_eq!(gpu.best(&scene, &sets[1999 % sets.len()], task).unwrap(), last);
    // A larger request grows the buffers (once), and the same size again creates nothing new.
    let big = workloads::random_candidates(&scene, 5000, 77);
    let _ = gpu.best(&scene, &big, task).unwrap();
    let grown = gpu.gpu().unwrap().buffers_created();
    assert!(grown > created, "a larger request must grow the candidate buffer");
    assert!(gpu.gpu().unwrap().bind_groups_created() > bind_groups, "a grown buffer needs a new bind group (the counter counts)");
    let _ = gpu.best(&scene, &big, task).unwrap();
    assert_eq!(gpu.gpu().unwrap().buffers_created(), grown);
}

#[test]
fn auto_and_cpu_choices_route_as_documented() {
    use permap::{AUTO_GPU_MIN_CANDIDATES, BackendChoice, Evaluator};
    assert_eq!("GPU".parse::<BackendChoice>().unwrap(), BackendChoice::Gpu);
    assert_eq!("semantic".parse::<Task>().unwrap(), Task::Semantic);
    assert!("fast".parse::<BackendChoice>().is_err());
    let cpu = Evaluator::new(BackendChoice::Cpu).unwrap();
    assert!(!cpu.uses_gpu() && cpu.describe().starts_with("cpu: fast path"));
    if common::gpu::shared_gpu("auto_and_cpu_choices_route_as_documented").is_none() {
        return;
    }
    let auto = Evaluator::with_options(BackendChoice::Auto, common::gpu::test_options()).unwrap();
    assert!(auto.uses_gpu(), "auto takes the adapter: {}", auto.describe());
    let software = auto.gpu().unwrap().is_software();
    assert!(auto.describe().starts_with("gpu: "), "{}", auto.describe());
    if software {
        assert!(auto.describe().contains("fast CPU path"), "{}", auto.describe());
    } else {
        assert!(auto.describe().contains(&AUTO_GPU_MIN_CANDIDATES.to_string()), "{}", auto.describe());
    }
    // The routing changes no result beyond the tolerance: auto and gpu agree on the best view.
    let (scene, _, _, _) = verify::workload(3, 4);
    let cands = workloads::random_candidates(&scene, 500, 3);
    let mut auto = auto;
    let mut gpu =
        common::gpu::gpu_evaluator_with("auto_and_cpu_choices_route_as_documented", common::gpu::test_options()).unwrap();
    let reference = permap::model::gain::utilities(&scene, &cands, Task::Metric);
    for ev in [&mut auto, &mut gpu] {
        let c = verify::check_best(ev, &scene, &cands, Task::Metric, &reference).unwrap();
        assert!(c.passed(), "{}: {}", ev.describe(), c.summary());
    }
}

/// A scene too large for the uniform scene arrays (5000 previous poses: 80 KB) runs through the
/// storage-buffer kernels and still agrees with the reference; the shared context then goes back
/// to the uniform kernels for the other tests' scenes.
#[test]
fn a_scene_larger_than_the_uniform_arrays_takes_the_storage_kernels() {
    use permap::scene::{Vec3, Viewpoint};
    use rand::{Rng, SeedableRng};
    let Some(mut gpu) = common::gpu::shared_gpu("a_scene_larger_than_the_uniform_arrays_takes_the_storage_kernels") else {
        return;
    };
    let mut cpu = common::gpu::cpu_evaluator();
    let mut scene = permap::testkit::workloads::standard_scene(2, 9);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let point = |rng: &mut rand_chacha::ChaCha8Rng| Vec3::new(rng.random_range(0.5..9.5), rng.random_range(0.5..9.5), 0.0);
    scene.previous_poses = (0..5000).map(|_| Viewpoint { position: point(&mut rng), yaw: 0.0, pitch: 0.0 }).collect();
    scene.factors.redundancy.sigma = 0.3;
    scene.validate("<large scene>").unwrap();
    let grid = Grid::new(2, scene.bounds, 40, 40, 1).unwrap();
    let cands = workloads::random_candidates(&scene, 300, 4);
    for ev in [&mut *gpu, &mut cpu] {
        let g = verify::check_grid(ev, &scene, &grid, TargetSelection::Target(0)).unwrap();
        assert!(g.passed(), "{}: grid: {}", ev.describe(), g.summary());
        let c = verify::check_candidates(ev, &scene, &cands).unwrap();
        assert!(c.passed(), "{}: candidates: {}", ev.describe(), c.summary());
        for task in [Task::Metric, Task::Semantic] {
            let u = verify::check_utilities(ev, &scene, &cands, task, None).unwrap();
            assert!(u.passed(), "{}: utilities {task:?}: {}", ev.describe(), u.summary());
        }
    }
}

#[test]
fn phase_timing_splits_a_call_and_changes_no_result() {
    let Some(mut gpu) =
        common::gpu::gpu_evaluator_with("phase_timing_splits_a_call_and_changes_no_result", common::gpu::test_options())
    else {
        return;
    };
    let scene = permap::testkit::workloads::standard_scene(2, 5);
    let cands = permap::testkit::workloads::standard_candidates(&scene, 50_000, 5);
    let untimed = gpu.best(&scene, &cands, Task::Metric).unwrap();
    assert_eq!(gpu.gpu().unwrap().phases(), permap::testkit::Phases::default(), "no phases while timing is off");
    gpu.gpu_mut().unwrap().set_phase_timing(true);
    let timed = gpu.best(&scene, &cands, Task::Metric).unwrap();
    let p = gpu.gpu().unwrap().phases();
    assert_eq!(timed, untimed, "timing must not change the answer");
    assert!(p.pack > 0.0 && p.upload > 0.0 && p.kernels > 0.0 && p.readback > 0.0, "{p:?}");
    let psi_untimed = {
        gpu.gpu_mut().unwrap().set_phase_timing(false);
        gpu.log_psi_candidates(&scene, &cands).unwrap()
    };
    gpu.gpu_mut().unwrap().set_phase_timing(true);
    assert_eq!(gpu.log_psi_candidates(&scene, &cands).unwrap(), psi_untimed);
    let q = gpu.gpu().unwrap().phases();
    assert!(q.kernels > 0.0 && q.readback > 0.0, "{q:?}");
}
