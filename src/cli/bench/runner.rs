//! The runner behind `permap bench`: the standard workload on every path, timed.
//!
//! The workload (seeded): a 10 m × 10 m (× 3 m in 3D) room with 10 targets, 10 occluders,
//! 2 lights (one point, one directional) and 50 previous poses, every factor family on. Each path
//! (an [`Evaluator`] of the `f64` reference, the fast CPU path or the GPU) is timed end to end on the
//! same inputs: for the GPU that includes the upload of the candidates and the readback of the
//! result. Every path writes ln Ψ (of candidate sets and of grids) into one output vector kept
//! across the timed calls, as a planning loop would.

use serde::Serialize;

use super::measure::{BenchConfig, OnRefusal, Push, Row, Workload, median_phases, median_seconds, pair_rows};
use permap::testkit::Phases;
use permap::testkit::workloads::{
    MAPS_SEED, STANDARD_SEED, factors_per_pair, maps_candidates, maps_scene, standard_candidates, standard_scene, visibility_work,
};
use permap::{BackendChoice, Evaluator, Grid, Result, Scene, TargetSelection, Task};

/// The whole report, as written by `permap bench --json`.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub machine: String,
    pub adapter: String,
    pub date: String,
    pub rows: Vec<Row>,
}

/// A short description of this machine: CPU model and core count.
pub fn machine_description() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{model}, {cores} cores")
}

