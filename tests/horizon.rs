//! The horizon planner: horizon 1 is the paper's planner, the greedy sequence follows the expected
//! beliefs, MCTS is seeded and independent of the thread count, the fast paths agree with the
//! reference on the tree's utilities, and bad settings are refused by name before a search starts.

mod common;

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use permap::error::PermapError;
use permap::model::gain;
use permap::planner::belief::after_view;
use permap::planner::tree::{DeeperViews, DiscViews, HorizonOptions, Reachable, Rollout, Search, ViewSource, plan_horizon};
use permap::planner::{self, PlanOptions};
use permap::scene::geodesic::{ReachField, path_length};
use permap::scene::{Scene, Viewpoint};
use permap::testkit::verify;
use permap::{BackendChoice, Evaluator, Task};

fn examples(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join("scenes").join(name)
}

fn office() -> Scene {
    Scene::load(&examples("office.json")).unwrap()
}

/// Poses in the office's free space.
const POSES: [(f64, f64); 3] = [(10.0, 6.0), (16.0, 6.5), (3.0, 2.0)];

fn pose(i: usize) -> Viewpoint {
    Viewpoint::planar(POSES[i].0, POSES[i].1, 0.0)
}

fn disc(samples: usize, seed: u64) -> DiscViews {
    DiscViews { options: PlanOptions { samples, budget: 2.0, seed, clearance: 0.0 }, deeper: DeeperViews::Geodesic }
}

fn options(search: Search, horizon: usize, iterations: usize) -> HorizonOptions {
    HorizonOptions { search, horizon, iterations, seed: 11, ..HorizonOptions::default() }
}

#[test]
fn horizon_one_is_the_paper_planner() {
    let scene = office();
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    for task in [Task::Metric, Task::Semantic] {
        for (i, seed) in [(0, 3), (1, 4), (2, 5)] {
            let plan_options = PlanOptions { samples: 200, budget: 2.0, seed, clearance: 0.0 };
            let today = planner::plan_from_pose(&mut ev, &scene, &pose(i), &plan_options, task).unwrap();
            let greedy = plan_horizon(&mut ev, &scene, &pose(i), &disc(200, seed), &options(Search::Greedy, 1, 1), task).unwrap();
            // MCTS at horizon 1 without a travel cost, every candidate visited: the same choice.
            let mcts_options = HorizonOptions { travel_cost: 0.0, ..options(Search::Mcts, 1, 400) };
            let mcts = plan_horizon(&mut ev, &scene, &pose(i), &disc(200, seed), &mcts_options, task).unwrap();
            for p in [&greedy, &mcts] {
                assert_eq!(p.steps.len(), 1);
                assert_eq!(p.steps[0].index, today.index, "{task:?} pose {i}");
                assert_eq!(p.steps[0].reach.view, today.view);
                assert_eq!(p.steps[0].gains, today.gains);
                assert_eq!(p.candidates, today.candidates);
            }
        }
    }
}

