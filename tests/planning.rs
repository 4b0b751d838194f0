//! The planner: candidate sampling, and the behaviour of the next-best-view selector in scenes built
//! so that each factor's effect is plain.

mod common;

use common::random_scene_json;
use permap::error::PermapError;
use permap::model::gain;
use permap::planner::{self, PlanOptions};
use permap::scene::{Scene, Vec3, Viewpoint};
use permap::{BackendChoice, Evaluator, Task};
use serde_json::{Value, json};

fn scene(value: Value) -> Scene {
    Scene::from_json_str(&value.to_string(), "<test>").unwrap()
}

// ------------------------------------------------------------------------------------------------
// Sampling.

fn sampling_scene(dims: usize) -> Scene {
    let second: Vec<f64> = [vec![-0.6, 0.0], vec![0.0; dims - 2]].concat();
    let v = json!({"dims": dims, "bounds": {"min": vec![-3.0; dims], "max": vec![3.0; dims]},
        "targets": [{"position": vec![2.5; dims]}],
        "occluders": [{"position": vec![0.5; dims], "radius": 0.4}, {"position": second, "radius": 0.3}]});
    scene(v)
}

#[test]
fn sampling_is_deterministic_per_seed() {
    for dims in [2, 3] {
        let s = sampling_scene(dims);
        let pose = Viewpoint { position: Vec3::new(0.2, 0.1, if dims == 3 { 0.1 } else { 0.0 }), yaw: 0.0, pitch: 0.0 };
        let a = planner::sample_candidates(&s, &pose, 2.0, 10_000, 42);
        let b = planner::sample_candidates(&s, &pose, 2.0, 10_000, 42);
        let c = planner::sample_candidates(&s, &pose, 2.0, 10_000, 43);
        assert_eq!(a, b);
        assert_eq!(a.len(), 10_000);
        assert_eq!(c.len(), 10_000);
        assert!(a.iter().zip(&c).filter(|(x, y)| x == y).count() == 0);
        // The same on a one-thread pool: the output does not depend on the thread count.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let d = pool.install(|| planner::sample_candidates(&s, &pose, 2.0, 10_000, 42));
        assert_eq!(a, d);
    }
}

#[test]
fn samples_respect_budget_bounds_and_occluders() {
    use std::f64::consts::{FRAC_PI_2, TAU};
    for dims in [2, 3] {
        let s = sampling_scene(dims);
        // Near a corner and next to the occluders, so that every constraint rejects something.
        let pose = Viewpoint { position: Vec3::new(-2.0, 0.2, if dims == 3 { 0.3 } else { 0.0 }), yaw: 0.0, pitch: 0.0 };
        let budget = 2.5;
        let cands = planner::sample_candidates(&s, &pose, budget, 50_000, 1);
        assert_eq!(cands.len(), 50_000);
        for c in &cands {
            assert!((c.position - pose.position).norm() <= budget + 1e-12);
            assert!(s.bounds.contains(&c.position, dims));
            for o in &s.occluders {
                assert!((c.position - o.position).norm() >= o.radius, "{:?} inside an occluder", c.position);
            }
            assert!(c.yaw >= 0.0 && c.yaw < TAU);
            if dims == 2 {
                assert_eq!(c.position.z, 0.0);
                assert_eq!(c.pitch, 0.0);
            } else {
                assert!(c.pitch.abs() <= FRAC_PI_2);
            }
        }
        // Some candidates do reach the far side of the first occluder (the region is not cut off).
        assert!(cands.iter().any(|c| c.position.x > 0.0));
    }
}

#[test]
fn samples_are_uniform() {
    // With the disc well inside the bounds and no occluder: E[r²] = B²/2 (disc), 3B²/5 (ball); the
    // heading's mean is π; in 3D the view directions are uniform on the sphere (E[sin pitch] = 0,
    // E[sin² pitch] = 1/3) and so are the offsets (E[δz²] = B²/5).
    for dims in [2, 3] {
        let s = scene(
            json!({"dims": dims, "bounds": {"min": vec![-10.0; dims], "max": vec![10.0; dims]}, "targets": [{"position": vec![5.0; dims]}]}),
        );
        let pose = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
        let n = 200_000;
        let b = 2.0;
        let cands = planner::sample_candidates(&s, &pose, b, n, 3);
        let mean = |f: &dyn Fn(&Viewpoint) -> f64| cands.iter().map(f).sum::<f64>() / n as f64;
        let r2 = mean(&|c| c.position.norm_squared());
        let expected = if dims == 2 { b * b / 2.0 } else { 3.0 * b * b / 5.0 };
        assert!((r2 - expected).abs() < 0.01 * expected, "dims {dims}: E[r²] = {r2}, expected {expected}");
        assert!((mean(&|c| c.yaw) - std::f64::consts::PI).abs() < 0.02);
        assert!(mean(&|c| c.position.x).abs() < 0.01 && mean(&|c| c.position.y).abs() < 0.01);
        if dims == 3 {
            assert!(mean(&|c| c.pitch.sin()).abs() < 0.01);
            assert!((mean(&|c| c.pitch.sin().powi(2)) - 1.0 / 3.0).abs() < 0.01);
            assert!((mean(&|c| c.position.z.powi(2)) - b * b / 5.0).abs() < 0.01);
        }
    }
}

