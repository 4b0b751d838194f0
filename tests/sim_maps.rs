//! The floor-plan worlds of `permap experiment --world maps`: the generator, the ground truth of
//! occlusion by walls and furniture, the planner's scene, a short experiment end to end, and that the
//! paper's circle worlds are unchanged.

use std::collections::VecDeque;
use std::f64::consts::PI;
use std::sync::Arc;

use permap::scene::{Bounds, Cell, SensorConfig, Vec3, Viewpoint};
use permap::sim::TrueTarget;
use permap::sim::TruthModel;
use permap::sim::{ExperimentConfig, Method, TaskSelection, World, WorldConfig, WorldKind, run_experiment, simulate};
use permap::sim::{FloorPlan, FloorPlanConfig, Rect};
use permap::testkit::sim as floorplan;
use permap::testkit::sim::{Detection, conditions, occlusion_fractions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn plans(count: u64) -> Vec<World> {
    (0..count).map(|s| floorplan::generate(&WorldConfig::default(), &FloorPlanConfig::default(), s).unwrap()).collect()
}

#[test]
fn the_generator_is_deterministic_per_seed() {
    let (w, f) = (WorldConfig::default(), FloorPlanConfig::default());
    assert_eq!(floorplan::generate(&w, &f, 5).unwrap(), floorplan::generate(&w, &f, 5).unwrap());
    assert_ne!(floorplan::generate(&w, &f, 5).unwrap(), floorplan::generate(&w, &f, 6).unwrap());
    assert_eq!(floorplan::generate_many(&w, &f, 2, 3).unwrap(), floorplan::generate_many(&w, &f, 2, 3).unwrap());
}

#[test]
fn generated_plans_have_rooms_doors_furniture_and_targets_in_free_space() {
    let cfg = FloorPlanConfig::default();
    let worlds = plans(30);
    let mut furniture = 0;
    for (s, w) in worlds.iter().enumerate() {
        let plan = w.plan.as_ref().unwrap();
        assert!(w.occluders.is_empty(), "seed {s}: a floor plan has no disc occluders in its truth");
        assert!(plan.rooms.len() >= 2 && plan.doors.len() == plan.rooms.len() - 1, "seed {s}: one door per split");
        for r in &plan.rooms {
            assert!(r.max[0] - r.min[0] >= cfg.min_room - 1e-9 && r.max[1] - r.min[1] >= cfg.min_room - 1e-9, "seed {s}: {r:?}");
        }
        furniture += plan.furniture.len();
        assert_eq!((w.targets.len(), w.lights.len()), (10, 2));
        for (k, t) in w.targets.iter().enumerate() {
            for r in plan.obstacles() {
                assert!(r.distance(&t.position) >= t.radius + cfg.target_clearance - 1e-9, "seed {s}: target {k} near {r:?}");
            }
            for o in &plan.discs {
                assert!((t.position - o.position).norm() >= o.radius + t.radius - 1e-9, "seed {s}: target {k} in a disc");
            }
            for u in &w.targets[..k] {
                assert!((t.position - u.position).norm() >= 2.0 * t.radius + WorldConfig::default().clearance);
            }
            assert!(plan.map.is_free_at(&t.position), "seed {s}: target {k} on an occupied cell");
            assert!(t.class != t.confusing_class && t.class < 3);
        }
        // The map holds the rectangles: every wall and block's centre is occupied, the doors are free.
        for r in plan.obstacles() {
            assert_eq!(cell_at(plan, &r.centre()), Cell::Occupied, "seed {s}: {r:?}");
        }
        for d in &plan.doors {
            assert_eq!(cell_at(plan, &d.centre()), Cell::Free, "seed {s}: door {d:?}");
        }
        assert!(w.is_free(&w.start.position), "seed {s}: the start is not free");
        for l in &w.lights {
            let on_a_wall = [l.x, l.y].iter().any(|&c| (c - 0.1).abs() < 1e-9 || (c - 9.9).abs() < 1e-9);
            assert!(on_a_wall, "seed {s}: light {l:?} is not on an outer wall's inner face");
        }
    }
    assert!(furniture > 30, "{furniture} blocks in 30 plans");
}

fn cell_at(plan: &FloorPlan, p: &Vec3) -> Cell {
    let [i, j, k] = plan.map.cell_of(p).unwrap();
    plan.map.cell(i, j, k)
}

#[test]
fn every_target_can_be_reached_from_the_start() {
    for (s, w) in plans(20).iter().enumerate() {
        let plan = w.plan.as_ref().unwrap();
        let map = &plan.map;
        let [nx, ny, _] = map.size;
        let free = |i: usize, j: usize| plan.is_free(&map.cell_center(i, j, 0), plan.config.robot_clearance);
        let [si, sj, _] = map.cell_of(&w.start.position).unwrap();
        let mut seen = vec![false; nx * ny];
        let mut queue = VecDeque::from([(si, sj)]);
        seen[sj * nx + si] = true;
        while let Some((i, j)) = queue.pop_front() {
            for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a < 0 || b < 0 || a >= nx as i64 || b >= ny as i64 {
                    continue;
                }
                let (a, b) = (a as usize, b as usize);
                if !seen[b * nx + a] && free(a, b) {
                    seen[b * nx + a] = true;
                    queue.push_back((a, b));
                }
            }
        }
        for (k, t) in w.targets.iter().enumerate() {
            let [i, j, _] = map.cell_of(&t.position).unwrap();
            assert!(seen[j * nx + i], "seed {s}: target {k} cannot be reached from the start");
        }
        // And the flood fill does not leak through walls: some cells are unreachable.
        assert!(seen.iter().filter(|&&x| !x).count() > nx * 2, "seed {s}");
    }
}