#[test]
fn the_greedy_sequence_follows_the_expected_beliefs() {
    let scene = office();
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    for (task, deeper) in [Task::Metric, Task::Semantic].into_iter().flat_map(|t| DeeperViews::ALL.map(|d| (t, d))) {
        let o = options(Search::Greedy, 3, 1);
        let p = plan_horizon(&mut ev, &scene, &pose(0), &DiscViews { deeper, ..disc(100, 3) }, &o, task).unwrap();
        assert_eq!(p.steps.len(), 3);
        let first = planner::plan_from_pose(&mut ev, &scene, &pose(0), &disc(100, 3).options, task).unwrap();
        assert_eq!(p.steps[0].reach.view, first.view);
        let mut s = scene.clone();
        let mut at = pose(0);
        let mut value = 0.0;
        for (d, step) in p.steps.iter().enumerate() {
            assert_eq!(step.gains, gain::target_gains(&s, &step.reach.view, task), "{task:?} step {d}");
            // The path is the geodesic one from the view before (the office has a map): it starts
            // there, ends at the view, keeps to free cells, and its length is the polyline's.
            let field = ReachField::compute(&s, &at.position, 0.0, 2.0).unwrap();
            let path = &step.reach.path;
            assert_eq!((path[0], *path.last().unwrap()), (at.position, step.reach.view.position));
            assert!(path.windows(2).all(|w| field.segment_is_clear(&w[0], &w[1])), "{task:?} step {d}: {path:?}");
            assert!((step.reach.length - path_length(path)).abs() < 1e-12);
            assert!(step.reach.length <= field.distance(&step.reach.view.position).unwrap() + 1e-9);
            if deeper == DeeperViews::Straight && d > 0 {
                // Below the root a straight move: the segment, its length the straight distance.
                assert_eq!(path.len(), 2, "{task:?} step {d}");
                assert!((step.reach.length - (at.position - step.reach.view.position).norm()).abs() < 1e-12);
            }
            let reward = step.gains.iter().sum::<f64>() - o.travel_cost * step.reach.length;
            assert!((step.reward - reward).abs() < 1e-12);
            value += o.discount.powi(d as i32) * reward;
            // Every view lies within the budget of the view before it.
            assert!(step.reach.length <= 2.0 + 1e-12);
            s = after_view(&s, &step.reach.view, task);
            at = step.reach.view;
        }
        assert!((p.value - value).abs() < 1e-9);
        assert_eq!(s.previous_poses.len(), scene.previous_poses.len() + 3);
        assert_eq!(p.requests, 3);
        assert_eq!(p.views_evaluated, 300);
        let json = p.to_json(2, task);
        assert_eq!(json["sequence"].as_array().unwrap().len(), 3);
        assert_eq!(json["best"], json["sequence"][0]);
        assert_eq!(json["best"]["index"], first.index);
        assert_eq!(json["best"]["path"].as_array().unwrap().len(), p.steps[0].reach.path.len());
        assert_eq!(json["search"]["planner"], "greedy");
    }
}

#[test]
fn mcts_is_seeded_and_independent_of_the_thread_count() {
    let scene = office();
    for (rollout, deeper) in [
        (Rollout::Greedy, DeeperViews::Geodesic),
        (Rollout::Random, DeeperViews::Geodesic),
        (Rollout::Greedy, DeeperViews::Straight),
    ] {
        let o = HorizonOptions { rollout, ..options(Search::Mcts, 3, 60) };
        let run = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
                plan_horizon(&mut ev, &scene, &pose(0), &DiscViews { deeper, ..disc(64, seed) }, &o, Task::Metric).unwrap()
            })
        };
        let one = run(1, 7);
        let two = run(2, 7);
        assert_eq!(one.steps, two.steps, "{rollout:?} {deeper:?}");
        assert_eq!(
            (one.value, one.views_evaluated, one.requests, one.nodes),
            (two.value, two.views_evaluated, two.requests, two.nodes)
        );
        assert_eq!(one.steps.len(), 3);
        // The 60 first visits' rollouts in one request a level, after the root's.
        assert!(one.requests >= 3 && one.requests <= 1 + 60 * 2, "{} requests", one.requests);
        assert_eq!(one.views_evaluated % 64, 0);
        assert!(one.views_evaluated >= 64 * (1 + 60 * 2) / 2, "{} views", one.views_evaluated);
        let other = run(2, 8);
        assert_ne!(other.steps, one.steps, "another seed draws other views");
    }
}

#[test]
fn mcts_looks_past_the_greedy_choice() {
    // The return MCTS finds for its sequence is at least the greedy sequence's on the same tree:
    // its first rollout is the greedy sequence.
    let scene = office();
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    for i in 0..POSES.len() {
        let greedy = plan_horizon(&mut ev, &scene, &pose(i), &disc(64, 9), &options(Search::Greedy, 3, 1), Task::Metric).unwrap();
        let mcts = plan_horizon(&mut ev, &scene, &pose(i), &disc(64, 9), &options(Search::Mcts, 3, 150), Task::Metric).unwrap();
        let greedy_return: f64 = {
            let o = options(Search::Greedy, 3, 1);
            greedy.steps.iter().enumerate().map(|(d, s)| o.discount.powi(d as i32) * s.reward).sum()
        };
        assert!(
            mcts.value >= greedy_return - 1e-3 * greedy_return.abs().max(1.0),
            "pose {i}: mcts {} greedy {greedy_return}",
            mcts.value
        );
    }
}

