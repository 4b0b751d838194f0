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
/// within the budget and its path crosses no blocking cell (rasterised at 2.5 mm).
#[test]
fn from_every_office_pose_the_chosen_view_is_reachable() {
    let scene = office();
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