/// A 10 m building with one wall `wall`, one target at (5, 5) and no lights.
fn one_wall(wall: Option<Rect>) -> World {
    let plan = FloorPlan::from_rects(FloorPlanConfig::default(), 10.0, wall.into_iter().collect(), vec![], vec![]).unwrap();
    World {
        bounds: Bounds { min: Vec3::zeros(), max: Vec3::new(10.0, 10.0, 0.0) },
        targets: vec![TrueTarget {
            position: Vec3::new(5.0, 5.0, 0.0),
            radius: 0.25,
            class: 0,
            confusing_class: 1,
            confusing_direction: PI / 2.0,
            confusing_half_width: PI / 8.0,
        }],
        occluders: vec![],
        lights: vec![],
        start: Viewpoint::planar(1.0, 5.0, 0.0),
        classes: 3,
        plan: Some(Arc::new(plan)),
    }
}

const VIEW: Viewpoint = Viewpoint { position: Vec3::new(1.0, 5.0, 0.0), yaw: 0.0, pitch: 0.0 };

#[test]
fn a_target_behind_a_wall_is_hidden_and_one_in_the_open_is_not() {
    let m = TruthModel::default();
    let s = SensorConfig::default();
    let behind = one_wall(Some(Rect::new(3.0, 2.0, 3.1, 8.0)));
    let open = one_wall(None);
    let (_, h) = occlusion_fractions(&behind, 0, &VIEW.position);
    assert_eq!(h, 1.0);
    let (per, h) = occlusion_fractions(&open, 0, &VIEW.position);
    assert!(per.is_empty() && h == 0.0);
    let mut detected = 0;
    for seed in 0..1000 {
        let rng = || ChaCha8Rng::seed_from_u64(seed);
        assert!(matches!(m.measure_metric(&behind, &s, &VIEW, 0, &mut rng()), Detection::Hidden(_)));
        assert!(matches!(m.measure_semantic(&behind, &s, &VIEW, 0, &mut rng()), Detection::Hidden(_)));
        detected += matches!(m.measure_metric(&open, &s, &VIEW, 0, &mut rng()), Detection::Detected(..)) as usize;
    }
    assert_eq!(detected, 1000, "γ = 1 in the open never misses");
    // The same wall behind the target, or beside the line of sight, hides nothing.
    for wall in [Rect::new(7.0, 2.0, 7.1, 8.0), Rect::new(3.0, 6.0, 3.1, 8.0)] {
        let (per, h) = occlusion_fractions(&one_wall(Some(wall)), 0, &VIEW.position);
        assert!(per.is_empty() && h == 0.0, "{wall:?}: {h}");
    }
    // From inside the wall, nothing is seen.
    let (_, h) = occlusion_fractions(&behind, 0, &Vec3::new(3.05, 5.0, 0.0));
    assert_eq!(h, 1.0);
}

