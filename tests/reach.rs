//! Reachable views: the geodesic field over a map's free cells, the paths along it, the candidates
//! drawn from it, and plans from every pose of the office example that a robot can carry out.

mod common;

use std::path::Path;
use std::sync::Arc;

use permap::planner::{self, PlanOptions};
use permap::scene::geodesic::{ReachField, ReachInput, path_length};
use permap::scene::{Cell, OccupancyMap, Scene, Vec3, Viewpoint};
use permap::{BackendChoice, Evaluator, Task};

fn office() -> Scene {
    Scene::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenes/office.json")).unwrap()
}

/// Whether the polyline passes only through free cells, checked at points `step` apart along every
/// segment (and at its ends): the cell of each point must be free.
fn crosses_only_free_cells(map: &OccupancyMap, path: &[Vec3], step: f64) -> Result<(), String> {
    for w in path.windows(2) {
        let n = ((w[1] - w[0]).norm() / step).ceil().max(1.0) as usize;
        for s in 0..=n {
            let p = w[0] + (w[1] - w[0]) * (s as f64 / n as f64);
            if !map.is_free_at(&p) {
                return Err(format!("the point {:?} of the segment {:?} -> {:?} is not in a free cell", p, w[0], w[1]));
            }
        }
    }
    Ok(())
}

/// A 10 m × 6 m room split by a wall at x ∈ [5, 5.2) with a door at y ∈ [4, 5).
fn door_scene() -> Scene {
    let (nx, ny) = (100, 60);
    let mut cells = vec![Cell::Free; nx * ny];
    for j in 0..ny {
        if (40..50).contains(&j) {
            continue;
        }
        for i in 50..52 {
            cells[j * nx + i] = Cell::Occupied;
        }
    }
    let map = OccupancyMap::new(2, [nx, ny, 1], Vec3::zeros(), 0.1, cells).unwrap();
    let mut scene = Scene::from_json_str(
        r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [10, 6]},
            "targets": [{"position": [7.0, 1.0], "radius": 0.2, "covariance": [[0.5, 0], [0, 0.5]]}],
            "sensor": {"range": 8.0, "fov_deg": 360}}"#,
        "<door>",
    )
    .unwrap();
    scene.map = Some(Arc::new(map));
    scene.factors.visibility.enabled = true;
    scene
}

#[test]
fn the_field_goes_round_a_wall_through_its_door() {
    let scene = door_scene();
    let start = Vec3::new(4.0, 1.0, 0.0);
    let field = ReachField::compute(&scene, &start, 0.0, f64::INFINITY).unwrap();
    let behind = Vec3::new(6.5, 1.0, 0.0);
    let d = field.distance(&behind).unwrap();
    // Through the door's nearest corner (5, 4) and its far side (5.2, 4): at least that far.
    let detour = (Vec3::new(5.0, 4.0, 0.0) - start).norm() + 0.2 + (behind - Vec3::new(5.2, 4.0, 0.0)).norm();
    assert!(d >= detour - 1e-9, "{d} < {detour}");
    assert!(d <= 1.03 * detour + 0.2, "{d} is far beyond the detour {detour}");
    let path = field.path_to(&behind).unwrap();
    assert_eq!(path[0], start);
    assert_eq!(*path.last().unwrap(), behind);
    assert!(path_length(&path) <= d + 1e-9);
    crosses_only_free_cells(scene.map.as_ref().unwrap(), &path, 0.005).unwrap();
    assert!(path.iter().any(|p| p.y > 3.9), "the path goes through the door: {path:?}");
    // Within a budget shorter than the detour, the far side is out of reach; the near side is not.
    let short = ReachField::compute(&scene, &start, 0.0, 4.0).unwrap();
    assert_eq!(short.distance(&behind), None);
    assert!(short.path_to(&behind).is_none());
    // Straight along a row: the graph distance between the two cells' centres, plus the pieces
    // inside the start's and the point's cells (each at most half a cell's diagonal).
    let near = short.distance(&Vec3::new(2.0, 1.0, 0.0)).unwrap();
    assert!(near >= 2.0 - 1e-9 && near <= 2.0 + 0.1 * 2f64.sqrt() + 1e-9, "{near}");
}

#[test]
fn clearance_closes_a_door_narrower_than_twice_it() {
    let scene = door_scene();
    let start = Vec3::new(4.0, 1.0, 0.0);
    let behind = Vec3::new(6.5, 1.0, 0.0);
    let open = ReachField::compute(&scene, &start, 0.4, f64::INFINITY).unwrap();
    let path = open.path_to(&behind).unwrap();
    // Every point keeps 0.4 m from the walls, but near the start (whose own cell is always allowed).
    for w in path.windows(2) {
        for s in 0..=200 {
            let p = w[0] + (w[1] - w[0]) * (s as f64 / 200.0);
            assert!(scene.map.as_ref().unwrap().is_free_within(&p, 0.4 - 0.1 * 2f64.sqrt()), "{p:?}");
        }
    }
    let closed = ReachField::compute(&scene, &start, 0.55, f64::INFINITY).unwrap();
    assert_eq!(closed.distance(&behind), None, "a 1 m door does not pass a robot with 0.55 m of clearance");
}

