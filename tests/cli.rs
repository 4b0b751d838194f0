//! Every subcommand end to end on the example scenes, through the built binary; and clean failures.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::s;

use permap::Scene;
use permap::model::factors as reference;
use permap::{Grid, Reduction, TargetSelection};

fn examples(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join("scenes").join(name)
}

fn run(args: &[&str]) -> Output {
    common::permap_with_env(args, &[])
}

/// Runs and requires success; returns stdout.
fn ok(args: &[&str]) -> String {
    ok_with_env(args, &[])
}

/// Runs with extra environment variables and requires success; returns stdout.
fn ok_with_env(args: &[&str], env: &[(&str, &str)]) -> String {
    let out = common::permap_with_env(args, env);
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
fn fails(args: &[&str], names: &[&str]) -> String {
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

fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.order(), npyz::Order::C);
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

/// `|a - b| <= tol·max(1, |b|)` (MODEL.md's rule), skipping cells near a parabola boundary.
fn assert_close_to_reference(values: &[f64], scene: &Scene, grid: &Grid, sel: TargetSelection, log: bool) {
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

#[test]
fn map_writes_a_png_and_the_raw_grid_of_psi() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("teaser.png");
    let npy = dir.path().join("teaser.npy");
    let scene_path = examples("teaser.json");
    let stdout =
        ok(&["map", "--scene", s(&scene_path), "--out", s(&png), "--values", s(&npy), "--resolution", "60", "--backend", "cpu"]);
    assert!(stdout.contains("cpu"), "the map says which backend it used: {stdout}");
    let (w, h) = png_size(&png);
    assert!(w >= 600 && h >= 400, "{w}x{h}");
    let (shape, values) = read_npy(&npy);
    let scene = Scene::load(&scene_path).unwrap();
    let grid = Grid::for_scene(&scene, 60).unwrap();
    assert_eq!(shape, vec![grid.ny as u64, grid.nx as u64]);
    assert!(values.iter().all(|&v| v >= 1.0 - 1e-6), "Ψ >= 1 everywhere");
    assert!(values.iter().any(|&v| v > 1.5), "the teaser's factors raise Ψ somewhere");
    assert_close_to_reference(&values, &scene, &grid, TargetSelection::Target(0), false);
}

#[test]
fn map_log_reduce_and_target_selection() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let scene = Scene::load(&scene_path).unwrap();
    let grid = Grid::for_scene(&scene, 40).unwrap();
    for (flags, sel) in [
        (vec!["--reduce", "max"], TargetSelection::Reduce(Reduction::Max)),
        (vec!["--reduce", "min"], TargetSelection::Reduce(Reduction::Min)),
        (vec!["--reduce", "mean"], TargetSelection::Reduce(Reduction::Mean)),
        (vec!["--target", "2"], TargetSelection::Target(2)),
    ] {
        let png = dir.path().join("m.png");
        let npy = dir.path().join("m.npy");
        let mut args = vec![
            "map",
            "--scene",
            s(&scene_path),
            "--out",
            s(&png),
            "--values",
            s(&npy),
            "--resolution",
            "40",
            "--log",
            "--backend",
            "cpu",
        ];
        args.extend(flags.iter().copied());
        ok(&args);
        png_size(&png);
        let (shape, values) = read_npy(&npy);
        assert_eq!(shape, vec![grid.ny as u64, grid.nx as u64]);
        assert_close_to_reference(&values, &scene, &grid, sel, true);
    }
}

