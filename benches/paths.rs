//! Criterion benchmarks of the three paths on the standard workload (seeded).
//!
//! `cargo bench --bench paths`. GPU work is timed to completion: every evaluator call uploads its
//! inputs, dispatches and reads its result back before returning, so `iter` measures end to end.
//! The `gpu_phases` groups time the parts of a GPU call apart (host packing, upload, kernels,
//! readback) with the context's phase timing, which waits for the device between them. When no
//! GPU adapter is found the GPU benchmarks say so and are skipped.

use criterion::{BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use permap::testkit::Phases;
use permap::testkit::workloads::{STANDARD_SEED, factors_per_pair, standard_candidates, standard_scene};
use permap::{BackendChoice, Evaluator, Task};
use permap::{Grid, TargetSelection};
use std::time::Duration;

fn evaluators() -> Vec<(&'static str, Evaluator)> {
    let mut out = vec![("cpu", Evaluator::new(BackendChoice::Cpu).expect("the CPU path always exists"))];
    match Evaluator::new(BackendChoice::Gpu) {
        Ok(gpu) => {
            eprintln!("GPU path: {}", gpu.describe());
            out.push(("gpu", gpu));
        }
        Err(e) => eprintln!("GPU path SKIPPED: {e}"),
    }
    out
}

fn candidates(c: &mut Criterion) {
    let scene = standard_scene(2, STANDARD_SEED);
    let mut evs = evaluators();
    for &n in &[1_000usize, 100_000, 1_000_000] {
        let cands = standard_candidates(&scene, n, STANDARD_SEED);
        let evals = (n * scene.targets.len() * factors_per_pair(&scene)) as u64;
        let mut group = c.benchmark_group(format!("psi_candidates/{n}"));
        group.throughput(Throughput::Elements(evals));
        group.sample_size(10);
        if n <= 100_000 {
            group.bench_function("reference", |b| b.iter(|| permap::model::factors::log_psi_candidates(&scene, &cands)));
        }
        for (name, ev) in evs.iter_mut() {
            group.bench_function(BenchmarkId::new(*name, n), |b| b.iter(|| ev.log_psi_candidates(&scene, &cands).unwrap()));
            // Into one vector kept across the calls (what `permap bench` times): no new pages.
            let mut out = Vec::new();
            group.bench_function(BenchmarkId::new(format!("{name}_into"), n), |b| {
                b.iter(|| ev.log_psi_candidates_into(&scene, &cands, &mut out).unwrap())
            });
        }
        group.finish();

        let mut group = c.benchmark_group(format!("utility_argmax/{n}"));
        group.throughput(Throughput::Elements(evals));
        group.sample_size(10);
        if n <= 100_000 {
            group.bench_function("reference", |b| {
                b.iter(|| permap::model::gain::best(&permap::model::gain::utilities(&scene, &cands, Task::Metric)))
            });
        }
        for (name, ev) in evs.iter_mut() {
            group.bench_function(BenchmarkId::new(*name, n), |b| b.iter(|| ev.best(&scene, &cands, Task::Metric).unwrap()));
        }
        group.finish();
    }
}

fn grids(c: &mut Criterion) {
    let mut evs = evaluators();
    for (dims, side) in [(2usize, 512usize), (2, 2048), (3, 128), (3, 256)] {
        let scene = standard_scene(dims, STANDARD_SEED);
        let grid = Grid::new(dims, scene.bounds, side, side, side).unwrap();
        let cells = grid.cell_count();
        let mut group = c.benchmark_group(format!("grid{dims}d/{side}"));
        group.throughput(Throughput::Elements((cells * factors_per_pair(&scene)) as u64));
        group.sample_size(10);
        if cells <= 512 * 512 {
            group.bench_function("reference", |b| {
                b.iter(|| permap::model::factors::log_psi_grid(&scene, &grid, TargetSelection::Target(0)))
            });
        }
        for (name, ev) in evs.iter_mut() {
            group.bench_function(BenchmarkId::new(*name, cells), |b| {
                b.iter(|| ev.log_psi_grid(&scene, &grid, TargetSelection::Target(0)).unwrap())
            });
        }
        group.finish();
    }
}

/// Times one phase of `call` on the GPU evaluator: each iteration runs the whole call with phase
/// timing on and counts only that phase. The measured time is only a part of each call, so the
/// group samples flat, one call per iteration, with the shortest warm-up and measurement times
/// (criterion then takes its minimum, ten calls per phase, and says it could not fit the time).
fn phase_bench(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    ev: &mut Evaluator,
    packs: bool,
    call: &dyn Fn(&mut Evaluator),
) {
    type Phase = (&'static str, fn(&Phases) -> f64);
    let phases: [Phase; 4] =
        [("pack", |p| p.pack), ("upload", |p| p.upload), ("kernels", |p| p.kernels), ("readback", |p| p.readback)];
    // A grid packs nothing on the host.
    for (name, get) in phases.into_iter().skip(if packs { 0 } else { 1 }) {
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = 0.0;
                for _ in 0..iters {
                    ev.gpu_mut().expect("a GPU evaluator").set_phase_timing(true);
                    call(ev);
                    total += get(&ev.gpu().expect("a GPU evaluator").phases());
                }
                ev.gpu_mut().expect("a GPU evaluator").set_phase_timing(false);
                Duration::from_secs_f64(total)
            })
        });
    }
}

/// A group for [`phase_bench`].
fn phase_group<'a>(c: &'a mut Criterion, name: &str) -> criterion::BenchmarkGroup<'a, criterion::measurement::WallTime> {
    let mut group = c.benchmark_group(name);
    group.sample_size(10).sampling_mode(SamplingMode::Flat);
    group.warm_up_time(Duration::from_millis(1)).measurement_time(Duration::from_millis(1));
    group
}

fn gpu_phases(c: &mut Criterion) {
    let Some((_, mut gpu)) = evaluators().into_iter().find(|(name, _)| *name == "gpu") else {
        return;
    };
    let scene = standard_scene(2, STANDARD_SEED);
    let cands = standard_candidates(&scene, 1_000_000, STANDARD_SEED);
    let mut group = phase_group(c, "gpu_phases/utility_argmax/1000000");
    phase_bench(&mut group, &mut gpu, true, &|ev| {
        ev.best(&scene, &cands, Task::Metric).unwrap();
    });
    group.finish();
    let mut group = phase_group(c, "gpu_phases/psi_candidates/1000000");
    phase_bench(&mut group, &mut gpu, true, &|ev| {
        ev.log_psi_candidates(&scene, &cands).unwrap();
    });
    group.finish();
    let scene3 = standard_scene(3, STANDARD_SEED);
    let grid = Grid::new(3, scene3.bounds, 256, 256, 256).unwrap();
    let mut group = phase_group(c, "gpu_phases/grid3d/256");
    phase_bench(&mut group, &mut gpu, false, &|ev| {
        ev.log_psi_grid(&scene3, &grid, TargetSelection::Target(0)).unwrap();
    });
    group.finish();
}

criterion_group!(benches, candidates, grids, gpu_phases);
criterion_main!(benches);