#[test]
fn bad_poses_and_budgets_are_refused_by_name() {
    let scene = door_scene();
    let in_wall = ReachField::compute(&scene, &Vec3::new(5.1, 1.0, 0.0), 0.0, 2.0).unwrap_err();
    assert_eq!(in_wall.input, ReachInput::Pose);
    assert!(in_wall.message.contains("occupied"), "{in_wall}");
    let outside = ReachField::compute(&scene, &Vec3::new(11.0, 1.0, 0.0), 0.0, 2.0).unwrap_err();
    assert_eq!(outside.input, ReachInput::Pose);
    assert!(outside.message.contains("outside the map"), "{outside}");
    let negative = ReachField::compute(&scene, &Vec3::new(1.0, 1.0, 0.0), 0.0, -1.0).unwrap_err();
    assert_eq!(negative.input, ReachInput::Budget);
    let tiny = planner::reach::plan_field(&scene, &Viewpoint::planar(1.05, 1.05, 0.0), 0.01, 0.0).unwrap_err();
    assert_eq!(tiny.input, ReachInput::Budget);
    assert!(tiny.message.contains("no free cell"), "{tiny}");
    // The plan says the same, and draws nothing.
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let options = PlanOptions { samples: 50, budget: 2.0, seed: 1, clearance: 0.0 };
    let err = planner::plan_from_pose(&mut ev, &scene, &Viewpoint::planar(5.1, 1.0, 0.0), &options, Task::Metric).unwrap_err();
    assert!(err.to_string().contains("the pose"), "{err}");
}