/// A view source that records every request the tree makes of it (the scene and the views).
struct Recording<'a> {
    inner: &'a dyn ViewSource,
    seen: RefCell<Vec<(Scene, Vec<Viewpoint>)>>,
}

impl ViewSource for Recording<'_> {
    fn views(&self, scene: &Scene, pose: &Viewpoint, node: u64) -> permap::Result<Vec<Reachable>> {
        let v = self.inner.views(scene, pose, node)?;
        self.seen.borrow_mut().push((scene.clone(), v.iter().map(|r| r.view).collect()));
        Ok(v)
    }
    fn most_views(&self) -> usize {
        self.inner.most_views()
    }
}

#[test]
fn the_fast_paths_agree_with_the_reference_on_the_trees_utilities() {
    let scene = office();
    let mut reference = Evaluator::new(BackendChoice::Reference).unwrap();
    let mut cpu = common::gpu::cpu_evaluator();
    let mut gpu = common::gpu::shared_gpu("the_fast_paths_agree_with_the_reference_on_the_trees_utilities");
    for task in [Task::Metric, Task::Semantic] {
        let source = disc(48, 21);
        let recording = Recording { inner: &source, seen: RefCell::new(Vec::new()) };
        let o = options(Search::Mcts, 3, 25);
        let planned = plan_horizon(&mut reference, &scene, &pose(0), &recording, &o, task).unwrap();
        let requests = recording.seen.into_inner();
        // Every node's views were evaluated, some nodes side by side in one request.
        assert_eq!(requests.iter().map(|(_, v)| v.len()).sum::<usize>(), planned.views_evaluated);
        assert!(requests.len() > 10 && planned.requests <= requests.len());
        // Deeper nodes carry the branch's views as previous poses and updated beliefs.
        assert!(requests.iter().any(|(s, _)| s.previous_poses.len() == scene.previous_poses.len() + 2));
        let mut evs: Vec<&mut Evaluator> = vec![&mut cpu];
        if let Some(g) = gpu.as_mut() {
            evs.push(&mut *g);
        }
        for ev in evs {
            let mut total = verify::Comparison::default();
            for (s, views) in &requests {
                total.merge(verify::check_utilities(ev, s, views, task, None).unwrap());
            }
            assert!(total.passed(), "{} {task:?}: {}", ev.describe(), total.summary());
            assert!(total.compared > 1000, "{}", total.summary());
            // The same tree planned on this path: the same first view, or one whose reference
            // reward ties within the tolerance.
            let p = plan_horizon(ev, &scene, &pose(0), &source, &o, task).unwrap();
            let (a, b) = (&p.steps[0], &planned.steps[0]);
            assert!(
                a.index == b.index || (a.reward - b.reward).abs() <= 1e-3 * b.reward.abs().max(1.0),
                "{}: {} vs {}",
                ev.describe(),
                a.reward,
                b.reward
            );
        }
    }
}