#[test]
fn a_million_candidates() {
    let s = sampling_scene(3);
    let pose = Viewpoint { position: Vec3::new(0.0, -1.5, 0.0), yaw: 0.0, pitch: 0.0 };
    let start = std::time::Instant::now();
    let cands = planner::sample_candidates(&s, &pose, 2.0, 1_000_000, 8);
    eprintln!("sampled 1e6 candidates in {:?}", start.elapsed());
    assert_eq!(cands.len(), 1_000_000);
    assert!(cands.iter().all(|c| planner::is_feasible(&s, &c.position)));
}

#[test]
fn an_empty_feasible_region_gives_fewer_candidates_and_the_checked_form_an_error() {
    // The pose is in the middle of a large occluder, and the budget keeps every draw inside it.
    let s = scene(json!({"dims": 2, "bounds": {"min": [-5.0, -5.0], "max": [5.0, 5.0]},
        "targets": [{"position": [4.0, 4.0]}], "occluders": [{"position": [0.0, 0.0], "radius": 2.0}]}));
    let pose = Viewpoint::planar(0.0, 0.0, 0.0);
    assert!(planner::sample_candidates(&s, &pose, 1.0, 100, 0).is_empty());
    let err = planner::sample_candidates_checked(&s, &pose, 1.0, 100, 0).unwrap_err();
    assert!(matches!(err, PermapError::InvalidRequest(_)), "{err}");
    assert_eq!(planner::sample_candidates_checked(&s, &pose, 3.0, 100, 0).unwrap().len(), 100);
}

/// The sensor's minimum range: no sampled candidate, and so no plan, comes closer to a target's
/// estimate than it; without one the planner drives onto the target (the bearing information grows
/// as 1/r²); a view inside it gains nothing from that target.
#[test]
fn plans_keep_the_minimum_range_from_every_target() {
    for dims in [2, 3] {
        let (zeros, second) = (vec![0.0; dims], [vec![3.0], vec![0.0; dims - 1]].concat());
        let s = scene(json!({"dims": dims, "bounds": {"min": vec![-5.0; dims], "max": vec![5.0; dims]},
            "targets": [{"position": zeros, "radius": 0.1}, {"position": second}]}));
        assert_eq!(s.sensor.min_range, 1.0, "the default");
        let pose = Viewpoint { position: Vec3::new(0.4, 0.0, 0.0), yaw: 0.0, pitch: 0.0 };
        let near = |v: &Viewpoint| s.targets.iter().map(|t| (t.position - v.position).norm()).fold(f64::INFINITY, f64::min);
        let cands = planner::sample_candidates(&s, &pose, 2.0, 5000, 3);
        assert_eq!(cands.len(), 5000);
        assert!(cands.iter().all(|c| near(c) >= 1.0), "{dims}D: a candidate within the minimum range");
        let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
        let options = PlanOptions { samples: 2000, budget: 2.0, seed: 5, ..PlanOptions::default() };
        let plan = planner::plan_from_pose(&mut ev, &s, &pose, &options, Task::Metric).unwrap();
        assert!(near(&plan.view) >= 1.0 && plan.utility > 0.0, "{dims}D: chose {:?}", plan.view.position);
        let mut without = s.clone();
        without.sensor.min_range = 0.0;
        let closest = planner::plan_from_pose(&mut ev, &without, &pose, &options, Task::Metric).unwrap();
        assert!(near(&closest.view) < 1.0, "{dims}D: without a minimum range the plan goes near a target");
        // From a view inside the minimum range of target 0 (facing it), its gain is 0, and without
        // the minimum range it is not.
        let inside = Viewpoint { position: Vec3::new(0.5, 0.0, 0.0), yaw: std::f64::consts::PI, pitch: 0.0 };
        assert_eq!(gain::target_gains(&s, &inside, Task::Metric)[0], 0.0);
        assert!(gain::target_gains(&without, &inside, Task::Metric)[0] > 0.0);
    }
    // A pose with every draw inside the minimum range: the checked form says so.
    let s = scene(json!({"dims": 2, "targets": [{"position": [0.0, 0.0]}], "sensor": {"min_range": 3.0}}));
    let err = planner::sample_candidates_checked(&s, &Viewpoint::planar(0.2, 0.0, 0.0), 1.0, 10, 0).unwrap_err();
    assert!(err.to_string().contains("sensor.min_range"), "{err}");
}