#[test]
fn map_of_a_3d_scene_as_slice_and_max_projection() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("room3d.json");
    let scene = Scene::load(&scene_path).unwrap();
    let grid = Grid::for_scene(&scene, 24).unwrap();
    assert_eq!(grid.dims, 3);
    for flags in [vec!["--slice-z", "1.0"], vec!["--max-projection"], vec![]] {
        let png = dir.path().join("r.png");
        let npy = dir.path().join("r.npy");
        let mut args = vec![
            "map",
            "--scene",
            s(&scene_path),
            "--out",
            s(&png),
            "--values",
            s(&npy),
            "--resolution",
            "24",
            "--backend",
            "cpu",
        ];
        args.extend(flags.iter().copied());
        ok(&args);
        png_size(&png);
        let (shape, values) = read_npy(&npy);
        assert_eq!(shape, vec![grid.nz as u64, grid.ny as u64, grid.nx as u64]);
        assert_close_to_reference(&values, &scene, &grid, TargetSelection::Reduce(Reduction::Mean), false);
    }
    fails(
        &["map", "--scene", s(&scene_path), "--out", s(&dir.path().join("x.png")), "--slice-z", "7", "--backend", "cpu"],
        &["--slice-z"],
    );
    assert!(!dir.path().join("x.png").exists());
}

#[test]
fn map_of_the_utility_with_and_without_a_heading() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("teaser.json");
    let scene = Scene::load(&scene_path).unwrap();
    let fixed = dir.path().join("u1.npy");
    let best = dir.path().join("u16.npy");
    for (npy, extra) in [(&fixed, vec!["--heading", "0.785"]), (&best, vec!["--headings", "8"])] {
        let png = dir.path().join("u.png");
        let mut args = vec![
            "map",
            "--scene",
            s(&scene_path),
            "--out",
            s(&png),
            "--utility",
            "--values",
            s(npy),
            "--resolution",
            "30",
            "--backend",
            "cpu",
        ];
        args.extend(extra.iter().copied());
        ok(&args);
        png_size(&png);
    }
    let (shape, u1) = read_npy(&fixed);
    let (_, u8) = read_npy(&best);
    let grid = Grid::for_scene(&scene, 30).unwrap();
    assert_eq!(shape, vec![grid.ny as u64, grid.nx as u64]);
    assert!(u1.iter().all(|&u| u >= 0.0) && u1.iter().any(|&u| u > 0.0), "gains are >= 0 and some cell sees the target");
    // The best over 8 headings (which include 0.785 ≈ π/4) is at least the fixed heading's value.
    for (a, b) in u1.iter().zip(&u8) {
        assert!(*b >= *a - 1e-3 * a.abs().max(1.0), "best over headings {b} < fixed heading {a}");
    }
    // Spot-check cells against the f64 reference of the gain.
    for i in (0..u1.len()).step_by(37) {
        let mut q = grid.cell_centre(i);
        q.z = 0.0;
        let view = permap::Viewpoint { position: q, yaw: 0.785, pitch: 0.0 };
        let want = permap::model::gain::utility(&scene, &view, permap::Task::Metric);
        let margin_ok =
            scene.targets.iter().all(|t| permap::model::sensor::visibility_margin(&scene, &view, &t.position).abs() > 1e-5);
        if margin_ok {
            assert!((u1[i] - want).abs() <= 1e-4 * want.abs().max(1.0), "cell {i}: {} vs reference {want}", u1[i]);
        }
    }
    let bad = dir.path().join("bad.png");
    fails(
        &["map", "--scene", s(&examples("teaser.json")), "--out", s(&bad), "--utility", "--log", "--backend", "cpu"],
        &["--log"],
    );
    assert!(!bad.exists());
}

