//! What `permap bench` measures and how: the workloads, a row of the report, the configuration,
//! the median timers and the timed rows of a candidate set on every path, shared by the runner
//! and the 3D maps workload.

use std::time::Instant;

use serde::Serialize;

use permap::testkit::Phases;
use permap::{BackendChoice, Evaluator, PermapError, Result, Scene, Task, Viewpoint};

/// A benchmark workload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Workload {
    /// `ln Ψ` for every (candidate, target) pair, left in memory.
    Psi,
    /// The full metric utility of every candidate and the argmax (only the best comes back).
    Utility,
    /// The metric utility of every candidate, every value back in host memory (what Python's
    /// `ev.utility` returns); not in the default set.
    Utilities,
    /// `ln Ψ` of one target on a 2D grid of `size` cells.
    Grid2d,
    /// `ln Ψ` of one target on a 3D grid of `size` cells.
    Grid3d,
    /// The maps workload: `ln Ψ` with the visibility factor for every (candidate, target) pair.
    MapsPsi,
    /// The maps workload: the metric utility with the visibility factor and the argmax.
    MapsUtility,
    /// The 3D maps workload (`maps3d`): reading its OctoMap `.bt` file (`size` its bytes).
    Maps3dRead,
    /// The 3D maps workload: `ln Ψ` with the visibility factor over an octree.
    Maps3dPsi,
    /// The 3D maps workload: the metric utility with the visibility factor and the argmax.
    Maps3dUtility,
    /// A horizon-3 MCTS plan on the office example (size: the views it evaluated); not in the
    /// default set.
    Tree,
    /// The flat utility and argmax of as many views around the same pose, in one request (runs
    /// with `tree`).
    TreeFlat,
    /// The same plan with the views below the root drawn by straight moves (`permap plan
    /// --deeper-views straight`); not in the default set.
    TreeStraight,
    /// The flat utility and argmax of as many views as `tree-straight` evaluated (runs with it).
    TreeStraightFlat,
}

impl Workload {
    /// The name the command line and the JSON use (`maps-psi`).
    pub fn name(self) -> String {
        clap::ValueEnum::to_possible_value(&self).map_or_else(String::new, |v| v.get_name().to_string())
    }
}

/// One measurement: the median of `repeats` timed runs after a warm-up.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The backend of the evaluator (`reference`, `cpu` or `gpu`).
    pub path: BackendChoice,
    pub workload: Workload,
    pub size: usize,
    pub seconds: f64,
    pub factor_evals_per_s: f64,
    pub items_per_s: f64,
    pub repeats: usize,
    /// Maps rows: rays cast and grid cells a plain traversal visits, per second (counted on every
    /// 100th candidate with the reference traversal and scaled).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cell_steps_per_s: Option<f64>,
    /// GPU rows: the median of each phase over `repeats` further calls with phase timing on
    /// (those calls wait for the device between phases, so the phases may sum to more than
    /// `seconds`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phases: Option<Phases>,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    pub candidate_sizes: Vec<usize>,
    pub grid2d_sides: Vec<usize>,
    pub grid3d_sides: Vec<usize>,
    pub paths: Vec<BackendChoice>,
    pub workloads: Vec<Workload>,
    pub repeats: usize,
    /// The reference is slow: it runs only up to this many (candidate, target) pairs or cells.
    pub reference_limit: usize,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            candidate_sizes: vec![1_000, 10_000, 100_000, 1_000_000],
            grid2d_sides: vec![512, 2048],
            grid3d_sides: vec![128, 256],
            paths: vec![BackendChoice::Reference, BackendChoice::Cpu, BackendChoice::Gpu],
            workloads: vec![
                Workload::Psi,
                Workload::Utility,
                Workload::Grid2d,
                Workload::Grid3d,
                Workload::MapsPsi,
                Workload::MapsUtility,
                Workload::Maps3dRead,
                Workload::Maps3dPsi,
                Workload::Maps3dUtility,
            ],
            repeats: 5,
            reference_limit: 1_000_000,
        }
    }
}

