//! `permap experiment` and `permap demo`: the files they write, the floor-plan worlds, and the
//! memory limit.

mod common;

use std::path::PathBuf;

use common::cli::*;
use common::s;
use permap::Scene;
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

/// An unknown estimator is a one-line error naming it and the valid ones; the default estimator is
/// recorded in `summary.json`, its refused measurements are counted in `steps.csv`'s `rejected`
/// column, and no output holds a NaN or an infinity.
#[test]
fn experiment_estimator_bad_names_rejected_measurements_and_no_nan() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    fails(&["experiment", "--estimator", "kalman", "--envs", "1", "--steps", "1", "--out", s(&out)], &["kalman", "iekf", "ukf"]);
    assert!(!out.exists(), "a refused run wrote {}", out.display());
    ok(&[
        "experiment",
        "--task",
        "metric",
        "--methods",
        "Basic",
        "--envs",
        "10",
        "--steps",
        "20",
        "--no-plots",
        "--out",
        s(&out),
    ]);
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["config"]["estimator"], "iekf", "{summary}");
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let header: Vec<&str> = steps.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "rejected").expect("steps.csv has a rejected column");
    let rejected: usize = steps.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<usize>().unwrap()).sum();
    assert!(rejected > 0, "no measurement refused in 10 x 20 Basic runs: the case is not exercised");
    for name in ["steps.csv", "means.csv", "summary.json"] {
        let text = std::fs::read_to_string(out.join(name)).unwrap().to_ascii_lowercase();
        assert!(!text.contains("nan") && !text.contains("inf"), "{name} holds a NaN or an infinity");
    }
}

/// The iterated EKF's guards: a gate outside (0, 1) is a one-line error naming the option, and a
/// guarded run records both in `summary.json`'s config (a run without them records neither).
#[test]
fn experiment_iekf_guards_are_checked_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    for bad in ["0", "1", "1.5", "NaN"] {
        fails(&["experiment", "--iekf-gate", bad, "--envs", "1", "--steps", "1", "--out", s(&out)], &["--iekf-gate", bad]);
        assert!(!out.exists(), "a refused run wrote {}", out.display());
    }
    // The guards act in the iterated EKF only, and the filter objective replays it unguarded.
    let refused: [(&[&str], &[&str]); 3] = [
        (&["--estimator", "ekf", "--iekf-gate", "0.999"], &["--iekf-gate", "--estimator iekf"]),
        (&["--estimator", "ukf", "--iekf-min-range-guard"], &["--iekf-min-range-guard", "ukf"]),
        (
            &["--methods", "Complete,Calibrated", "--calibrate-metric", "filter", "--iekf-min-range-guard"],
            &["--calibrate-metric filter", "--iekf-min-range-guard"],
        ),
    ];
    for (extra, needles) in refused {
        let mut args = vec!["experiment", "--task", "metric", "--envs", "1", "--steps", "1", "--out", s(&out)];
        args.extend_from_slice(extra);
        fails(&args, needles);
        assert!(!out.exists(), "a refused run wrote {}", out.display());
    }
    let run = |extra: &[&str]| {
        let mut args = vec!["experiment", "--task", "metric", "--methods", "Complete", "--envs", "2", "--steps", "5"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--no-plots", "--backend", "cpu", "--out", s(&out)]);
        ok(&args);
        read_json(&out.join("summary.json"))["config"].clone()
    };
    let guarded = run(&["--iekf-gate", "0.999", "--iekf-min-range-guard"]);
    assert_eq!((guarded["iekf_consistency_gate"].as_f64(), guarded["iekf_min_range_guard"].as_bool()), (Some(0.999), Some(true)));
    let plain = run(&[]);
    assert!(plain.get("iekf_consistency_gate").is_none() && plain.get("iekf_min_range_guard").is_none(), "{plain}");
}