#[test]
fn plan_options_default_to_the_paper() {
    let o = PlanOptions::default();
    assert_eq!((o.samples, o.budget), (100, 2.0));
}

// ------------------------------------------------------------------------------------------------
// Behaviour of the selector.
//
// Every scene has one target at the origin and two candidate regions on the x axis: A, a ball of
// radius 0.5 around (3.5, 0[, 0]) in the region the factor under test affects, and B, the mirror
// image of A through x = 0 moved 0.3 m further out (each candidate mirrored with its view
// direction). With Ψ ≡ 1 the covariance is isotropic, so B is A seen from 0.3 m further away and A
// wins (more bearing information, higher detector confidence); with the factor on, Ψ ≈ 3–4 in A
// and B wins. Every other family is off.

const REGION_SAMPLES: usize = 1500;

fn regions(s: &Scene, seed: u64) -> Vec<Viewpoint> {
    let centre = Vec3::new(3.5, 0.0, 0.0);
    let a = planner::sample_candidates(s, &Viewpoint { position: centre, yaw: 0.0, pitch: 0.0 }, 0.5, REGION_SAMPLES, seed);
    assert_eq!(a.len(), REGION_SAMPLES);
    let b: Vec<Viewpoint> = a
        .iter()
        .map(|c| Viewpoint {
            position: Vec3::new(-c.position.x - 0.3, c.position.y, c.position.z),
            yaw: std::f64::consts::PI - c.yaw,
            pitch: c.pitch,
        })
        .collect();
    [a, b].concat()
}

fn behaviour_scene(dims: usize, family: &str, enabled: bool) -> Scene {
    let p = |x: f64| -> Vec<f64> { [vec![x, 0.0], vec![0.0; dims - 2]].concat() };
    let mut v = json!({
        "dims": dims,
        "bounds": {"min": vec![-6.0; dims], "max": vec![6.0; dims]},
        "targets": [{"position": p(0.0), "radius": 0.2, "class_probs": [0.4, 0.3, 0.3]}],
        "factors": {"occlusion": {"enabled": false}, "light": {"enabled": false}, "redundancy": {"enabled": false}}
    });
    match family {
        // Occluder between the target and A: its shadow (width 2·(0.2 + 0.3) = 1) covers A.
        "occlusion" => v["occluders"] = json!([{"position": p(1.5), "radius": 0.3}]),
        // A point light on B's side: A looks into the light.
        "light" => v["lights"] = json!([{"position": p(-5.8)}]),
        // A previous pose in the middle of A, with a bump wide enough to cover it.
        "redundancy" => {
            let pose =
                if dims == 2 { json!({"position": p(3.5), "heading": 3.0}) } else { json!({"position": p(3.5), "yaw": 3.0}) };
            v["previous_poses"] = json!([pose]);
            v["factors"]["redundancy"]["sigma"] = json!(1.0);
        }
        _ => unreachable!(),
    }
    v["factors"][family]["enabled"] = json!(enabled);
    scene(v)
}

/// (best utility in A, best utility in B, index of the overall best).
fn region_bests(s: &Scene, cands: &[Viewpoint], task: Task) -> (f64, f64, usize) {
    let u = gain::utilities(s, cands, task);
    let (a, b) = u.split_at(REGION_SAMPLES);
    let (_, ua) = gain::best(a).unwrap();
    let (_, ub) = gain::best(b).unwrap();
    (ua, ub, gain::best(&u).unwrap().0)
}