/// Runs the benchmark; `log` receives each row as it is measured. A path whose evaluator cannot
/// be opened (no GPU adapter) is skipped with a message to `log`.
pub fn run(config: &BenchConfig, mut log: impl FnMut(&str)) -> Result<Report> {
    let scene2 = standard_scene(2, STANDARD_SEED);
    let scene3 = standard_scene(3, STANDARD_SEED);
    let mut evaluators = Vec::new();
    for &path in &config.paths {
        match Evaluator::new(path) {
            Ok(ev) => evaluators.push((path, ev)),
            Err(e) => log(&format!("{path} path skipped: {e}")),
        }
    }
    let adapter = evaluators.iter().find(|(_, ev)| ev.uses_gpu()).map_or_else(|| "none".to_string(), |(_, ev)| ev.describe());
    let mut rows = Vec::new();
    let repeats = config.repeats;
    let per_pair = factors_per_pair(&scene2);
    let n_targets = scene2.targets.len();

    let push = |rows: &mut Vec<Row>,
                log: &mut dyn FnMut(&str),
                path: BackendChoice,
                workload,
                size: usize,
                seconds: f64,
                evals: f64,
                phases: Option<Phases>| {
        let row = Row {
            path,
            workload,
            size,
            seconds,
            factor_evals_per_s: evals / seconds,
            items_per_s: size as f64 / seconds,
            repeats,
            rays_per_s: None,
            cell_steps_per_s: None,
            phases,
        };
        log(&format!(
            "{:<9} {:<12} {:>10} {:>10.3} ms {:>12.3e} items/s {:>12.3e} factor evals/s",
            path.name(),
            workload.name(),
            size,
            seconds * 1e3,
            row.items_per_s,
            row.factor_evals_per_s
        ));
        if let Some(p) = phases {
            log(&format!(
                "          phases: pack {:.3} ms, upload {:.3} ms, kernels {:.3} ms, readback {:.3} ms",
                p.pack * 1e3,
                p.upload * 1e3,
                p.kernels * 1e3,
                p.readback * 1e3
            ));
        }
        rows.push(row);
    };
    // The reference is slow: it runs only up to `reference_limit` pairs or cells.
    let too_big = |path: BackendChoice, items: usize| path == BackendChoice::Reference && items > config.reference_limit;

    let want_psi = config.workloads.contains(&Workload::Psi);
    let want_utility = config.workloads.contains(&Workload::Utility);
    let want_utilities = config.workloads.contains(&Workload::Utilities);
    for &n in &config.candidate_sizes {
        let cands = standard_candidates(&scene2, n, STANDARD_SEED);
        let evals = (n * n_targets * per_pair) as f64;
        for (path, ev) in evaluators.iter_mut() {
            let path = *path;
            if too_big(path, n * n_targets) {
                continue;
            }
            if want_psi {
                // Into one output vector kept across the calls, as a planning loop would: a fresh
                // result a call would add its page faults to what is timed
                // (BENCHMARKS.md#reused-output-vectors-_into-calls).
                let mut out = Vec::new();
                let mut psi = |ev: &mut Evaluator| {
                    ev.log_psi_candidates_into(&scene2, &cands, &mut out)?;
                    std::hint::black_box(&out);
                    Ok(())
                };
                let s = median_seconds(repeats, || psi(ev))?;
                let phases = median_phases(ev, repeats, &mut psi)?;
                push(&mut rows, &mut log, path, Workload::Psi, n, s, evals, phases);
            }
            if want_utility {
                let utility = |ev: &mut Evaluator| {
                    std::hint::black_box(ev.best(&scene2, &cands, Task::Metric)?);
                    Ok(())
                };
                let s = median_seconds(repeats, || utility(ev))?;
                let phases = median_phases(ev, repeats, utility)?;
                push(&mut rows, &mut log, path, Workload::Utility, n, s, evals, phases);
            }
            if want_utilities {
                let utilities = |ev: &mut Evaluator| {
                    std::hint::black_box(ev.utilities(&scene2, &cands, Task::Metric)?);
                    Ok(())
                };
                let s = median_seconds(repeats, || utilities(ev))?;
                let phases = median_phases(ev, repeats, utilities)?;
                push(&mut rows, &mut log, path, Workload::Utilities, n, s, evals, phases);
            }
        }
    }

    if config.workloads.contains(&Workload::MapsPsi) || config.workloads.contains(&Workload::MapsUtility) {
        maps_rows(config, &mut evaluators, &mut rows, &mut log, &push)?;
    }
    if [Workload::Maps3dRead, Workload::Maps3dPsi, Workload::Maps3dUtility].iter().any(|w| config.workloads.contains(w)) {
        super::maps3d::maps3d_rows(config, &mut evaluators, &mut rows, &mut log, &push)?;
    }
    // Each tree with the flat request of as many views beside it (its own row for each).
    let trees = [
        (Workload::Tree, Workload::TreeFlat, permap::planner::tree::DeeperViews::Geodesic),
        (Workload::TreeStraight, Workload::TreeStraightFlat, permap::planner::tree::DeeperViews::Straight),
    ];
    for (tree, flat, deeper) in trees {
        if !config.workloads.contains(&tree) && !config.workloads.contains(&flat) {
            continue;
        }
        let scene = std::path::Path::new(super::tree::TREE_SCENE);
        for (path, ev) in evaluators.iter_mut() {
            let t = super::tree::time_tree(scene, config.repeats, ev, deeper)?;
            push(&mut rows, &mut log, *path, tree, t.views, t.tree_seconds, t.views as f64 * t.targets as f64, None);
            let flat_evals = t.flat_views as f64 * t.targets as f64;
            push(&mut rows, &mut log, *path, flat, t.flat_views, t.flat_seconds, flat_evals, None);
            log(&t.describe(path.name()));
        }
    }

    let grids: Vec<(Workload, &Scene, Grid)> = config
        .grid2d_sides
        .iter()
        .map(|&s| (Workload::Grid2d, &scene2, Grid::new(2, scene2.bounds, s, s, 1)))
        .chain(config.grid3d_sides.iter().map(|&s| (Workload::Grid3d, &scene3, Grid::new(3, scene3.bounds, s, s, s))))
        .filter(|(w, _, _)| config.workloads.contains(w))
        .map(|(w, sc, g)| g.map(|g| (w, sc, g)))
        .collect::<Result<_>>()?;
    for (workload, scene, grid) in grids {
        let cells = grid.cell_count();
        let evals = (cells * factors_per_pair(scene)) as f64;
        let sel = TargetSelection::Target(0);
        for (path, ev) in evaluators.iter_mut() {
            let path = *path;
            if too_big(path, cells) {
                continue;
            }
            // Into one vector kept across the calls, as for ln Ψ of candidate sets.
            let mut values = Vec::new();
            let mut grid_psi = |ev: &mut Evaluator| {
                ev.log_psi_grid_into(scene, &grid, sel, &mut values)?;
                std::hint::black_box(&values);
                Ok(())
            };
            let seconds = median_seconds(repeats, || grid_psi(ev))?;
            let phases = median_phases(ev, repeats, &mut grid_psi)?;
            push(&mut rows, &mut log, path, workload, cells, seconds, evals, phases);
        }
    }

    Ok(Report { machine: machine_description(), adapter, date: today(), rows })
}

