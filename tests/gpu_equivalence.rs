//! The GPU path and the fast CPU path against the `f64` reference on random scenes: 2D and 3D
//! grids, candidate sets, every ablation, both profiles (MODEL.md's tolerance and boundary rule).

mod common;

use permap::Task;
use permap::model::{factors as reference, gain};
use permap::testkit::{verify, workloads};

#[test]
fn fast_cpu_matches_reference() {
    let mut cpu = common::gpu::cpu_evaluator();
    let report = verify::run(32, 7, &mut [&mut cpu]).unwrap();
    println!("{}", report.table());
    assert!(report.passed(), "{}", report.table());
}

#[test]
fn gpu_matches_reference() {
    let Some(mut gpu) = common::gpu::shared_gpu("gpu_matches_reference") else {
        return;
    };
    let report = verify::run(32, 7, &mut [&mut *gpu]).unwrap();
    println!("{}", report.table());
    assert!(report.passed(), "{}", report.table());
}

#[test]
fn comparison_fails_when_one_value_is_perturbed() {
    let mut cpu = common::gpu::cpu_evaluator();
    let (scene, grid, sel, cands) = verify::workload(11, 3);
    let reference = reference::log_psi_grid(&scene, &grid, sel);
    let mut got = cpu.log_psi_grid(&scene, &grid, sel).unwrap();
    let none = vec![false; got.len()];
    assert!(verify::compare("grid", &reference, &got, &none, true).passed());
    let i = got.len() / 2;
    got[i] += 1e-3 * (1.0 + got[i].abs());
    let c = verify::compare("grid", &reference, &got, &none, true);
    assert!(!c.passed(), "a perturbed value must fail: {}", c.summary());
    assert_eq!(c.failed, 1);
    assert!(c.failures[0].contains(&format!("[{i}]")), "the message names the index: {}", c.failures[0]);
    // A missing output fails too, and so do NaN and too many exclusions.
    assert!(!verify::compare("grid", &reference, &got[1..], &none, true).passed());
    let mut nan = cpu.log_psi_grid(&scene, &grid, sel).unwrap();
    nan[0] = f32::NAN;
    assert!(!verify::compare("grid", &reference, &nan, &none, true).passed());
    let all = vec![true; reference.len()];
    assert!(!verify::compare("grid", &reference, &nan, &all, true).passed());
    // Utilities: a perturbed utility and a wrong choice fail.
    let task = Task::Metric;
    let u_ref = gain::utilities(&scene, &cands, task);
    let mut u = cpu.utilities(&scene, &cands, task).unwrap();
    let ex = vec![false; u.len()];
    assert!(verify::compare("U", &u_ref, &u, &ex, false).passed());
    let j = u.len() / 3;
    u[j] += 1e-3 * (1.0 + u[j].abs());
    assert!(!verify::compare("U", &u_ref, &u, &ex, false).passed());
}

#[test]
fn gpu_and_cpu_pick_the_same_views_on_larger_sets() {
    let mut cpu = common::gpu::cpu_evaluator();
    let gpu = common::gpu::shared_gpu("gpu_and_cpu_pick_the_same_views_on_larger_sets");
    let mut gpu = gpu;
    for i in 0..4 {
        let (scene, _, _, _) = verify::workload(21, i);
        let cands = workloads::random_candidates(&scene, 5000, 99 + i as u64);
        for task in verify::tasks_of(&scene) {
            let reference = gain::utilities(&scene, &cands, task);
            let mut evs: Vec<&mut permap::Evaluator> = vec![&mut cpu];
            if let Some(g) = gpu.as_mut() {
                evs.push(&mut *g);
            }
            for ev in evs {
                let c = verify::check_best(ev, &scene, &cands, task, &reference).unwrap();
                assert!(c.passed(), "{}: {}", ev.describe(), c.summary());
                let u = verify::check_utilities(ev, &scene, &cands, task, None).unwrap();
                assert!(u.passed(), "{}: {}", ev.describe(), u.summary());
            }
        }
    }
}