#[test]
fn eval_writes_psi_for_every_candidate_and_target() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let scene = Scene::load(&scene_path).unwrap();
    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, "x,y,heading\n1,1,0\n5.5,5.5,1.0\n8,2,3.0\n4.1,7.2,-1\n").unwrap();
    let out = dir.path().join("sub").join("psi.csv");
    ok(&["eval", "--scene", s(&scene_path), "--candidates", s(&cands), "--out", s(&out), "--backend", "cpu"]);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("candidate,target,psi,log_psi"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|c| c.parse().unwrap()).collect()).collect();
    let vps = permap::scene::candidates::load(&cands, 2).unwrap();
    assert_eq!(rows.len(), vps.len() * scene.targets.len());
    for (i, r) in rows.iter().enumerate() {
        let (c, k) = (i / scene.targets.len(), i % scene.targets.len());
        assert_eq!((r[0] as usize, r[1] as usize), (c, k));
        let want = reference::log_psi(&scene, k, &vps[c].position);
        assert!((r[3] - want).abs() <= 1e-4 * want.abs().max(1.0), "row {i}: {} vs {want}", r[3]);
        assert_eq!(r[2], r[3].exp(), "psi = exp(log_psi)");
    }
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn plan_picks_the_candidate_with_the_largest_utility() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let best = dir.path().join("best.json");
    let utilities = dir.path().join("u.csv");
    let stdout = ok(&[
        "plan",
        "--scene",
        s(&scene_path),
        "--pose",
        "5,5,0",
        "--samples",
        "200",
        "--budget",
        "2",
        "--seed",
        "3",
        "--out",
        s(&best),
        "--utilities",
        s(&utilities),
        "--backend",
        "cpu",
    ]);
    assert!(stdout.contains("best of 200 candidates"), "{stdout}");
    let j = read_json(&best);
    assert_eq!(j["candidates"], 200);
    assert_eq!(j["task"], "metric");
    assert!(j["backend"].as_str().unwrap().starts_with("cpu"), "{}", j["backend"]);
    let b = &j["best"];
    let index = b["index"].as_u64().unwrap() as usize;
    let u: Vec<f64> = std::fs::read_to_string(&utilities)
        .unwrap()
        .lines()
        .skip(1)
        .enumerate()
        .map(|(i, l)| {
            let (c, v) = l.split_once(',').unwrap();
            assert_eq!(c.parse::<usize>().unwrap(), i);
            v.parse().unwrap()
        })
        .collect();
    assert_eq!(u.len(), 200);
    let max = u.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(u[index] >= max - 1e-4 * max.abs().max(1.0), "chosen {index} with U {} but the max is {max}", u[index]);
    let gains: Vec<f64> = b["gains"].as_array().unwrap().iter().map(|g| g.as_f64().unwrap()).collect();
    assert_eq!(gains.len(), 4);
    let utility = b["utility"].as_f64().unwrap();
    assert!((gains.iter().sum::<f64>() - utility).abs() <= 1e-9 * utility.abs().max(1.0));
    let pos = b["position"].as_array().unwrap();
    assert_eq!(pos.len(), 2);
    let (x, y) = (pos[0].as_f64().unwrap(), pos[1].as_f64().unwrap());
    assert!(((x - 5.0).powi(2) + (y - 5.0).powi(2)).sqrt() <= 2.0 + 1e-9, "within the budget");
    assert!(b["heading"].is_f64());

    // The same seed gives the same plan; the semantic task runs too.
    let again = dir.path().join("again.json");
    ok(&[
        "plan",
        "--scene",
        s(&scene_path),
        "--pose",
        "5,5,0",
        "--samples",
        "200",
        "--seed",
        "3",
        "--out",
        s(&again),
        "--backend",
        "cpu",
    ]);
    assert_eq!(read_json(&again)["best"], j["best"]);
    let sem = dir.path().join("sem.json");
    ok(&["plan", "--scene", s(&scene_path), "--pose", "5,5,0", "--task", "semantic", "--out", s(&sem), "--backend", "cpu"]);
    assert_eq!(read_json(&sem)["task"], "semantic");
}