#[test]
fn a_wall_ending_across_the_line_of_sight_hides_its_share() {
    let m = TruthModel::default();
    let half = (0.25f64 / 4.0).asin();
    let mut last = -1.0;
    for end in [4.7, 4.9, 5.0, 5.05, 5.1, 5.3] {
        let w = one_wall(Some(Rect::new(3.0, 2.0, 3.1, end)));
        let c = conditions(&w, &m, 0, &VIEW.position);
        // The wall's top corner of the larger bearing bounds the hidden ones (the near corner above
        // the line of sight, the far one below it).
        let edge = (end - 5.0f64).atan2(2.0).max((end - 5.0f64).atan2(2.1));
        let expected = ((edge + half) / (2.0 * half)).clamp(0.0, 1.0);
        assert!((c.hidden_fraction - expected).abs() < 1e-12, "end {end}: {} vs {expected}", c.hidden_fraction);
        assert!((c.gamma - (1.0 + 2.0 * expected).min(6.0)).abs() < 1e-12, "γ = 1 + 2·h with no light");
        assert!(c.hidden_fraction >= last);
        last = c.hidden_fraction;
        if end == 5.0 {
            assert!((c.hidden_fraction - 0.5).abs() < 1e-12);
        }
    }
    assert_eq!(last, 1.0);
}

/// The hidden fraction by brute force: rays spread over the target's bearings, each hidden when it
/// meets a rectangle before the target.
fn sampled_fraction(w: &World, q: &Vec3) -> f64 {
    let t = &w.targets[0];
    let d = t.position - q;
    let (centre, half) = (d.y.atan2(d.x), (t.radius / d.norm()).asin());
    let n = 4000;
    let hidden = (0..n)
        .filter(|&i| {
            let b = centre - half + 2.0 * half * (i as f64 + 0.5) / n as f64;
            let u = Vec3::new(b.cos(), b.sin(), 0.0);
            let w0 = q - t.position;
            let (bb, cc) = (u.dot(&w0), w0.dot(&w0) - t.radius * t.radius);
            let s_target = -bb - (bb * bb - cc).max(0.0).sqrt();
            w.plan.as_ref().unwrap().obstacles().any(|r| r.entry(q, &u, f64::INFINITY).is_some_and(|s| s < s_target))
        })
        .count();
    hidden as f64 / n as f64
}

#[test]
fn the_hidden_fraction_matches_ray_sampling_on_random_layouts() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut partial = 0;
    for case in 0..300 {
        // Two random blocks away from the target; a random robot position outside them.
        let block = |rng: &mut ChaCha8Rng| loop {
            let (x, y) = (rng.random_range(0.5..9.0), rng.random_range(0.5..9.0));
            let r = Rect::new(x, y, x + rng.random_range(0.1..1.5), y + rng.random_range(0.1..1.5));
            if r.distance(&Vec3::new(5.0, 5.0, 0.0)) > 0.3 {
                break r;
            }
        };
        let walls = vec![block(&mut rng), block(&mut rng)];
        let mut w = one_wall(None);
        w.plan = Some(Arc::new(FloorPlan::from_rects(FloorPlanConfig::default(), 10.0, walls, vec![], vec![]).unwrap()));
        let q = loop {
            let q = Vec3::new(rng.random_range(0.2..9.8), rng.random_range(0.2..9.8), 0.0);
            if (q - w.targets[0].position).norm() > 0.4 && w.plan.as_ref().unwrap().obstacles().all(|r| !r.contains(&q)) {
                break q;
            }
        };
        let (_, h) = occlusion_fractions(&w, 0, &q);
        let sampled = sampled_fraction(&w, &q);
        assert!((h - sampled).abs() < 2e-3, "case {case}: exact {h}, sampled {sampled}, robot {q:?}");
        partial += (h > 0.0 && h < 1.0) as usize;
    }
    assert!(partial >= 10, "only {partial} partial cases");
}

#[test]
fn the_robot_is_kept_out_of_walls_and_furniture() {
    for w in plans(10) {
        let plan = w.plan.as_ref().unwrap();
        for r in plan.obstacles() {
            assert!(!w.is_free(&r.centre()), "{r:?}'s centre is free");
            // Just outside, within the clearance: still refused.
            let near = Vec3::new(r.max[0] + 0.5 * plan.config.robot_clearance, r.centre().y, 0.0);
            assert!(!w.is_free(&near));
        }
        // Through a door: allowed; through a wall: not.
        let d = plan.doors[0];
        let (a, b) = if d.max[0] - d.min[0] < d.max[1] - d.min[1] {
            let y = d.centre().y;
            (Vec3::new(d.min[0] - 0.5, y, 0.0), Vec3::new(d.max[0] + 0.5, y, 0.0))
        } else {
            let x = d.centre().x;
            (Vec3::new(x, d.min[1] - 0.5, 0.0), Vec3::new(x, d.max[1] + 0.5, 0.0))
        };
        if w.is_free(&a) && w.is_free(&b) {
            assert!(w.can_move(&a, &b), "through the door {d:?}");
        }
        let wall = plan.walls.iter().find(|r| r.max[0] - r.min[0] < 0.2 && r.max[1] - r.min[1] > 1.0).unwrap();
        let y = wall.centre().y;
        let (a, b) = (Vec3::new(wall.min[0] - 0.5, y, 0.0), Vec3::new(wall.max[0] + 0.5, y, 0.0));
        assert!(!w.can_move(&a, &b), "through the wall {wall:?}");
    }
}