/// 10^6 candidates: a seeded subset of 10^4 utilities against the reference, and the argmax: every
/// candidate whose fast-path utility is within a margin of the maximum (a superset of the true
/// best, given the tolerance checked on the subset) is evaluated by the reference.
#[test]
fn a_million_candidates_on_both_paths() {
    use rand::{Rng, SeedableRng};
    let mut cpu = common::gpu::cpu_evaluator();
    let mut gpu = common::gpu::shared_gpu("a_million_candidates_on_both_paths");
    for (i, task) in [(0usize, Task::Metric), (1, Task::Semantic)] {
        let (scene, _, _, _) = verify::workload(31, i * 3 + 1);
        let cands = workloads::random_candidates(&scene, 1_000_000, 1234 + i as u64);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42 + i as u64);
        let subset: Vec<usize> = (0..10_000).map(|_| rng.random_range(0..cands.len())).collect();
        let mut evs: Vec<&mut permap::Evaluator> = vec![&mut cpu];
        if let Some(g) = gpu.as_mut() {
            evs.push(&mut *g);
        }
        for ev in evs {
            let c = verify::check_utilities(ev, &scene, &cands, task, Some(&subset)).unwrap();
            assert!(c.passed(), "{} {task:?} ({}D): {}", ev.describe(), scene.dims, c.summary());
            let u = ev.utilities(&scene, &cands, task).unwrap();
            let best = ev.best(&scene, &cands, task).unwrap();
            assert_eq!(best.index, permap::vocab::argmax(&u).unwrap().index, "best is the argmax of utilities");
            let margin = 1e-3 * best.utility.abs().max(1.0);
            let near: Vec<usize> = (0..u.len()).filter(|&j| u[j] as f64 >= best.utility - margin).collect();
            assert!(near.len() < 5000, "{} candidates near the maximum", near.len());
            let picked: Vec<permap::Viewpoint> = near.iter().map(|&j| cands[j]).collect();
            let r = gain::utilities(&scene, &picked, task);
            let (k, u_best) = gain::best(&r).unwrap();
            let u_chosen = r[near.iter().position(|&j| j == best.index).unwrap()];
            assert!(
                near[k] == best.index || (u_best - u_chosen).abs() <= 2e-4 * u_best.abs().max(1.0),
                "{}: chose {} (reference U {u_chosen}), the reference best is {} (U {u_best})",
                ev.describe(),
                best.index,
                near[k]
            );
        }
    }
}

/// `psi_power` 2 (`R·Ψ²`, MODEL.md "Calibrated factors") on both fast paths: ln Ψ of grids and
/// candidates, the utilities and the best view of both tasks against the reference, on 16 of
/// `verify`'s scenes (both dimensions and profiles, maps, every ablation) with the power set to 2.
/// A path that ignored the power would be compared with a reference that doubles ln Ψ: the last
/// part checks that such a path fails (ln Ψ with the power 1 against the reference's with 2).
#[test]
fn psi_power_two_on_both_paths() {
    let mut cpu = common::gpu::cpu_evaluator();
    let mut gpu = common::gpu::shared_gpu("psi_power_two_on_both_paths");
    let mut evs: Vec<&mut permap::Evaluator> = vec![&mut cpu];
    if let Some(g) = gpu.as_mut() {
        evs.push(&mut *g);
    }
    for ev in evs {
        let mut total = verify::Comparison::default();
        for i in 0..16 {
            let (mut scene, grid, sel, cands) = verify::workload(41, i);
            scene.factors.psi_power = 2;
            total.merge(verify::check_grid(ev, &scene, &grid, sel).unwrap());
            total.merge(verify::check_candidates(ev, &scene, &cands).unwrap());
            for task in verify::tasks_of(&scene) {
                let reference = gain::utilities(&scene, &cands, task);
                total.merge(verify::check_utilities(ev, &scene, &cands, task, None).unwrap());
                total.merge(verify::check_best(ev, &scene, &cands, task, &reference).unwrap());
            }
        }
        assert!(total.passed(), "{} with psi_power 2: {}", ev.describe(), total.summary());
        assert!(total.compared > 10_000, "{} values compared", total.compared);
    }
    // The comparison sees the power: the fast path's ln Ψ at p = 1 fails against the reference's at
    // p = 2 on every scene with some factor above 1.
    let mut failing = 0;
    for i in 0..16 {
        let (mut scene, _, _, cands) = verify::workload(41, i);
        let p1 = cpu.log_psi_candidates(&scene, &cands).unwrap();
        scene.factors.psi_power = 2;
        let p2 = reference::log_psi_candidates(&scene, &cands);
        if p2.iter().all(|v| v.abs() < 1e-3) {
            continue;
        }
        let none = vec![false; p2.len()];
        assert!(!verify::compare("ln Ψ", &p2, &p1, &none, true).passed(), "scene {i}: the power 1 passes for 2");
        failing += 1;
    }
    assert!(failing >= 8, "only {failing} of 16 scenes have a factor above 1");
}