fn check_behaviour(dims: usize, family: &str) {
    for task in [Task::Metric, Task::Semantic] {
        for enabled in [false, true] {
            let s = behaviour_scene(dims, family, enabled);
            let cands = regions(&s, 17 + dims as u64);
            let (ua, ub, best) = region_bests(&s, &cands, task);
            let what = format!("{dims}D {family} {} {task:?}: best in A {ua}, in B {ub}", if enabled { "on" } else { "off" });
            eprintln!("{what}");
            assert!(ua > 0.0 && ub > 0.0, "{what}: a region sees nothing");
            if enabled {
                assert!(best >= REGION_SAMPLES, "{what}: the selector did not avoid A");
                assert!(ub > 1.1 * ua, "{what}: not a clear preference for B");
            } else {
                assert!(best < REGION_SAMPLES, "{what}: the selector avoided A with the factor off");
                assert!(ua > 1.01 * ub, "{what}: not a clear preference for A");
            }
        }
    }
}

#[test]
fn selector_avoids_the_shadow_of_an_occluder_only_when_occlusion_is_on() {
    check_behaviour(2, "occlusion");
    check_behaviour(3, "occlusion");
}

#[test]
fn selector_avoids_looking_into_a_light_only_when_the_light_factor_is_on() {
    check_behaviour(2, "light");
    check_behaviour(3, "light");
}

#[test]
fn selector_avoids_previous_poses_only_when_redundancy_is_on() {
    check_behaviour(2, "redundancy");
    check_behaviour(3, "redundancy");
}

/// The same choices through the evaluator's fast CPU path and `planner::plan`.
#[test]
fn plan_with_the_cpu_evaluator_makes_the_same_choices() {
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    for family in ["occlusion", "light", "redundancy"] {
        for dims in [2, 3] {
            for task in [Task::Metric, Task::Semantic] {
                for enabled in [false, true] {
                    let s = behaviour_scene(dims, family, enabled);
                    let cands = regions(&s, 17 + dims as u64);
                    let plan = planner::plan(&mut ev, &s, &cands, task).unwrap();
                    let what = format!("{dims}D {family} {enabled} {task:?}");
                    assert_eq!(plan.index >= REGION_SAMPLES, enabled, "{what}");
                    assert_eq!(plan.view, cands[plan.index]);
                    assert_eq!(plan.candidates, cands.len());
                    assert_eq!(plan.gains, gain::target_gains(&s, &plan.view, task));
                    assert_eq!(plan.utility, gain::utility(&s, &plan.view, task));
                    // The evaluator's choice is the reference's, up to MODEL.md's tolerance.
                    let u = gain::utilities(&s, &cands, task);
                    let (_, best) = gain::best(&u).unwrap();
                    assert!(
                        best - plan.utility <= 1e-4 * best.max(1.0),
                        "{what}: chose {} of reference best {best}",
                        plan.utility
                    );
                }
            }
        }
    }
}

#[test]
fn plan_rejects_empty_candidates_and_semantic_without_beliefs() {
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let s = scene(json!({"dims": 2, "targets": [{"position": [1.0, 0.0]}]}));
    let err = planner::plan(&mut ev, &s, &[], Task::Metric).unwrap_err();
    assert!(matches!(err, PermapError::InvalidRequest(_)), "{err}");
    let cands = [Viewpoint::planar(0.0, 0.0, 0.0)];
    let err = planner::plan(&mut ev, &s, &cands, Task::Semantic).unwrap_err();
    assert!(matches!(err, PermapError::InvalidRequest(_)), "{err}");
    assert!(err.to_string().contains("class_probs"), "{err}");
    let plan = planner::plan(&mut ev, &s, &cands, Task::Metric).unwrap();
    assert_eq!(plan.index, 0);
    assert!(plan.utility > 0.0);
}

#[test]
fn plan_from_pose_samples_with_the_options() {
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let s = scene(random_scene_json(2, 12));
    let pose = Viewpoint::planar(0.0, 0.0, 0.0);
    let options = PlanOptions { samples: 300, budget: 2.0, seed: 4, ..PlanOptions::default() };
    let plan = planner::plan_from_pose(&mut ev, &s, &pose, &options, Task::Metric).unwrap();
    assert_eq!(plan.candidates, 300);
    let cands = planner::sample_candidates(&s, &pose, 2.0, 300, 4);
    assert_eq!(plan.view, cands[plan.index]);
}