#[test]
fn bad_settings_are_refused_by_name_before_the_search_starts() {
    let scene = office();
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let refused = |ev: &mut Evaluator, o: HorizonOptions| {
        let source = Recording { inner: &disc(100, 0), seen: RefCell::new(Vec::new()) };
        let e = plan_horizon(ev, &scene, &pose(0), &source, &o, Task::Metric).unwrap_err();
        assert!(source.seen.borrow().is_empty(), "refused before any view was drawn: {e}");
        e
    };
    let e = refused(&mut ev, options(Search::Greedy, 0, 1));
    assert!(matches!(e, PermapError::InvalidRequest(_)) && e.to_string().contains("horizon 0"), "{e}");
    let e = refused(&mut ev, options(Search::Mcts, 1000, 10));
    assert!(e.to_string().contains("horizon 1000: at most 64"), "{e}");
    let e = refused(&mut ev, options(Search::Mcts, 3, 0));
    assert!(e.to_string().contains("iterations 0"), "{e}");
    let e = refused(&mut ev, HorizonOptions { discount: 1.5, ..options(Search::Mcts, 3, 10) });
    assert!(e.to_string().contains("discount 1.5"), "{e}");
    let e = refused(&mut ev, HorizonOptions { travel_cost: -1.0, ..options(Search::Mcts, 3, 10) });
    assert!(e.to_string().contains("travel_cost -1"), "{e}");
    // A tree beyond the machine, and one beyond the evaluator's limit.
    let e = refused(&mut ev, options(Search::Mcts, 64, usize::MAX / 64));
    assert!(matches!(e, PermapError::OutOfMemory(_)) && e.to_string().contains("iterations"), "{e}");
    ev.set_memory_limit(Some(1 << 20));
    let e = refused(&mut ev, options(Search::Mcts, 3, 10_000));
    assert!(e.to_string().contains("is the memory limit"), "{e}");
    ev.set_memory_limit(None);
}

// ------------------------------------------------------------------------------------------------
// The command line.

fn run(args: &[&str]) -> std::process::Output {
    common::permap_with_env(args, &[])
}

#[test]
fn plan_horizon_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let scene = examples("office.json");
    let scene = common::s(&scene);
    let one = dir.path().join("one.json");
    let plain = dir.path().join("plain.json");
    let three = dir.path().join("three.json");
    let base = ["plan", "--scene", scene, "--pose", "10,6,0", "--samples", "200", "--seed", "3", "--backend", "cpu"];
    let ok = |extra: &[&str], out: &Path| {
        let mut args: Vec<&str> = base.to_vec();
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", common::s(out)]);
        let o = run(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(out).unwrap()).unwrap()
    };
    // Horizon 1 is today's planner, bit for bit, whatever the planner.
    let a = ok(&[], &plain);
    let b = ok(&["--horizon", "1", "--planner", "mcts"], &one);
    assert_eq!(a, b);
    let c = ok(&["--horizon", "3", "--planner", "mcts", "--iterations", "50"], &three);
    assert_eq!(c["sequence"].as_array().unwrap().len(), 3);
    assert_eq!(c["search"]["horizon"], 3);
    assert_eq!(c["search"]["deeper_views"], "geodesic");
    let straight = dir.path().join("straight.json");
    let d = ok(&["--horizon", "3", "--planner", "mcts", "--iterations", "50", "--deeper-views", "straight"], &straight);
    assert_eq!(d["search"]["deeper_views"], "straight");
    // The root's candidates are the same either way; only the views below it differ.
    assert_eq!(d["candidates"], c["candidates"]);
    assert!(c["views_evaluated"].as_u64().unwrap() >= 600);
    for (extra, name) in [
        (&["--horizon", "0"][..], "--horizon 0"),
        (&["--horizon", "100000"][..], "--horizon 100000"),
        (&["--horizon", "3", "--planner", "mcts", "--iterations", "0"][..], "--iterations 0"),
        (&["--horizon", "3", "--discount", "2"][..], "--discount 2"),
        (&["--horizon", "3", "--travel-cost=-1"][..], "--travel-cost -1"),
    ] {
        let bad = dir.path().join("bad.json");
        let mut args: Vec<&str> = base.to_vec();
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", common::s(&bad)]);
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert!(!o.status.success() && lines.len() == 1 && lines[0].contains(name), "{extra:?}: {err:?}");
        assert!(!bad.exists(), "nothing written");
    }
    let o =
        run(&[&base[..], &["--horizon", "3", "--planner", "mcts", "--iterations", "100000000", "--max-memory", "10MB"]].concat());
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success() && err.contains("memory") && err.contains("iterations"), "{err}");
}