#[test]
fn the_planner_scene_carries_the_map_and_the_discs() {
    let w = &plans(1)[0];
    let plan = w.plan.as_ref().unwrap();
    let beliefs: Vec<permap::sim::TargetBelief> = w
        .targets
        .iter()
        .map(|t| permap::sim::TargetBelief {
            position: t.position,
            covariance: permap::scene::identity_block(2) * 0.25,
            class_probs: Some(vec![1.0 / 3.0; 3]),
        })
        .collect();
    for m in Method::MAPS {
        let scene = w.to_scene(&beliefs, &[w.start], m.factors(), SensorConfig::default());
        scene.validate("floor plan").unwrap();
        assert!(Arc::ptr_eq(scene.map.as_ref().unwrap(), &plan.map));
        assert_eq!(scene.occluders, plan.discs);
        assert_eq!(scene.visibility_active(), m.uses_map(), "{m}");
        assert_eq!(scene.factors.occlusion.enabled, matches!(m, Method::Complete | Method::CompleteVisibility), "{m}");
    }
    // The discs cover the walls: every wall cell centre lies in some disc.
    for r in &plan.walls {
        let p = r.centre();
        assert!(plan.discs.iter().any(|o| (p - o.position).norm() <= o.radius));
    }
    // Circle worlds' scenes have no map.
    let c = World::generate(&WorldConfig::default(), 0).unwrap();
    assert!(c.plan.is_none());
    assert!(c.to_scene(&beliefs, &[], Method::Complete.factors(), SensorConfig::default()).map.is_none());
}

fn small_maps_config() -> ExperimentConfig {
    ExperimentConfig {
        world_kind: WorldKind::Maps,
        methods: WorldKind::Maps.default_methods(),
        envs: 2,
        steps: 4,
        seed: 9,
        ..ExperimentConfig::default()
    }
}

#[test]
fn a_short_maps_experiment_runs_end_to_end_and_writes_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let summary = run_experiment(&small_maps_config(), dir.path(), None).unwrap();
    let steps = std::fs::read_to_string(dir.path().join("steps.csv")).unwrap();
    // 2 tasks × 4 methods × 2 environments × (4 steps + the priors).
    assert_eq!(steps.lines().count(), 1 + 2 * 4 * 2 * 5);
    for m in ["Basic", "Visibility", "Complete", "CompleteVisibility"] {
        assert!(steps.lines().any(|l| l.split(',').nth(1) == Some(m)), "{m} missing from steps.csv");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["config"]["world_kind"], "maps");
    assert_eq!(json["config"]["floorplan"]["resolution"], 0.05);
    assert!(json["config"]["world"].get("occluders").is_none(), "the floor plans use no disc occluders");
    for m in Method::MAPS {
        assert!(json["metric"][m.name()]["final_nees"].as_f64().unwrap().is_finite(), "{m}");
        let acc = json["semantic"][m.name()]["final_accuracy"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&acc));
    }
    assert!(summary.task(permap::Task::Semantic).is_some());
    #[cfg(feature = "cli")]
    for name in ["metric_nees.png", "metric_hits.png", "env_metric_Visibility.png", "env_semantic_CompleteVisibility.png"] {
        let bytes = std::fs::read(dir.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
    }
}

#[test]
fn maps_runs_stay_in_free_space_and_walls_hide_targets() {
    let cfg = ExperimentConfig { plots: false, task: TaskSelection::Metric, steps: 10, ..small_maps_config() };
    let r = simulate(&cfg, None).unwrap();
    let mut hidden = 0;
    for pair in r.records.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        hidden += b.hidden;
        if b.step > 0 && (a.method, a.env) == (b.method, b.env) {
            let w = &r.worlds[b.env];
            assert!(w.is_free(&b.pose.position), "{:?} env {} step {}: {:?} not free", b.method, b.env, b.step, b.pose);
        }
    }
    assert!(hidden > 0, "no target was ever hidden behind a wall");
}