#[test]
fn a_2d_candidate_off_the_plane_is_refused_by_name() {
    let s = scene(json!({"dims": 2, "targets": [{"position": [1.0, 0.0]}]}));
    let mut cands: Vec<Viewpoint> = (0..10).map(|i| Viewpoint::planar(0.1 * i as f64, 0.0, 0.0)).collect();
    cands[7].position.z = 0.5;
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let mut out = vec![1.0f32; 3];
    let errors = [
        ev.log_psi_candidates_into(&s, &cands, &mut out).unwrap_err(),
        ev.utilities(&s, &cands, Task::Metric).unwrap_err(),
        ev.best(&s, &cands, Task::Metric).unwrap_err(),
    ];
    for err in errors {
        assert!(matches!(err, PermapError::InvalidRequest(_)), "{err}");
        assert!(err.to_string().contains("candidate 7") && err.to_string().contains("z = 0.5"), "{err}");
    }
    assert!(out.is_empty(), "nothing half-written");
    cands[7].position.z = 0.0;
    assert_eq!(ev.log_psi_candidates(&s, &cands).unwrap().len(), 10);
    // The first one off the plane is named, beyond the first part of the search too.
    let mut many: Vec<Viewpoint> = (0..40_000).map(|i| Viewpoint::planar(1e-4 * i as f64, 0.0, 0.0)).collect();
    many[39_000].position.z = -2.0;
    many[17_001].position.z = f64::NAN;
    let err = ev.best(&s, &many, Task::Metric).unwrap_err();
    assert!(err.to_string().contains("candidate 17001 has z = NaN"), "{err}");
}

/// `--backend reference` is the `f64` model behind the evaluator's interface: its ln Ψ, grid and
/// utilities are the model's values rounded to `f32`, its choice is the model's argmax with the
/// `f64` utility, and it refuses the same bad requests as the fast paths.
#[test]
fn the_reference_backend_answers_with_the_f64_model() {
    use permap::model::factors;
    use permap::testkit::workloads::{random_candidates, random_scene};
    use permap::{Grid, Reduction, TargetSelection};
    let mut ev = Evaluator::new(BackendChoice::Reference).unwrap();
    assert!(ev.describe().starts_with("reference: f64 model"), "{}", ev.describe());
    assert!(!ev.uses_gpu());
    assert_eq!(ev.backend(), BackendChoice::Reference);
    assert_eq!(Evaluator::new(BackendChoice::Cpu).unwrap().backend(), BackendChoice::Cpu);
    for (dims, seed) in [(2, 3u64), (3, 4)] {
        let s = random_scene(seed, dims, 7, permap::scene::Profile::Paper);
        let cands = random_candidates(&s, 400, seed + 10);
        let want: Vec<f32> = factors::log_psi_candidates(&s, &cands).iter().map(|&v| v as f32).collect();
        assert_eq!(ev.log_psi_candidates(&s, &cands).unwrap(), want);
        let grid = Grid::for_scene(&s, 12).unwrap();
        let sel = TargetSelection::Reduce(Reduction::Mean);
        let want: Vec<f32> = factors::log_psi_grid(&s, &grid, sel).iter().map(|&v| v as f32).collect();
        assert_eq!(ev.log_psi_grid(&s, &grid, sel).unwrap(), want);
        for task in [Task::Metric, Task::Semantic] {
            let u = gain::utilities(&s, &cands, task);
            let want: Vec<f32> = u.iter().map(|&v| v as f32).collect();
            assert_eq!(ev.utilities(&s, &cands, task).unwrap(), want);
            let (index, utility) = gain::best(&u).unwrap();
            let best = ev.best(&s, &cands, task).unwrap();
            assert_eq!((best.index, best.utility), (index, utility));
        }
        let missing = TargetSelection::Target(s.targets.len());
        assert!(matches!(ev.log_psi_grid(&s, &grid, missing), Err(PermapError::InvalidRequest(_))));
        assert!(matches!(ev.best(&s, &[], Task::Metric), Err(PermapError::InvalidRequest(_))));
    }
}

/// Every named choice parses from its name in any case, and an unknown one names what it takes.
#[test]
fn named_choices_parse_from_their_names() {
    use permap::Reduction;
    for b in BackendChoice::ALL {
        assert_eq!(b.name().to_uppercase().parse::<BackendChoice>().unwrap(), b);
    }
    for t in Task::ALL {
        assert_eq!(t.name().parse::<Task>().unwrap(), t);
    }
    for r in Reduction::ALL {
        assert_eq!(r.name().parse::<Reduction>().unwrap(), r);
    }
    let err = "quantum".parse::<BackendChoice>().unwrap_err().to_string();
    assert!(err.contains("unknown backend \"quantum\"; expected auto, gpu, cpu or reference"), "{err}");
    let err = "x".parse::<Task>().unwrap_err().to_string();
    assert!(err.contains("expected metric or semantic"), "{err}");
}

