//! The command line's paths and errors: `info`, `bench`, `verify`, the GPU backend and its absence,
//! every CPU instruction set, and clean failures on a bad scene.

mod common;

use common::cli::*;
use common::s;
use permap::Scene;
use permap::model::factors as reference;
use permap::{Grid, Reduction, TargetSelection};
#[test]
fn info_lists_the_adapters_and_the_choice_of_auto() {
    let stdout = ok(&["info"]);
    assert!(stdout.contains("auto"), "{stdout}");
}

#[test]
fn bench_measures_every_requested_row_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let stdout = ok(&[
        "bench",
        "--sizes",
        "200",
        "--grid2d",
        "16",
        "--grid3d",
        "8",
        "--paths",
        "reference,cpu",
        "--repeats",
        "1",
        "--json",
        s(&json),
    ]);
    assert!(stdout.contains("reference/cpu"), "the ratios between paths are printed: {stdout}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report["machine"].as_str().is_some_and(|m| !m.is_empty()));
    assert!(report["adapter"].is_string());
    let rows = report["rows"].as_array().unwrap();
    // 2 paths × (psi, utility, maps-psi, maps-utility, maps3d-psi, maps3d-utility at 200
    // candidates, grid2d, grid3d), and maps3d-read once (the reader runs on the CPU).
    assert_eq!(rows.len(), 17, "{rows:?}");
    for row in rows {
        assert!(["reference", "cpu"].contains(&row["path"].as_str().unwrap()));
        let workload = row["workload"].as_str().unwrap();
        let known =
            ["psi", "utility", "grid2d", "grid3d", "maps-psi", "maps-utility", "maps3d-read", "maps3d-psi", "maps3d-utility"];
        assert!(known.contains(&workload), "{workload}");
        assert!(row["seconds"].as_f64().unwrap() > 0.0);
        assert!(row["factor_evals_per_s"].as_f64().unwrap() > 0.0);
        // The maps ln Ψ rows say how many rays and cell steps a second they took.
        assert_eq!(row["rays_per_s"].as_f64().is_some_and(|r| r > 0.0), workload == "maps-psi", "{row:?}");
    }
    assert!(!run(&["bench", "--paths", "quantum"]).status.success(), "an unknown path is an error");
}

#[test]
fn verify_runs_and_reports() {
    let stdout = ok(&["verify", "--scenes", "2", "--seed", "5", "--backend", "cpu"]);
    assert!(stdout.to_lowercase().contains("pass"), "{stdout}");
}

#[test]
fn subcommands_fail_cleanly_on_a_bad_scene() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.json");
    std::fs::write(&bad, r#"{"dims": 2, "targets": [{"position": [1, 2], "raduis": 0.2}]}"#).unwrap();
    let out = dir.path().join("o");
    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, "x,y,heading\n1,1,0\n").unwrap();
    let png = out.join("m.png");
    let csv = out.join("p.csv");
    let json = out.join("b.json");
    for args in [
        vec!["map", "--scene", s(&bad), "--out", s(&png), "--backend", "cpu"],
        vec!["map", "--scene", s(&bad), "--out", s(&png), "--utility", "--backend", "cpu"],
        vec!["eval", "--scene", s(&bad), "--candidates", s(&cands), "--out", s(&csv), "--backend", "cpu"],
        vec!["plan", "--scene", s(&bad), "--pose", "1,1,0", "--out", s(&json), "--backend", "cpu"],
    ] {
        fails(&args, &["broken.json", "targets[0]", "raduis"]);
        assert!(!out.exists(), "{} created by {}", out.display(), args.join(" "));
    }
    // Usage errors are one line too, with exit status 2.
    let o = run(&["map", "--scene", s(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&o.stderr).lines().count(), 1, "{}", String::from_utf8_lossy(&o.stderr));
    fails(
        &["map", "--scene", s(&examples("teaser.json")), "--out", s(&png), "--target", "3", "--backend", "cpu"],
        &["--target 3", "teaser.json"],
    );
    fails(&["plan", "--scene", s(&examples("teaser.json")), "--pose", "1,1", "--backend", "cpu"], &["--pose"]);
    fails(&["map", "--scene", s(&examples("teaser.json")), "--out", s(&dir.path().join("m.jpg")), "--backend", "cpu"], &[".png"]);
    let room = examples("room3d.json");
    fails(
        &["map", "--scene", s(&room), "--out", s(&png), "--resolution", "8000", "--backend", "cpu"],
        &["--resolution 8000", "values"],
    );
    assert!(!out.exists());
}