/// Every move of a floor-plan run follows the map's paths: each piece keeps the robot's clearance
/// from the walls and furniture ([`World::can_move`]) and crosses only free cells (the segment
/// sampled every 2.5 mm), each step's path is within the budget, and the route passes through every
/// view in order; some moves go round a wall or a block, which a straight line could not.
#[test]
fn maps_runs_move_along_collision_free_paths() {
    let cfg = ExperimentConfig { plots: false, task: TaskSelection::Metric, steps: 10, ..small_maps_config() };
    let r = simulate(&cfg, None).unwrap();
    let (mut moves, mut detours) = (0, 0);
    for t in &r.traces {
        let w = &r.worlds[t.env];
        let map = &w.plan.as_ref().unwrap().map;
        assert_eq!(t.route[0], t.path[0].position);
        let mut at = 0;
        for views in t.path.windows(2) {
            let (from, to) = (views[0].position, views[1].position);
            let start = at;
            while t.route[at] != to {
                at += 1;
                assert!(at < t.route.len(), "{:?} env {}: the route misses the view {to:?}", t.method, t.env);
            }
            let piece = &t.route[start..=at];
            assert_eq!(piece[0], from);
            let length: f64 = piece.windows(2).map(|s| (s[1] - s[0]).norm()).sum();
            assert!(length <= cfg.budget + 1e-9, "{:?} env {}: a move of {length} m", t.method, t.env);
            for s in piece.windows(2) {
                assert!(w.can_move(&s[0], &s[1]), "{:?} env {}: {:?} -> {:?} through a wall", t.method, t.env, s[0], s[1]);
                let n = ((s[1] - s[0]).norm() / 0.0025).ceil().max(1.0) as usize;
                for i in 0..=n {
                    let p = s[0] + (s[1] - s[0]) * (i as f64 / n as f64);
                    let [ci, cj, ck] = map.cell_of(&p).expect("a route point lies in the map");
                    assert_eq!(map.cell(ci, cj, ck), Cell::Free, "{:?} env {}: {p:?} on a blocking cell", t.method, t.env);
                }
            }
            if from != to {
                moves += 1;
                detours += usize::from(length > (to - from).norm() + 0.01);
            }
        }
        assert_eq!(at, t.route.len() - 1, "the route ends at the last view");
    }
    assert!(moves > 20, "{moves} moves");
    assert!(detours > 0, "no move went round an obstacle, so the test did not exercise the paths");
    eprintln!("{moves} moves, {detours} of them round a wall or a block");
}

#[test]
fn visibility_methods_need_a_map() {
    let cfg = ExperimentConfig { methods: vec![Method::Basic, Method::Visibility], ..ExperimentConfig::default() };
    let e = cfg.check().unwrap_err().to_string();
    assert!(e.contains("Visibility") && e.contains("--world maps"), "{e}");
    let cfg = ExperimentConfig { world_kind: WorldKind::Maps, ..cfg };
    cfg.check().unwrap();
    for m in Method::EVERY {
        assert_eq!(m.name().parse::<Method>().unwrap(), m);
        assert_eq!(m.factors().visibility.enabled, m.uses_map());
    }
    let v = Method::Visibility.factors();
    assert!(!v.occlusion.enabled && !v.light.enabled && !v.redundancy.enabled && v.visibility.enabled);
    let cv = Method::CompleteVisibility.factors();
    assert!(cv.occlusion.enabled && cv.light.enabled && cv.redundancy.enabled && cv.visibility.enabled);
    assert_eq!("complete-visibility".parse::<Method>().unwrap(), Method::CompleteVisibility);
    assert_eq!("maps".parse::<WorldKind>().unwrap(), WorldKind::Maps);
    assert!("hexagons".parse::<WorldKind>().is_err());
}

#[test]
fn the_circle_worlds_are_the_default_and_unchanged() {
    assert_eq!(ExperimentConfig::default().world_kind, WorldKind::Circles);
    assert_eq!(ExperimentConfig::default().methods, Method::ALL.to_vec());
    assert_eq!(WorldKind::Circles.default_methods(), Method::ALL.to_vec());
    // steps.csv of `permap experiment --envs 2 --steps 3 --seed 11` as the binary wrote it before the
    // floor plans were added (commit e425e8b), but for one measurement (metric, Complete, env 1,
    // step 3) of a target whose true position is closer than the sensor's 1 m minimum range, which
    // the simulator no longer takes. With the paper's filter (`--estimator ekf`), the default then.
    let cfg = ExperimentConfig {
        envs: 2,
        steps: 3,
        seed: 11,
        plots: false,
        estimator: permap::model::EstimatorKind::Ekf,
        ..ExperimentConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    run_experiment(&cfg, dir.path(), None).unwrap();
    let now = std::fs::read_to_string(dir.path().join("steps.csv")).unwrap();
    let before = include_str!("data/circles_envs2_steps3_seed11_steps.csv");
    assert!(now == before, "the circle experiment's steps.csv changed");
}
