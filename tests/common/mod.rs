//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod cli;
pub mod gpu;
pub mod measurements;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the built `permap` binary with `args` and extra environment variables.
pub fn permap_with_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_permap")).args(args).envs(env.iter().copied()).output().expect("the permap binary runs")
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

/// A seeded random scene (targets with class beliefs, occluders, lights, previous poses) as JSON.
pub fn random_scene_json(dims: usize, seed: u64) -> serde_json::Value {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let point = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f64> { (0..dims).map(|_| rng.random_range(-5.0..5.0)).collect() };
    let n_classes = rng.random_range(2..=16);
    let targets: Vec<serde_json::Value> = (0..rng.random_range(1..6))
        .map(|_| {
            let w: Vec<f64> = (0..n_classes).map(|_| rng.random_range(0.01..1.0)).collect();
            let s: f64 = w.iter().sum();
            let sd: f64 = rng.random_range(0.05..2.0);
            let cov: Vec<Vec<f64>> = (0..dims).map(|i| (0..dims).map(|j| if i == j { sd * sd } else { 0.0 }).collect()).collect();
            serde_json::json!({"position": point(&mut rng), "radius": rng.random_range(0.0..0.5), "covariance": cov,
                   "class_probs": w.iter().map(|v| v / s).collect::<Vec<_>>()})
        })
        .collect();
    let occluders: Vec<serde_json::Value> = (0..rng.random_range(0..5))
        .map(|_| serde_json::json!({"position": point(&mut rng), "radius": rng.random_range(0.0..1.0)}))
        .collect();
    let lights: Vec<serde_json::Value> =
        (0..rng.random_range(0..3)).map(|_| serde_json::json!({"position": point(&mut rng)})).collect();
    let poses: Vec<serde_json::Value> =
        (0..rng.random_range(0..4)).map(|_| serde_json::json!({"position": point(&mut rng)})).collect();
    serde_json::json!({"dims": dims, "bounds": {"min": vec![-6.0; dims], "max": vec![6.0; dims]}, "targets": targets,
           "occluders": occluders, "lights": lights, "previous_poses": poses})
}

/// The kept fuzz inputs of `target` (`fuzz/corpus/` and `fuzz/regressions/`), sorted.
pub fn fuzz_inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut files: Vec<PathBuf> = ["corpus", "regressions"]
        .iter()
        .filter_map(|kind| std::fs::read_dir(root.join(kind).join(target)).ok())
        .flatten()
        .map(|e| e.expect("a readable entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}
