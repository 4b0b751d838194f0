//! Running the built `permap` binary in the command-line tests: success with its stdout, clean
//! one-line failures, and the files it writes.

use std::path::{Path, PathBuf};
use std::process::Output;

use permap::Scene;
use permap::model::factors as reference;
use permap::{Grid, TargetSelection};

pub fn examples(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join("scenes").join(name)
}

pub fn run(args: &[&str]) -> Output {
    super::permap_with_env(args, &[])
}

/// Runs and requires success; returns stdout.
pub fn ok(args: &[&str]) -> String {
    ok_with_env(args, &[])
}

/// Runs with extra environment variables and requires success; returns stdout.
pub fn ok_with_env(args: &[&str], env: &[(&str, &str)]) -> String {
    let out = super::permap_with_env(args, env);
    assert!(
        out.status.success(),
        "permap {} failed:\nstdout: {}\nstderr: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs and requires a clean failure: non-zero, one stderr line containing every `names`.
pub fn fails(args: &[&str], names: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "permap {} succeeded; expected a failure", args.join(" "));
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got {err:?}");
    for n in names {
        assert!(lines[0].contains(n), "the error {:?} does not name {n:?}", lines[0]);
    }
    err
}

pub fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.order(), npyz::Order::C);
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

pub fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

/// `|a - b| <= tol·max(1, |b|)` (MODEL.md's rule), skipping cells near a parabola boundary.
pub fn assert_close_to_reference(values: &[f64], scene: &Scene, grid: &Grid, sel: TargetSelection, log: bool) {
    let mut skipped = 0;
    for (i, &v) in values.iter().enumerate() {
        let q = grid.cell_centre(i);
        if reference::near_boundary_selected(scene, &q, sel) {
            skipped += 1;
            continue;
        }
        let r = reference::log_psi_selected(scene, &q, sel);
        let (got, want) = if log { (v, r) } else { (v.ln(), r) };
        assert!((got - want).abs() <= 1e-4 * want.abs().max(1.0), "cell {i} at {q:?}: got ln Ψ {got}, reference {want}");
    }
    assert!(skipped * 1000 <= values.len(), "{skipped} of {} cells near a boundary", values.len());
}

pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
