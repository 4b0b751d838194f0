//! The one place that decides whether the tests have a GPU adapter.
//!
//! The tests use the fallback (software) adapter, Mesa's lavapipe, so that they run the same on
//! every machine; `PERMAP_TEST_REAL_GPU=1` makes them take the preferred (real) adapter instead,
//! for a machine with a GPU. Without an adapter they print a loud SKIP, unless
//! `PERMAP_REQUIRE_GPU=1`, where the missing adapter is a failure.

use std::sync::{Mutex, OnceLock};

use permap::GpuOptions;
use permap::{BackendChoice, Evaluator};

/// The options of every GPU test: the fallback adapter (the preferred one under
/// `PERMAP_TEST_REAL_GPU=1`).
pub fn test_options() -> GpuOptions {
    let real = std::env::var("PERMAP_TEST_REAL_GPU").is_ok_and(|v| v == "1");
    let mut options = GpuOptions::default();
    options.force_fallback = !real;
    options
}

fn require_gpu() -> bool {
    std::env::var("PERMAP_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// A GPU evaluator with `options`, or `None` after a loud SKIP (a panic under `PERMAP_REQUIRE_GPU=1`).
pub fn gpu_evaluator_with(test: &str, options: GpuOptions) -> Option<Evaluator> {
    match Evaluator::with_options(BackendChoice::Gpu, options) {
        Ok(ev) => Some(ev),
        Err(e) => {
            if require_gpu() {
                panic!("{test}: PERMAP_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            loud_skip(&format!(
                "SKIP {test}: no GPU adapter ({e}); install Mesa's lavapipe, or set PERMAP_REQUIRE_GPU=1 to fail"
            ));
            None
        }
    }
}

/// The shared GPU evaluator of this test binary (built once: pipelines compile once), or `None`
/// after a loud SKIP.
pub fn shared_gpu(test: &str) -> Option<std::sync::MutexGuard<'static, Evaluator>> {
    static GPU: OnceLock<Option<Mutex<Evaluator>>> = OnceLock::new();
    let gpu = GPU.get_or_init(|| gpu_evaluator_with("the shared GPU evaluator", test_options()).map(Mutex::new));
    match gpu {
        Some(m) => Some(m.lock().unwrap_or_else(|e| e.into_inner())),
        None => {
            if require_gpu() {
                panic!("{test}: PERMAP_REQUIRE_GPU=1 but no GPU adapter");
            }
            loud_skip(&format!("SKIP {test}: no GPU adapter"));
            None
        }
    }
}

/// The fast CPU evaluator.
pub fn cpu_evaluator() -> Evaluator {
    Evaluator::new(BackendChoice::Cpu).expect("the CPU path always exists")
}

/// Prints a skip notice straight to the process's stderr: libtest captures `eprintln!` of passing
/// tests, which would hide the skip.
pub fn loud_skip(message: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "\n*** {message} ***\n");
}