/// The maps workload on every path: ln Ψ and the utility with the visibility factor, with the rays
/// and cell steps each call takes.
fn maps_rows(
    config: &BenchConfig,
    evaluators: &mut [(BackendChoice, Evaluator)],
    rows: &mut Vec<Row>,
    log: &mut dyn FnMut(&str),
    push: &Push<'_>,
) -> Result<()> {
    let scene = maps_scene(MAPS_SEED);
    for &n in &config.candidate_sizes {
        let cands = maps_candidates(&scene, n, MAPS_SEED);
        let sample: Vec<_> = cands.iter().step_by(100).copied().collect();
        let (rays, steps) = visibility_work(&scene, &sample);
        let scale = n as f64 / sample.len().max(1) as f64;
        let (rays, steps) = (rays as f64 * scale, steps as f64 * scale);
        log(&format!(
            "maps workload, {n} candidates: about {rays:.3e} rays and {steps:.3e} cell steps of a plain traversal per ln Ψ call (counted on every 100th candidate; the fast paths jump over runs of free cells)"
        ));
        let on_row = |rows: &mut Vec<Row>, log: &mut dyn FnMut(&str), workload: Workload, s: f64| {
            if workload == Workload::MapsPsi {
                let row = rows.last_mut().expect("just pushed");
                row.rays_per_s = Some(rays / s);
                row.cell_steps_per_s = Some(steps / s);
                log(&format!("          {:.3e} rays/s, {:.3e} cell steps/s", rays / s, steps / s));
            }
        };
        let workloads = (Workload::MapsPsi, Workload::MapsUtility);
        pair_rows(config, evaluators, &scene, &cands, workloads, OnRefusal::Fail, rows, log, push, on_row)?;
    }
    Ok(())
}

/// Ratios between paths measured in the same run: for each (workload, size), `reference / cpu`,
/// `cpu / gpu` and `reference / gpu` where both are present.
pub fn ratios(report: &Report) -> Vec<(Workload, usize, &'static str, f64)> {
    let mut out = Vec::new();
    let find = |p: BackendChoice, w: Workload, n: usize| {
        report.rows.iter().find(|r| r.path == p && r.workload == w && r.size == n).map(|r| r.seconds)
    };
    let mut keys: Vec<(Workload, usize)> = Vec::new();
    for r in &report.rows {
        if !keys.contains(&(r.workload, r.size)) {
            keys.push((r.workload, r.size));
        }
    }
    for (w, n) in keys {
        for (a, b, name) in [
            (BackendChoice::Reference, BackendChoice::Cpu, "reference/cpu"),
            (BackendChoice::Cpu, BackendChoice::Gpu, "cpu/gpu"),
            (BackendChoice::Reference, BackendChoice::Gpu, "reference/gpu"),
        ] {
            if let (Some(x), Some(y)) = (find(a, w, n), find(b, w, n)) {
                out.push((w, n, name, x / y));
            }
        }
    }
    out
}

/// Today's date (UTC) as `YYYY-MM-DD`.
fn today() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()[..10].to_string()
}
