//! GPU failures degrade cleanly: under `--backend gpu` each is a `PermapError::Gpu` or
//! `DoesNotFit` (and the output vector is left empty); under `auto` the request is retried on the
//! fast CPU path, gives the CPU's values, and the evaluator says so. Provoked on lavapipe: a lost
//! device (the device destroyed through a test hook), a poll timeout of zero, and binding limits
//! too small for the scene.

mod common;

use permap::testkit::workloads::{standard_candidates, standard_scene};
use permap::{BackendChoice, Evaluator, GpuOptions, Grid, PermapError, TargetSelection, Task};

/// An evaluator of `choice` on the test adapter with `options`, or `None` after a SKIP.
fn evaluator(test: &str, choice: BackendChoice, options: GpuOptions) -> Option<Evaluator> {
    common::gpu::gpu_evaluator_with(test, options)?;
    Some(Evaluator::with_options(choice, options).expect("the adapter opened a moment ago"))
}

/// Every request of the standard workload: ln Ψ of candidates and of a grid, the utilities and the
/// best candidate (on 5 000 candidates, above the GPU's `auto` threshold).
fn requests(ev: &mut Evaluator) -> Vec<permap::Result<Vec<f32>>> {
    let scene = standard_scene(2, 11);
    let cands = standard_candidates(&scene, 5000, 11);
    let grid = Grid::for_scene(&scene, 48).unwrap();
    let mut out = vec![1.0];
    let into = ev.log_psi_candidates_into(&scene, &cands, &mut out).map(|()| out.clone());
    vec![
        into,
        ev.log_psi_grid(&scene, &grid, TargetSelection::Target(1)),
        ev.utilities(&scene, &cands, Task::Metric),
        ev.best(&scene, &cands, Task::Semantic).map(|b| vec![b.index as f32, b.utility as f32]),
    ]
}

fn cpu_answers() -> Vec<Vec<f32>> {
    requests(&mut common::gpu::cpu_evaluator()).into_iter().map(|r| r.unwrap()).collect()
}

/// Under `gpu` every request fails with a GPU error or one naming the limit; nothing half-written
/// comes back (the `_into` vector is emptied).
fn assert_all_fail(what: &str, ev: &mut Evaluator) {
    let scene = standard_scene(2, 11);
    let cands = standard_candidates(&scene, 5000, 11);
    let mut out = vec![1.0f32; 7];
    let err = ev.log_psi_candidates_into(&scene, &cands, &mut out).unwrap_err();
    assert!(out.is_empty(), "{what}: a failed request leaves its output empty");
    assert!(matches!(err, PermapError::Gpu(_) | PermapError::DoesNotFit(_)), "{what}: {err}");
    for (i, r) in requests(ev).into_iter().enumerate() {
        let err = r.expect_err(&format!("{what}: request {i} succeeded"));
        assert!(matches!(err, PermapError::Gpu(_) | PermapError::DoesNotFit(_)), "{what}: request {i}: {err}");
    }
}

/// Under `auto` every request succeeds with the fast CPU path's values, and the evaluator says it
/// fell back.
fn assert_all_recover(what: &str, ev: &mut Evaluator, want: &[Vec<f32>]) {
    for (i, (got, want)) in requests(ev).into_iter().zip(want).enumerate() {
        let got = got.unwrap_or_else(|e| panic!("{what}: request {i} failed under auto: {e}"));
        assert_eq!(&got, want, "{what}: request {i} equals the fast CPU path");
        assert!(got.iter().all(|v| !v.is_nan()), "{what}: no NaN escapes");
    }
    assert!(!ev.fallbacks().is_empty(), "{what}: the fallback is recorded");
    assert!(ev.describe().contains("retried on the fast CPU path after a GPU failure"), "{}", ev.describe());
}

#[test]
fn a_lost_device_is_an_error_under_gpu_and_the_cpu_path_under_auto() {
    let want = cpu_answers();
    let options = common::gpu::test_options();
    let Some(mut gpu) = evaluator("a_lost_device", BackendChoice::Gpu, options) else { return };
    assert!(requests(&mut gpu).into_iter().all(|r| r.is_ok()), "the device works before it is lost");
    gpu.gpu().unwrap().lose_device();
    assert_all_fail("lost device, gpu", &mut gpu);

    let mut auto = evaluator("a_lost_device", BackendChoice::Auto, options).unwrap();
    auto.gpu().unwrap().lose_device();
    assert_all_recover("lost device, auto", &mut auto, &want);
    assert!(!auto.uses_gpu(), "a lost device is given up");
    assert!(auto.fallbacks()[0].contains("GPU error"), "{:?}", auto.fallbacks());
}

#[test]
fn a_poll_timeout_is_an_error_under_gpu_and_the_cpu_path_under_auto() {
    let want = cpu_answers();
    let mut options = common::gpu::test_options();
    options.poll_timeout = Some(std::time::Duration::ZERO);
    let Some(mut gpu) = evaluator("a_poll_timeout", BackendChoice::Gpu, options) else { return };
    let scene = standard_scene(2, 11);
    let err = gpu.log_psi_candidates(&scene, &standard_candidates(&scene, 5000, 11)).unwrap_err();
    assert!(err.to_string().contains("waiting for the device"), "{err}");
    let mut auto = evaluator("a_poll_timeout", BackendChoice::Auto, options).unwrap();
    assert_all_recover("poll timeout, auto", &mut auto, &want);
}

#[test]
fn limits_too_small_for_the_scene_fall_back_under_auto() {
    let want = cpu_answers();
    // Bindings of 256 bytes hold not even the scene's parabolas.
    let options = common::gpu::test_options().max_binding_bytes(256);
    let Some(mut gpu) = evaluator("limits_too_small", BackendChoice::Gpu, options) else { return };
    assert_all_fail("tiny bindings, gpu", &mut gpu);
    let mut auto = evaluator("limits_too_small", BackendChoice::Auto, options).unwrap();
    assert_all_recover("tiny bindings, auto", &mut auto, &want);
    assert!(auto.uses_gpu(), "a request too large for the device does not give the device up");
    assert!(auto.fallbacks()[0].contains("does not fit"), "{:?}", auto.fallbacks());
}
