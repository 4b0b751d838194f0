//! `permap plan`: the next best view in 2D and 3D, from sampled candidates or a file, streamed.

mod common;

use common::cli::*;
use common::s;
use permap::Scene;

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