#[test]
fn map_eval_and_plan_on_the_gpu_backend() {
    // The availability rule of tests/common/gpu.rs: no adapter gives a loud SKIP, or a failure
    // under PERMAP_REQUIRE_GPU=1. The binary is pointed at the same (fallback) adapter.
    let Some(ev) = common::gpu::gpu_evaluator_with("cli: --backend gpu", common::gpu::test_options()) else {
        return;
    };
    drop(ev);
    let env = [("PERMAP_FORCE_FALLBACK", "1")];
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let scene = Scene::load(&scene_path).unwrap();

    let png = dir.path().join("g.png");
    let npy = dir.path().join("g.npy");
    let stdout = ok_with_env(
        &[
            "map",
            "--scene",
            s(&scene_path),
            "--out",
            s(&png),
            "--values",
            s(&npy),
            "--resolution",
            "64",
            "--reduce",
            "max",
            "--backend",
            "gpu",
        ],
        &env,
    );
    assert!(stdout.contains("gpu"), "the map says it used the GPU: {stdout}");
    png_size(&png);
    let (shape, values) = read_npy(&npy);
    let grid = Grid::for_scene(&scene, 64).unwrap();
    assert_eq!(shape, vec![grid.ny as u64, grid.nx as u64]);
    assert_close_to_reference(&values, &scene, &grid, TargetSelection::Reduce(Reduction::Max), false);

    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, "x,y,heading\n1,1,0\n5.5,5.5,1.0\n8,2,3.0\n").unwrap();
    let csv = dir.path().join("psi.csv");
    ok_with_env(&["eval", "--scene", s(&scene_path), "--candidates", s(&cands), "--out", s(&csv), "--backend", "gpu"], &env);
    let vps = permap::scene::candidates::load(&cands, 2).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + vps.len() * scene.targets.len(), "one row per (candidate, target)");
    for (i, line) in text.lines().skip(1).enumerate() {
        let cells: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        let want = reference::log_psi(&scene, cells[1] as usize, &vps[cells[0] as usize].position);
        assert!((cells[3] - want).abs() <= 1e-4 * want.abs().max(1.0), "row {i}: {} vs {want}", cells[3]);
    }

    let best = dir.path().join("best.json");
    ok_with_env(
        &[
            "plan",
            "--scene",
            s(&scene_path),
            "--pose",
            "5,5,0",
            "--samples",
            "5000",
            "--seed",
            "2",
            "--out",
            s(&best),
            "--backend",
            "gpu",
        ],
        &env,
    );
    let gpu_plan = read_json(&best);
    assert!(gpu_plan["backend"].as_str().unwrap().starts_with("gpu"), "{}", gpu_plan["backend"]);
    let cpu_best = dir.path().join("cpu.json");
    ok(&[
        "plan",
        "--scene",
        s(&scene_path),
        "--pose",
        "5,5,0",
        "--samples",
        "5000",
        "--seed",
        "2",
        "--out",
        s(&cpu_best),
        "--backend",
        "cpu",
    ]);
    let cpu_plan = read_json(&cpu_best);
    let (ug, uc) = (gpu_plan["best"]["utility"].as_f64().unwrap(), cpu_plan["best"]["utility"].as_f64().unwrap());
    assert!((ug - uc).abs() <= 1e-4 * uc.abs().max(1.0), "GPU picks U = {ug}, CPU U = {uc}");
}

/// With no adapter (wgpu restricted to Metal, which Linux lacks), `--backend gpu` is a clear error
/// with no output, and `auto` falls back to the fast CPU path and says so.
#[cfg(target_os = "linux")]
#[test]
fn gpu_without_an_adapter_is_an_error_and_auto_falls_back() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("o").join("m.png");
    let scene = examples("teaser.json");
    let out = common::permap_with_env(
        &["map", "--scene", s(&scene), "--out", s(&png), "--resolution", "20", "--backend", "gpu"],
        &[("WGPU_BACKEND", "metal")],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.lines().any(|l| l.contains("--backend gpu") && l.contains("no GPU adapter")), "{err}");
    assert!(!dir.path().join("o").exists());
    let stdout =
        ok_with_env(&["map", "--scene", s(&scene), "--out", s(&png), "--resolution", "20"], &[("WGPU_BACKEND", "metal")]);
    assert!(stdout.contains("cpu:") && !stdout.contains("gpu:"), "auto without an adapter uses the CPU path: {stdout}");
    assert!(png.exists());
}

#[test]
fn every_cpu_instruction_set_passes_verify() {
    use permap::testkit::{Isa, detected_isa};
    let detected = detected_isa();
    for isa in [Isa::Baseline, Isa::Avx2, Isa::Avx512] {
        let args = ["verify", "--backend", "cpu", "--scenes", "32", "--seed", "5"];
        let out = ok_with_env(&args, &[("PERMAP_CPU_ISA", isa.name())]);
        let ran = isa.min(detected);
        assert!(
            out.contains(&format!("fast path ({})", ran.name())),
            "PERMAP_CPU_ISA={} should run {}:\n{out}",
            isa.name(),
            ran.name()
        );
        assert!(out.contains("verify: PASS"), "{}:\n{out}", isa.name());
        if ran != isa {
            eprintln!("NOTE: this CPU has no {}; PERMAP_CPU_ISA={} ran the {} path", isa.name(), isa.name(), ran.name());
        }
    }
}