#[test]
fn without_a_map_nothing_changes_bit_for_bit() {
    let scene = Scene::from_json_str(
        r#"{"dims": 2, "bounds": {"min": [-5, -5], "max": [5, 5]},
            "targets": [{"position": [1.0, 1.0], "radius": 0.2}, {"position": [-2.0, 0.5]}],
            "occluders": [{"position": [0.5, 0.2], "radius": 0.3}]}"#,
        "<open>",
    )
    .unwrap();
    for dims_scene in
        [scene.clone(), Scene::from_json_str(r#"{"dims": 3, "targets": [{"position": [1, 1, 1]}]}"#, "<3d>").unwrap()]
    {
        let position = if dims_scene.dims == 3 { Vec3::new(0.5, 0.6, 0.4) } else { Vec3::new(0.1, -0.2, 0.0) };
        let pose = Viewpoint { position, yaw: 0.3, pitch: 0.0 };
        let field = ReachField::compute(&dims_scene, &pose.position, 0.0, 2.0).unwrap();
        assert!(!field.has_map());
        let old = planner::sample_candidates(&dims_scene, &pose, 2.0, 10_000, 5);
        let new = planner::sample_reachable_candidates(&dims_scene, &pose, 2.0, 10_000, 5, &field);
        assert_eq!(old, new);
        let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
        let options = PlanOptions { samples: 700, budget: 2.0, seed: 9, clearance: 0.0 };
        let plan = planner::plan_with_path(&mut ev, &dims_scene, &pose, &options, Task::Metric).unwrap();
        let cands = planner::sample_candidates_checked(&dims_scene, &pose, 2.0, 700, 9).unwrap();
        let direct = planner::plan(&mut ev, &dims_scene, &cands, Task::Metric).unwrap();
        assert_eq!(planner::plan_from_pose(&mut ev, &dims_scene, &pose, &options, Task::Metric).unwrap(), direct);
        assert_eq!(plan.path, Some(vec![pose.position, plan.view.position]));
        assert_eq!(planner::Plan { path: None, ..plan }, direct);
    }
}

#[test]
fn reachable_candidates_are_seeded_reachable_and_spread_over_the_region() {
    let scene = door_scene();
    let pose = Viewpoint::planar(4.5, 4.5, 0.0);
    let field = planner::reach::plan_field(&scene, &pose, 2.0, 0.1).unwrap();
    let a = planner::sample_reachable_candidates(&scene, &pose, 2.0, 20_000, 7, &field);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = pool.install(|| planner::sample_reachable_candidates(&scene, &pose, 2.0, 20_000, 7, &field));
    assert_eq!(a, b, "the same seed gives the same candidates on one thread");
    assert_eq!(a.len(), 20_000);
    let c = planner::sample_reachable_candidates(&scene, &pose, 2.0, 20_000, 8, &field);
    assert_ne!(a, c);
    let map = scene.map.as_ref().unwrap();
    let mut beyond_the_wall = 0;
    for v in &a {
        let d = field.distance(&v.position).unwrap();
        assert!(d <= 2.0, "{d}");
        assert!(map.is_free_within(&v.position, 0.1));
        assert!((0.0..std::f64::consts::TAU).contains(&v.yaw));
        beyond_the_wall += usize::from(v.position.x > 5.2);
    }
    // The pose is by the door: part of the reachable region is through it, on the other side.
    assert!(beyond_the_wall > 1000, "{beyond_the_wall} of 20000 beyond the wall");
    // Uniform over the reached area: the share in the disc of radius 1 around the pose (all of it
    // straight-line reachable, a part of it behind the wall's end) against its area.
    let near = a.iter().filter(|v| (v.position - pose.position).norm() <= 1.0).count() as f64 / a.len() as f64;
    let area = field.reached_cells().unwrap().len() as f64 * 0.01;
    assert!(near < 1.15 * std::f64::consts::PI / area && near > 0.4 * std::f64::consts::PI / area, "{near} vs {area}");
}

/// From every pose of a 1 m grid over the office map's free space, the plan's view is reachable
/// within the budget, its path crosses no blocking cell (rasterised at 2.5 mm), and it is no closer
/// than the sensor's minimum range to any target.
#[test]
fn from_every_office_pose_the_chosen_view_is_reachable() {
    let scene = office();
    assert!(scene.sensor.min_range >= 1.0, "the office keeps the default minimum range of 1 m");
    let map = scene.map.clone().unwrap();
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let e = map.extent();
    let mut poses = 0;
    let mut through_doors = 0;
    for budget in [2.0, 4.0] {
        let mut y = e.min.y + 0.5;
        while y < e.max.y {
            let mut x = e.min.x + 0.5;
            while x < e.max.x {
                let pose = Viewpoint::planar(x, y, 0.0);
                x += 1.0;
                if !planner::is_feasible_with(&scene, &pose.position, 0.0) {
                    continue;
                }
                let options = PlanOptions { samples: 300, budget, seed: 3, clearance: 0.0 };
                let plan = match planner::plan_with_path(&mut ev, &scene, &pose, &options, Task::Metric) {
                    Ok(p) => p,
                    Err(err) => {
                        // A pose walled in by furniture so that no 300 feasible views exist is refused
                        // by name, never answered with an unreachable view.
                        assert!(err.to_string().contains("could draw only"), "{:?}: {err}", pose.position);
                        continue;
                    }
                };
                poses += 1;
                let path = plan.path.as_ref().unwrap();
                assert_eq!(path[0], pose.position);
                assert_eq!(*path.last().unwrap(), plan.view.position);
                let length = plan.path_length().unwrap();
                assert!(length <= budget + 1e-9, "{:?}: path of {length} m", pose.position);
                if let Err(m) = crosses_only_free_cells(&map, path, 0.0025) {
                    panic!("{:?}: {m}", pose.position);
                }
                through_doors += usize::from(length > (plan.view.position - pose.position).norm() + 0.05);
                // No closer than the sensor's minimum range to any target (a detector sees nothing
                // nearer), whatever the target's own radius.
                let min_range = scene.sensor.min_range;
                for (k, t) in scene.targets.iter().enumerate() {
                    let d = (plan.view.position - t.position).norm();
                    assert!(d >= min_range, "{:?}: the view is {d} m from target {k} (min_range {min_range})", pose.position);
                }
            }
            y += 1.0;
        }
    }
    assert!(poses > 100, "only {poses} office poses planned");
    assert!(through_doors > 0, "no path needed a detour, so the test did not exercise the field");
    eprintln!("{poses} plans, {through_doors} of them around walls");
}

#[test]
fn a_voxel_map_is_reached_through_a_hole_in_a_slab() {
    // 3 m cube, 0.1 m voxels; a slab at z ∈ [1.5, 1.7) with a 0.5 m hole at x, y ∈ [2, 2.5).
    let n = 30;
    let mut cells = vec![Cell::Free; n * n * n];
    for k in 15..17 {
        for j in 0..n {
            for i in 0..n {
                if !((20..25).contains(&i) && (20..25).contains(&j)) {
                    cells[(k * n + j) * n + i] = Cell::Occupied;
                }
            }
        }
    }
    let map = OccupancyMap::new(3, [n, n, n], Vec3::zeros(), 0.1, cells).unwrap();
    let mut scene = Scene::from_json_str(
        r#"{"dims": 3, "bounds": {"min": [0, 0, 0], "max": [3, 3, 3]}, "targets": [{"position": [1, 1, 2.5]}]}"#,
        "<slab>",
    )
    .unwrap();
    scene.map = Some(Arc::new(map));
    let start = Vec3::new(1.0, 1.0, 0.5);
    let field = ReachField::compute(&scene, &start, 0.0, f64::INFINITY).unwrap();
    let above = Vec3::new(1.0, 1.0, 2.5);
    let d = field.distance(&above).unwrap();
    let via_hole = (Vec3::new(2.0, 2.0, 1.5) - start).norm() + 0.2 + (above - Vec3::new(2.0, 2.0, 1.7)).norm();
    assert!(d >= via_hole - 1e-9 && d <= 1.2 * via_hole, "{d} vs {via_hole}");
    let path = field.path_to(&above).unwrap();
    crosses_only_free_cells(scene.map.as_ref().unwrap(), &path, 0.002).unwrap();
    assert!(path_length(&path) <= d + 1e-9);
    let pose = Viewpoint { position: start, yaw: 0.0, pitch: 0.0 };
    let cands = planner::sample_reachable_candidates(
        &scene,
        &pose,
        1.5,
        2000,
        1,
        &ReachField::compute(&scene, &start, 0.0, 1.5).unwrap(),
    );
    assert_eq!(cands.len(), 2000);
    assert!(cands.iter().all(|c| c.position.z < 1.5), "within 1.5 m nothing is above the slab");
}

/// `permap plan` on the office map: a pose in a wall, a pose outside the map, and budgets too
/// short to leave the pose's cell or not a distance are refused in one line naming the option,
/// with nothing written; the issue's poses get views whose `best.json` path is within the budget
/// and crosses only free cells.
#[test]
fn the_command_line_refuses_bad_poses_and_budgets_and_plans_reachable_views() {
    use common::cli::{examples, fails, ok, read_json};
    use common::s;
    let dir = tempfile::tempdir().unwrap();
    let scene = examples("office.json");
    let best = dir.path().join("best.json");
    let utilities = dir.path().join("u.csv");
    // A scene whose bounds reach past the map, so that a pose can be inside the bounds and outside
    // the map.
    let mut wide: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&scene).unwrap()).unwrap();
    let map_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/maps/office.yaml");
    wide["map"]["occupancy"] = serde_json::json!(map_file.to_str().unwrap());
    wide["bounds"] = serde_json::json!({"min": [-5.0, -5.0], "max": [30.0, 20.0]});
    let wide_path = dir.path().join("wide.json");
    std::fs::write(&wide_path, wide.to_string()).unwrap();
    let plan = |scene: &Path, pose: &str, budget: &str| -> Vec<String> {
        ["plan", "--scene", s(scene), "--pose", pose, &format!("--budget={budget}"), "--samples", "200", "--seed", "3"]
            .iter()
            .map(|a| a.to_string())
            .chain(["--out", s(&best), "--utilities", s(&utilities), "--backend", "cpu"].iter().map(|a| a.to_string()))
            .collect()
    };
    let refused: [(&Path, &str, &str, &[&str]); 5] = [
        (scene.as_path(), "10,5,0", "2", &["--pose 10,5,0", "occupied"][..]),
        (wide_path.as_path(), "-2,6,0", "2", &["--pose -2,6,0", "outside the map"][..]),
        (scene.as_path(), "10.02,6.02,0", "0.01", &["--budget 0.01", "no free cell"][..]),
        (scene.as_path(), "10,6,0", "-1", &["--budget -1"][..]),
        (scene.as_path(), "10,6,0", "NaN", &["--budget NaN"][..]),
    ];
    for (scene, pose, budget, names) in refused {
        let args = plan(scene, pose, budget);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&args, names);
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, vec![std::ffi::OsString::from("wide.json")], "{pose} {budget}: files left behind");
    }
    let map = office().map.unwrap();
    for pose in ["10,6,0", "16,6.5,0", "3,2,0"] {
        let args = plan(&scene, pose, "2");
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let stdout = ok(&args);
        assert!(stdout.contains("path from the pose"), "{stdout}");
        let b = read_json(&best)["best"].clone();
        let path: Vec<Vec3> = b["path"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| Vec3::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), 0.0))
            .collect();
        let xy: Vec<f64> = pose.split(',').take(2).map(|v| v.parse().unwrap()).collect();
        assert_eq!(path[0], Vec3::new(xy[0], xy[1], 0.0));
        assert_eq!(*path.last().unwrap(), Vec3::new(b["position"][0].as_f64().unwrap(), b["position"][1].as_f64().unwrap(), 0.0));
        let length = b["path_length"].as_f64().unwrap();
        assert!((length - path_length(&path)).abs() < 1e-9 && length <= 2.0 + 1e-9, "{pose}: {length} m");
        crosses_only_free_cells(&map, &path, 0.0025).unwrap_or_else(|m| panic!("{pose}: {m}"));
    }
}