#[test]
fn plan_in_3d_and_from_a_candidate_file() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("room3d.json");
    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, "x,y,z,yaw,pitch\n4,1,1,-1.57,0\n1,4.5,1,0,0\n7,5,1,0,0\n").unwrap();
    let best = dir.path().join("best.json");
    ok(&[
        "plan",
        "--scene",
        s(&scene_path),
        "--pose",
        "4,3,1.5,0,0",
        "--candidates",
        s(&cands),
        "--out",
        s(&best),
        "--backend",
        "cpu",
    ]);
    let j = read_json(&best);
    assert_eq!(j["candidates"], 3);
    assert_eq!(j["best"]["position"].as_array().unwrap().len(), 3);
    assert!(j["best"]["yaw"].is_f64() && j["best"]["pitch"].is_f64());
    assert!(j["best"].get("heading").is_none());
    // Target 0 at (2, 4.5, 0.9) is 1 m in front of candidate 1; candidates 0 and 2 face walls.
    assert_eq!(j["best"]["index"], 1);
    fails(
        &["plan", "--scene", s(&scene_path), "--pose", "4,3,0", "--out", s(&dir.path().join("x.json")), "--backend", "cpu"],
        &["--pose", "x,y,z,yaw,pitch"],
    );
    assert!(!dir.path().join("x.json").exists());
}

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
    // 2 paths × (psi, utility, maps-psi, maps-utility at 200 candidates, grid2d, grid3d).
    assert_eq!(rows.len(), 12, "{rows:?}");
    for row in rows {
        assert!(["reference", "cpu"].contains(&row["path"].as_str().unwrap()));
        let workload = row["workload"].as_str().unwrap();
        assert!(["psi", "utility", "grid2d", "grid3d", "maps-psi", "maps-utility"].contains(&workload), "{workload}");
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
fn experiment_writes_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    ok(&["experiment", "--task", "all", "--envs", "2", "--steps", "3", "--seed", "1", "--out", s(&out)]);
    assert!(out.join("steps.csv").exists());
    let summary = read_json(&out.join("summary.json"));
    assert!(summary["metric"]["Complete"]["final_nees"].is_number(), "{summary}");
    assert!(summary["semantic"]["Basic"]["final_accuracy"].is_number(), "{summary}");
    let pngs =
        std::fs::read_dir(&out).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png")).count();
    assert!(pngs >= 3, "{pngs} plots");
    // A file where the folder should be: a clean failure.
    let file = dir.path().join("afile");
    std::fs::write(&file, "x").unwrap();
    fails(&["experiment", "--envs", "1", "--steps", "1", "--out", s(&file)], &["afile"]);
}

#[test]
fn experiment_world_maps_runs_the_map_methods_and_circles_stay_the_default() {
    let dir = tempfile::tempdir().unwrap();
    let maps = dir.path().join("maps");
    let stdout = ok(&["experiment", "--world", "maps", "--envs", "1", "--steps", "2", "--out", s(&maps)]);
    assert!(stdout.contains("CompleteVisibility"), "{stdout}");
    let summary = read_json(&maps.join("summary.json"));
    assert_eq!(summary["config"]["world_kind"], "maps", "{summary}");
    assert_eq!(summary["config"]["methods"], serde_json::json!(["Basic", "Visibility", "Complete", "CompleteVisibility"]));
    for name in ["env_metric_Visibility.png", "env_semantic_CompleteVisibility.png"] {
        png_size(&maps.join(name));
    }
    // Without --world: the paper's circles and its five methods.
    let circles = dir.path().join("circles");
    ok(&["experiment", "--task", "metric", "--envs", "1", "--steps", "1", "--no-plots", "--out", s(&circles)]);
    let summary = read_json(&circles.join("summary.json"));
    assert_eq!(summary["config"]["world_kind"], "circles");
    assert_eq!(summary["config"]["methods"].as_array().unwrap().len(), 5);
    // The visibility methods need a map.
    let none = dir.path().join("none");
    fails(&["experiment", "--methods", "Basic,Visibility", "--out", s(&none)], &["Visibility", "--world maps"]);
    assert!(!none.exists(), "nothing is written for a refused configuration");
    let bad = run(&["experiment", "--world", "hexagons", "--out", s(&none)]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("hexagons"));
}

