//! `permap map` and `permap eval`: the heatmaps and raw grids, the CSV of Ψ, and streaming a long
//! candidate file.

mod common;

use common::cli::*;
use common::s;
use permap::Scene;
use permap::model::factors as reference;
use permap::{Grid, Reduction, TargetSelection};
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

/// `map --utility` with the scene's `sensor.min_range`: the cells closer than it to the one target
/// gain nothing, the cells between it and the range do (the best of 16 headings sees the target
/// from each), and with `min_range` 0 the near cells gain too; a bad value is refused by name and
/// writes nothing.
#[test]
fn map_of_the_utility_keeps_the_minimum_range() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, min_range: f64| {
        let path = dir.path().join(name);
        let text = format!(
            r#"{{"dims": 2, "bounds": {{"min": [-3.0, -3.0], "max": [3.0, 3.0]}}, "targets": [{{"position": [0.0, 0.0]}}],
               "sensor": {{"min_range": {min_range}}}}}"#
        );
        std::fs::write(&path, text).unwrap();
        path
    };
    let grid_of = |scene_path: &std::path::Path| {
        let (png, npy) = (dir.path().join("u.png"), dir.path().join("u.npy"));
        let args = ["map", "--scene", s(scene_path), "--out", s(&png), "--utility", "--values", s(&npy)];
        ok(&[&args[..], &["--resolution", "40", "--headings", "16", "--backend", "cpu"]].concat());
        let grid = Grid::for_scene(&Scene::load(scene_path).unwrap(), 40).unwrap();
        let (_, u) = read_npy(&npy);
        (0..u.len()).map(|i| (grid.cell_centre(i).xy().norm(), u[i])).collect::<Vec<(f64, f64)>>()
    };
    let with = grid_of(&write("with.json", 1.5));
    let inside: Vec<f64> = with.iter().filter(|(r, _)| *r < 1.45).map(|&(_, u)| u).collect();
    let between: Vec<f64> = with.iter().filter(|(r, _)| *r > 1.55 && *r < 2.9).map(|&(_, u)| u).collect();
    assert!(inside.len() > 20 && inside.iter().all(|&u| u == 0.0), "a cell inside the minimum range gains");
    assert!(between.len() > 20 && between.iter().all(|&u| u > 0.0), "a cell between the ranges gains nothing");
    let without = grid_of(&write("without.json", 0.0));
    assert!(without.iter().filter(|(r, _)| *r < 1.45 && *r > 0.01).all(|&(_, u)| u > 0.0), "min_range 0: near cells gain");
    let out = dir.path().join("bad.png");
    fails(&["map", "--scene", s(&write("bad.json", -1.0)), "--out", s(&out), "--utility"], &["bad.json", "sensor.min_range"]);
    assert!(!out.exists());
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