/// `sensor.min_range` on both fast paths: on 16 of `verify`'s scenes with the minimum range set to
/// 0.4 of the range (so that many of the candidates drawn near a target have it inside),
/// the utilities and the best view of both tasks agree with the reference, and ln Ψ is the same as
/// without a minimum range (MODEL.md: it decides visibility, not Ψ). A path that ignored it fails:
/// its utilities with `min_range` 0 against the reference's with it.
#[test]
fn min_range_on_both_paths() {
    let mut cpu = common::gpu::cpu_evaluator();
    let mut gpu = common::gpu::shared_gpu("min_range_on_both_paths");
    let scenes: Vec<_> = (0..16)
        .map(|i| {
            let (mut scene, _, _, cands) = verify::workload(51, i);
            scene.sensor.min_range = 0.4 * scene.sensor.range;
            scene.validate("<min_range scene>").unwrap();
            (scene, cands)
        })
        .collect();
    // Pairs a minimum range hides: visible without it, not with it.
    let mut hidden = 0;
    for (scene, cands) in &scenes {
        let mut without = scene.clone();
        without.sensor.min_range = 0.0;
        for c in cands {
            for t in &scene.targets {
                hidden += (permap::model::sensor::is_visible(&without, c, &t.position)
                    && !permap::model::sensor::is_visible(scene, c, &t.position)) as usize;
            }
        }
        assert_eq!(
            reference::log_psi_candidates(scene, cands),
            reference::log_psi_candidates(&without, cands),
            "Ψ does not depend on it"
        );
    }
    println!("{hidden} (candidate, target) pairs inside the minimum range");
    assert!(hidden > 400, "only {hidden} (candidate, target) pairs inside the minimum range");
    let mut evs: Vec<&mut permap::Evaluator> = vec![&mut cpu];
    if let Some(g) = gpu.as_mut() {
        evs.push(&mut *g);
    }
    for ev in evs {
        let mut total = verify::Comparison::default();
        for (scene, cands) in &scenes {
            total.merge(verify::check_candidates(ev, scene, cands).unwrap());
            for task in verify::tasks_of(scene) {
                let reference = gain::utilities(scene, cands, task);
                total.merge(verify::check_utilities(ev, scene, cands, task, None).unwrap());
                total.merge(verify::check_best(ev, scene, cands, task, &reference).unwrap());
            }
        }
        assert!(total.passed(), "{} with min_range: {}", ev.describe(), total.summary());
        // The comparison sees the minimum range: the path's utilities without one fail.
        let mut failing = 0;
        for (scene, cands) in &scenes {
            let mut without = scene.clone();
            without.sensor.min_range = 0.0;
            let got = ev.utilities(&without, cands, Task::Metric).unwrap();
            let reference = gain::utilities(scene, cands, Task::Metric);
            let none = vec![false; got.len()];
            failing += !verify::compare("U", &reference, &got, &none, false).passed() as usize;
        }
        assert!(failing >= 14, "{}: only {failing} of 16 scenes tell min_range 0 from 0.4 of the range", ev.describe());
    }
}