#[test]
fn demo_writes_everything_it_lists() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let stdout = ok(&["demo", "--out", s(&out), "--backend", "cpu"]);
    assert!(stdout.contains("cpu"), "the demo says which backend it used: {stdout}");
    let listed: Vec<PathBuf> = stdout
        .lines()
        .filter_map(|l| l.trim().strip_prefix("wrote "))
        .map(|p| PathBuf::from(p.split_whitespace().next().unwrap()))
        .collect();
    assert!(listed.len() >= 10, "{stdout}");
    for p in &listed {
        assert!(p.exists(), "{} is listed but missing", p.display());
        if p.extension().is_some_and(|e| e == "png") {
            png_size(p);
        }
    }
    let plan = read_json(&out.join("teaser_plan_metric.json"));
    assert!(plan["best"]["utility"].as_f64().unwrap() > 0.0, "{plan}");
    assert!(out.join("experiment").join("summary.json").exists());
    for name in [
        "teaser_psi.png",
        "teaser_log_psi.png",
        "room3d_psi_slice.png",
        "room3d_psi_max.png",
        "teaser_utility.png",
        "office_log_psi.png",
        "office_utility.png",
    ] {
        assert!(listed.iter().any(|p| p.ends_with(name)), "{name} not listed in {stdout}");
    }
    // The office scene written beside its map reads back as the example does.
    let office = Scene::load(out.join("office/scenes/office.json")).unwrap();
    assert_eq!(office.map.as_ref().unwrap().size, [400, 240, 1]);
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

/// A sampled plan larger than one batch streams: its utilities CSV has a row for every candidate
/// in order and agrees with the chosen view; a plan whose region runs out of room fails with one
/// line and leaves neither file behind (the rows written so far are discarded).
#[test]
fn a_large_sampled_plan_streams_its_utilities_and_fails_without_leftovers() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let (best, utilities) = (dir.path().join("best.json"), dir.path().join("u.csv"));
    let n = 300_000;
    let args = |pose: &str, budget: &str| {
        vec![
            "plan".to_string(),
            "--scene".into(),
            s(&scene_path).into(),
            "--pose".into(),
            pose.into(),
            "--samples".into(),
            n.to_string(),
            "--budget".into(),
            budget.into(),
            "--out".into(),
            s(&best).into(),
            "--utilities".into(),
            s(&utilities).into(),
            "--backend".into(),
            "cpu".into(),
        ]
    };
    let a = args("5,5,0", "2");
    ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let j = read_json(&best);
    assert_eq!(j["candidates"], n);
    let text = std::fs::read_to_string(&utilities).unwrap();
    let rows: Vec<(usize, f64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let (c, v) = l.split_once(',').unwrap();
            (c.parse().unwrap(), v.parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len(), n);
    assert!(rows.iter().enumerate().all(|(i, &(c, _))| c == i), "rows in candidate order");
    let index = j["best"]["index"].as_u64().unwrap() as usize;
    let top = rows.iter().map(|r| r.1).fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(rows[index].1, top, "the chosen candidate has the largest utility of the CSV");
    assert_eq!(rows.iter().position(|r| r.1 == top), Some(index), "ties go to the lowest index");

    std::fs::remove_file(&best).unwrap();
    std::fs::remove_file(&utilities).unwrap();
    // A budget of 0 at a pose inside an occluder: no feasible draw at all.
    let scene: Scene = Scene::load(&scene_path).unwrap();
    let o = &scene.occluders[0];
    let b = args(&format!("{},{},0", o.position.x, o.position.y), "0");
    fails(&b.iter().map(String::as_str).collect::<Vec<_>>(), &["could draw only 0 of 300000"]);
    assert!(!best.exists() && !utilities.exists(), "nothing written after a failed plan");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(leftovers.is_empty(), "no temporary file left: {leftovers:?}");
}