/// A sampled plan streamed in batches draws the same candidates and makes the same choice as the
/// plan of the whole candidate set, holding at most one batch at a time.
#[test]
fn a_streamed_plan_equals_the_plan_of_the_whole_set() {
    use permap::planner::{PLAN_BATCH_CHUNKS, PlanBatch, SAMPLING_CHUNK};
    let s = sampling_scene(2);
    let pose = Viewpoint::planar(0.0, 0.0, 0.0);
    let batch = PLAN_BATCH_CHUNKS * SAMPLING_CHUNK;
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    for (n, seed) in [(1usize, 0u64), (5000, 1), (2 * batch + 777, 2)] {
        let options = PlanOptions { samples: n, budget: 2.0, seed, ..PlanOptions::default() };
        let cands = planner::sample_candidates_checked(&s, &pose, options.budget, n, seed).unwrap();
        let (want, want_u) = planner::plan_with_utilities(&mut ev, &s, &cands, Task::Metric).unwrap();
        let (mut seen, mut utilities) = (Vec::new(), Vec::new());
        let mut observe = |b: &PlanBatch<'_>| -> permap::Result<()> {
            assert!(b.candidates.len() <= batch, "a batch of {} candidates", b.candidates.len());
            assert_eq!(b.first, seen.len());
            assert_eq!(b.requested, n);
            seen.extend_from_slice(b.candidates);
            utilities.extend_from_slice(b.utilities.expect("asked for"));
            assert_eq!(b.drawn, seen.len());
            Ok(())
        };
        let got = planner::plan_streamed(&mut ev, &s, &pose, &options, Task::Metric, Some((&mut observe, true))).unwrap();
        assert_eq!(got, want, "n = {n}");
        assert_eq!(seen, cands);
        assert_eq!(utilities, want_u);
        let alone = planner::plan_from_pose(&mut ev, &s, &pose, &options, Task::Metric).unwrap();
        assert_eq!(alone, planner::plan(&mut ev, &s, &cands, Task::Metric).unwrap());
    }
    // An observer's error stops the plan.
    let mut fail = |_: &PlanBatch<'_>| -> permap::Result<()> { Err(PermapError::InvalidRequest("stop".into())) };
    let options = PlanOptions { samples: 10, budget: 2.0, seed: 0, ..PlanOptions::default() };
    assert!(planner::plan_streamed(&mut ev, &s, &pose, &options, Task::Metric, Some((&mut fail, false))).is_err());
}

/// A request larger than the memory at hand is refused before anything is allocated, naming what
/// it needs: against an explicit limit, and against what the machine has (a 3D grid of 10¹² cells).
#[test]
fn requests_beyond_the_memory_are_refused_before_they_start() {
    use permap::testkit::workloads::{standard_candidates, standard_scene};
    use permap::{Grid, TargetSelection};
    let scene = standard_scene(3, 1);
    for choice in [BackendChoice::Cpu, BackendChoice::Reference] {
        let mut ev = Evaluator::new(choice).unwrap();
        let huge = Grid::new(3, scene.bounds, 100_000, 100_000, 100).unwrap();
        let mut values = vec![1.0f32; 3];
        let err = ev.log_psi_grid_into(&scene, &huge, TargetSelection::Target(0), &mut values).unwrap_err();
        assert!(matches!(err, PermapError::OutOfMemory(_)), "{choice:?}: {err}");
        assert!(err.to_string().contains("a grid of 1000000000000 cells needs 10.9 TiB"), "{err}");
        assert!(values.is_empty(), "nothing half-written");

        ev.set_memory_limit(Some(1 << 20));
        let grid = Grid::new(3, scene.bounds, 64, 64, 64).unwrap();
        let err = ev.log_psi_grid(&scene, &grid, TargetSelection::Target(0)).unwrap_err();
        assert!(err.to_string().contains("is the memory limit"), "{err}");
        let cands = standard_candidates(&scene, 30_000, 1);
        assert!(matches!(ev.log_psi_candidates(&scene, &cands), Err(PermapError::OutOfMemory(_))));
        assert!(matches!(ev.utilities(&scene, &cands, Task::Metric), Err(PermapError::OutOfMemory(_))));
        assert!(matches!(ev.best(&scene, &cands, Task::Metric), Err(PermapError::OutOfMemory(_))));
        ev.set_memory_limit(None);
        assert!(ev.best(&scene, &cands, Task::Metric).is_ok());
    }
}