/// The median of `repeats` runs of `f` after one warm-up run.
pub fn median_seconds(repeats: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    Ok(times[times.len() / 2])
}

/// The median of each phase over `repeats` calls of `f` with the GPU's phase timing on; `None`
/// for an evaluator without a GPU.
pub fn median_phases(
    ev: &mut Evaluator,
    repeats: usize,
    mut f: impl FnMut(&mut Evaluator) -> Result<()>,
) -> Result<Option<Phases>> {
    if ev.gpu().is_none() {
        return Ok(None);
    }
    let mut runs = Vec::with_capacity(repeats.max(1));
    for _ in 0..repeats.max(1) {
        ev.gpu_mut().expect("checked above").set_phase_timing(true);
        let result = f(ev);
        runs.push(ev.gpu().expect("checked above").phases());
        ev.gpu_mut().expect("checked above").set_phase_timing(false);
        result?;
    }
    let median = |get: fn(&Phases) -> f64| {
        let mut v: Vec<f64> = runs.iter().map(get).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    Ok(Some(Phases {
        pack: median(|p| p.pack),
        upload: median(|p| p.upload),
        kernels: median(|p| p.kernels),
        readback: median(|p| p.readback),
    }))
}

/// What [`pair_rows`] does where a path cannot take a request (`DoesNotFit`, a GPU error: a
/// software adapter's loop limit, a map larger than the device's buffers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnRefusal {
    /// The benchmark fails with the error.
    Fail,
    /// The row is left out and its reason logged, as an absent adapter is.
    Skip,
}

/// The rows of the two workloads `(psi, utility)`: ln Ψ of every (candidate, target) pair, then the
/// metric utility and its argmax, for `cands` in `scene` on every path of `evaluators` (the reference only up to
/// `config.reference_limit` pairs) among `config.workloads`: the median time and, on a GPU, the
/// median phases; `on_row` runs after each row is pushed, with its workload and seconds.
#[allow(clippy::too_many_arguments)]
pub fn pair_rows(
    config: &BenchConfig,
    evaluators: &mut [(BackendChoice, Evaluator)],
    scene: &Scene,
    cands: &[Viewpoint],
    (psi, utility): (Workload, Workload),
    on_refusal: OnRefusal,
    rows: &mut Vec<Row>,
    log: &mut dyn FnMut(&str),
    push: &Push<'_>,
    mut on_row: impl FnMut(&mut Vec<Row>, &mut dyn FnMut(&str), Workload, f64),
) -> Result<()> {
    let (n, nt) = (cands.len(), scene.targets.len());
    for (path, ev) in evaluators.iter_mut() {
        let path = *path;
        if path == BackendChoice::Reference && n * nt > config.reference_limit {
            continue;
        }
        for (workload, is_psi) in [(psi, true), (utility, false)] {
            if !config.workloads.contains(&workload) {
                continue;
            }
            let mut out = Vec::new();
            let mut call = |ev: &mut Evaluator| {
                if is_psi {
                    ev.log_psi_candidates_into(scene, cands, &mut out)?;
                    std::hint::black_box(&out);
                } else {
                    std::hint::black_box(ev.best(scene, cands, Task::Metric)?);
                }
                Ok(())
            };
            let timed =
                median_seconds(config.repeats, || call(ev)).and_then(|s| Ok((s, median_phases(ev, config.repeats, &mut call)?)));
            match timed {
                Ok((s, phases)) => {
                    push(rows, log, path, workload, n, s, (n * nt) as f64, phases);
                    on_row(rows, log, workload, s);
                }
                Err(e @ (PermapError::DoesNotFit(_) | PermapError::Gpu(_))) if on_refusal == OnRefusal::Skip => {
                    log(&format!("{} {} {n}: skipped: {e}", path.name(), workload.name()));
                }
                Err(e) => return Err(e),
            }
        }
    }
    Ok(())
}

/// The row pusher of `permap bench`'s runner.
pub type Push<'a> = dyn Fn(&mut Vec<Row>, &mut dyn FnMut(&str), BackendChoice, Workload, usize, f64, f64, Option<Phases>) + 'a;