/// `eval` of a file longer than one batch writes the same rows as the evaluator gives for the
/// whole file at once; a bad row far into the file fails with its row number and leaves no file.
#[test]
fn eval_streams_a_long_file_and_fails_without_leftovers() {
    use permap::testkit::workloads::random_candidates;
    let dir = tempfile::tempdir().unwrap();
    let scene_path = examples("multi.json");
    let scene = Scene::load(&scene_path).unwrap();
    let vps = random_candidates(&scene, 150_000, 4);
    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, permap::scene::candidates::to_csv(&vps, 2)).unwrap();
    let vps = permap::scene::candidates::load(&cands, 2).unwrap();
    let out = dir.path().join("psi.csv");
    ok(&["eval", "--scene", s(&scene_path), "--candidates", s(&cands), "--out", s(&out), "--backend", "cpu"]);
    let mut ev = permap::Evaluator::new(permap::BackendChoice::Cpu).unwrap();
    let want = ev.log_psi_candidates(&scene, &vps).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), want.len());
    let nt = scene.targets.len();
    for i in [0, 1, 65_535 * nt, 65_536 * nt, 65_536 * nt + 1, want.len() - 1] {
        let cells: Vec<&str> = rows[i].split(',').collect();
        assert_eq!((cells[0].parse::<usize>().unwrap(), cells[1].parse::<usize>().unwrap()), (i / nt, i % nt), "row {i}");
        assert_eq!(cells[3].parse::<f64>().unwrap(), want[i] as f64, "row {i}");
    }

    std::fs::remove_file(&out).unwrap();
    let mut text = std::fs::read_to_string(&cands).unwrap();
    text.push_str("1,2,x\n");
    std::fs::write(&cands, text).unwrap();
    fails(
        &["eval", "--scene", s(&scene_path), "--candidates", s(&cands), "--out", s(&out), "--backend", "cpu"],
        &["row 150001", "heading"],
    );
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("c.csv")], "no output and no temporary file");
}

/// A wall of 600 occluders makes Ψ overflow `f64` behind it: `map` prints the range in scientific
/// notation, says how many cells overflowed, and draws them (at the top of the scale).
#[test]
fn map_of_an_overflowing_psi_prints_sensible_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let occluders: Vec<serde_json::Value> =
        (0..600).map(|i| serde_json::json!({"position": [3.0 + 0.001 * i as f64, 5.0], "radius": 0.05})).collect();
    let scene = serde_json::json!({"dims": 2, "bounds": {"min": [0, 0], "max": [10, 10]},
        "targets": [{"position": [5, 5], "radius": 0.3}], "occluders": occluders});
    let path = dir.path().join("wall.json");
    std::fs::write(&path, scene.to_string()).unwrap();
    let png = dir.path().join("wall.png");
    let stdout = ok(&["map", "--scene", s(&path), "--out", s(&png), "--resolution", "100", "--backend", "cpu"]);
    assert!(stdout.contains("Ψ exceeds f64"), "{stdout}");
    let range = stdout.lines().find(|l| l.trim_start().starts_with("range")).unwrap();
    assert!(range.len() < 40 && range.contains('e'), "a short, scientific range: {range:?}");
    assert!(png_size(&png).0 > 0);
}

#[test]
fn max_memory_refuses_larger_requests_before_they_start() {
    let dir = tempfile::tempdir().unwrap();
    let teaser = examples("teaser.json");
    let png = dir.path().join("m.png");
    // A 400 x 400 map of ln Psi needs more than 100 KiB; with 1 GiB it runs.
    fails(
        &["map", "--scene", s(&teaser), "--out", s(&png), "--backend", "cpu", "--max-memory", "100KiB"],
        &["not enough memory", "needs", "100.0 KiB is the memory limit"],
    );
    assert!(!png.exists(), "nothing written");
    ok(&["map", "--scene", s(&teaser), "--out", s(&png), "--backend", "cpu", "--max-memory", "1GiB"]);
    assert!(png.exists());
    // The office map's image is read under the same limit.
    let office = examples("office.json");
    fails(
        &["map", "--scene", s(&office), "--out", s(&dir.path().join("o.png")), "--max-memory", "10KiB"],
        &["office.pgm", "not enough memory"],
    );
    fails(&["map", "--scene", s(&teaser), "--out", s(&png), "--max-memory", "lots"], &["--max-memory", "'lots' is not a size"]);
    fails(&["map", "--scene", s(&teaser), "--out", s(&png), "--max-memory", "0"], &["--max-memory", "0 bytes"]);
}

#[test]
fn an_experiment_larger_than_the_memory_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    fails(
        &["experiment", "--envs", "1000000000", "--steps", "1000000000", "--out", s(&out), "--backend", "cpu"],
        &["not enough memory", "an experiment of 10000000000 runs of 1000000000 steps needs"],
    );
    assert!(!out.exists(), "no folder made");
}
