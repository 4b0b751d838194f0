//! Every input the fuzzers kept (`fuzz/corpus/`) and every one that once failed
//! (`fuzz/regressions/`) runs through the readers here as in the fuzz targets: a value or a clean
//! error, never a panic, and an accepted scene round-trips through its JSON.

use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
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

/// Runs `check` on every input of `target`, naming the inputs that panicked.
fn run_all(target: &str, check: impl Fn(&str) + std::panic::RefUnwindSafe) {
    let files = inputs(target);
    assert!(!files.is_empty(), "fuzz/corpus/{target} holds the fuzzer's corpus");
    let failed: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let data = std::fs::read(f).unwrap();
            let Ok(text) = std::str::from_utf8(&data) else { return None };
            std::panic::catch_unwind(|| check(text)).err().map(|_| f.display().to_string())
        })
        .collect();
    assert!(failed.is_empty(), "{} of {} {target} inputs panicked: {failed:?}", failed.len(), files.len());
}

#[test]
fn every_kept_scene_input_reads_or_fails_cleanly() {
    run_all("scene_json", |text| {
        if let Ok(scene) = permap::Scene::from_json_str(text, "<fuzz>") {
            let again = permap::Scene::from_json_str(&scene.to_json(), "<again>").expect("a valid scene round-trips");
            assert_eq!(scene.targets.len(), again.targets.len());
        }
    });
}

#[test]
fn every_kept_candidate_input_reads_or_fails_cleanly() {
    run_all("candidate_csv", |text| {
        for dims in [2, 3] {
            if let Ok(cands) = permap::scene::candidates::parse(text, dims, "<fuzz>") {
                assert!(cands.iter().all(|c| c.position.iter().all(|x| x.is_finite()) && c.yaw.is_finite()));
            }
        }
    });
}
