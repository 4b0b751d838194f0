//! The evaluator: one entry point that runs the perceptual map and the utility on the GPU or on
//! the fast CPU path, chosen by [`BackendChoice`].

use std::str::FromStr;

use crate::error::{PermapError, Result};
use crate::fast;
use crate::gpu::{GpuContext, GpuOptions};
use crate::grid::{Grid, TargetSelection};
use crate::packed::PackedScene;
use crate::scene::{Scene, Viewpoint};

/// Which evaluator to use: `auto` takes a GPU adapter when there is one and the fast CPU path
/// otherwise; `gpu` requires an adapter; `cpu` is the fast CPU path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BackendChoice {
    #[default]
    Auto,
    Gpu,
    Cpu,
}

impl FromStr for BackendChoice {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(BackendChoice::Auto),
            "gpu" => Ok(BackendChoice::Gpu),
            "cpu" => Ok(BackendChoice::Cpu),
            other => Err(PermapError::InvalidRequest(format!("unknown backend {other:?}; expected auto, gpu or cpu"))),
        }
    }
}

/// The planning task: the metric (EKF) information gain or the semantic (categorical) one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Task {
    #[default]
    Metric,
    Semantic,
}

impl FromStr for Task {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "metric" => Ok(Task::Metric),
            "semantic" => Ok(Task::Semantic),
            other => Err(PermapError::InvalidRequest(format!("unknown task {other:?}; expected metric or semantic"))),
        }
    }
}

/// The chosen candidate: its index in the candidate list and its utility.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Best {
    pub index: usize,
    pub utility: f64,
}

/// Under [`BackendChoice::Auto`] with a real GPU, candidate sets smaller than this go to the fast
/// CPU path for [`Evaluator::utilities`] and [`Evaluator::best`].
///
/// Measured on the 2-core development machine (Xeon @ 2.6 GHz, AVX-512, 2026-12-14) with
/// `permap bench --workloads utility --sizes 100,1000,10000,100000,1000000 --paths cpu,gpu
/// --repeats 9` (`best`, metric task, the standard workload; medians, both paths in one run):
/// fast CPU vs lavapipe 0.012 vs 0.30 ms (100 candidates), 0.068 vs 0.59 ms (10³), 0.46 vs 3.2 ms
/// (10⁴), 4.8 vs 10.9 ms (10⁵), 48 vs 84 ms (10⁶). Lavapipe runs on the same two cores and never
/// overtakes the fast path on the utility, so a software adapter ([`GpuContext::is_software`])
/// sends every candidate set to the CPU under `auto`. For a real GPU the crossover is where the
/// fast path's ≈ 50–95 ns per candidate (2 cores, AVX-512 to AVX2) matches one submission and
/// readback (≈ 0.2–0.4 ms): about 4 000 candidates (an estimate; no real GPU was available to
/// measure it).
pub const AUTO_GPU_MIN_CANDIDATES: usize = 4096;

/// Runs the perceptual map and the utility on the GPU or on the fast CPU path.
pub struct Evaluator {
    choice: BackendChoice,
    gpu: Option<GpuContext>,
}

impl Evaluator {
    /// An evaluator for `choice`; [`BackendChoice::Gpu`] without an adapter is
    /// [`PermapError::NoAdapter`].
    pub fn new(choice: BackendChoice) -> Result<Evaluator> {
        Evaluator::with_options(choice, GpuOptions::from_env())
    }

    /// An evaluator with explicit GPU options (adapter choice, binding-size limit).
    pub fn with_options(choice: BackendChoice, options: GpuOptions) -> Result<Evaluator> {
        let gpu = match choice {
            BackendChoice::Cpu => None,
            BackendChoice::Gpu => Some(GpuContext::new(options)?),
            BackendChoice::Auto => GpuContext::new(options).ok(),
        };
        Ok(Evaluator { choice, gpu })
    }

    /// Which path runs, e.g. `gpu: llvmpipe (Vulkan, Cpu)` or `cpu: fast path (avx2), 2 threads`.
    pub fn describe(&self) -> String {
        match &self.gpu {
            Some(g) => {
                let mut s = format!("gpu: {}", g.describe());
                if self.choice == BackendChoice::Auto {
                    if g.is_software() {
                        s.push_str("; utilities on the fast CPU path (auto: faster than a software adapter)");
                    } else {
                        s.push_str(&format!(
                            "; utilities of fewer than {AUTO_GPU_MIN_CANDIDATES} candidates on the fast CPU path (auto)"
                        ));
                    }
                }
                s
            }
            None => format!("cpu: fast path ({}), {} threads", crate::fast::isa().name(), rayon::current_num_threads()),
        }
    }

    /// Whether a GPU context is in use.
    pub fn uses_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// The GPU context, if any (for tests and benchmarks).
    pub fn gpu(&self) -> Option<&GpuContext> {
        self.gpu.as_ref()
    }

    /// The GPU context, mutably (e.g. to switch its phase timing on), if this evaluator has one.
    pub fn gpu_mut(&mut self) -> Option<&mut GpuContext> {
        self.gpu.as_mut()
    }

    /// `ln Ψ` at every cell of `grid` (x fastest), for one target or reduced over targets.
    pub fn log_psi_grid(&mut self, scene: &Scene, grid: &Grid, sel: TargetSelection) -> Result<Vec<f32>> {
        // (Zeroed lazily by the system: the CPU path overwrites it in place, the GPU path refills it.)
        let mut values = crate::bigvec::zeroed_f32(grid.cell_count());
        self.log_psi_grid_into(scene, grid, sel, &mut values)?;
        Ok(values)
    }

    /// [`Evaluator::log_psi_grid`] into `values`, which then holds just those values (empty after
    /// an error) and keeps its memory: a loop that passes the same vector touches no new pages
    /// (67 MB for 256³ cells).
    pub fn log_psi_grid_into(&mut self, scene: &Scene, grid: &Grid, sel: TargetSelection, values: &mut Vec<f32>) -> Result<()> {
        let run = PackedScene::new(scene).and_then(|packed| {
            packed.check_selection(sel)?;
            match &mut self.gpu {
                Some(g) => on_gpu(g, |g| g.log_psi_grid_into(&packed, grid, sel, values)),
                None => {
                    fast::psi_grid_into(&packed, grid, sel, values);
                    Ok(())
                }
            }
        });
        if run.is_err() {
            values.clear();
        }
        run
    }

    /// `ln Ψ_k(q)` for every (candidate, target) pair, candidate-major (`[c * n_targets + k]`).
    pub fn log_psi_candidates(&mut self, scene: &Scene, cands: &[Viewpoint]) -> Result<Vec<f32>> {
        let mut out = crate::bigvec::zeroed_f32(cands.len() * scene.targets.len());
        self.log_psi_candidates_into(scene, cands, &mut out)?;
        Ok(out)
    }

    /// [`Evaluator::log_psi_candidates`] into `out`, which then holds just those values (empty
    /// after an error). A loop that passes the same vector each time reuses its memory: for 10⁶
    /// candidates and 10 targets that spares touching 40 MB of new pages a call (BENCHMARKS.md).
    pub fn log_psi_candidates_into(&mut self, scene: &Scene, cands: &[Viewpoint], out: &mut Vec<f32>) -> Result<()> {
        let run = check_planar(scene, cands).and_then(|()| PackedScene::new(scene)).and_then(|packed| match &mut self.gpu {
            Some(g) => on_gpu(g, |g| g.log_psi_candidates_into(&packed, cands, out)),
            None => {
                fast::psi_candidates_into(&packed, cands, out);
                Ok(())
            }
        });
        if run.is_err() {
            out.clear();
        }
        run
    }

    /// The utility `U(q)` of every candidate (MODEL.md: the sum of the gains of the visible targets).
    pub fn utilities(&mut self, scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<Vec<f32>> {
        check_planar(scene, cands)?;
        let packed = PackedScene::new(scene)?;
        packed.check_task(task)?;
        match self.gpu_for(cands.len()) {
            Some(g) => on_gpu(g, |g| g.utilities(&packed, cands, task)),
            None => Ok(fast::utility(&packed, cands, task)),
        }
    }

    /// The candidate with the largest utility (ties: the lowest index). Only the best comes back
    /// from the GPU.
    pub fn best(&mut self, scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<Best> {
        check_planar(scene, cands)?;
        let packed = PackedScene::new(scene)?;
        packed.check_task(task)?;
        if cands.is_empty() {
            return Err(PermapError::InvalidRequest("no candidates to choose from".into()));
        }
        match self.gpu_for(cands.len()) {
            Some(g) => on_gpu(g, |g| g.best(&packed, cands, task)),
            None => fast::best(&packed, cands, task).ok_or_else(|| PermapError::Numerical("every utility is NaN".into())),
        }
    }

    /// The GPU context to use for `n` candidates: under `auto`, small sets stay on the CPU.
    fn gpu_for(&mut self, n: usize) -> Option<&mut GpuContext> {
        let gpu = self.gpu.as_mut()?;
        if self.choice == BackendChoice::Auto && (gpu.is_software() || n < AUTO_GPU_MIN_CANDIDATES) {
            return None;
        }
        Some(gpu)
    }
}

/// A 2D scene's viewpoints are `x, y, heading` (SCENE.md): one with a z other than 0 is refused,
/// naming it (the fast and GPU paths evaluate 2D scenes in the plane, the reference in space, so
/// they would disagree on it).
fn check_planar(scene: &Scene, cands: &[Viewpoint]) -> Result<()> {
    use rayon::prelude::*;
    if scene.dims != 2 {
        return Ok(());
    }
    // Parts of 16 384 candidates scanned by a plain loop (a per-candidate parallel search cost
    // 10-15 ms for 10⁶; this, a few).
    const PART: usize = 1 << 14;
    let off_plane = |c: &Viewpoint| c.position.z != 0.0;
    match cands.par_chunks(PART).position_first(|part| part.iter().any(off_plane)) {
        None => Ok(()),
        Some(p) => {
            let i = p * PART + cands[p * PART..].iter().position(off_plane).expect("the part holds one");
            Err(PermapError::InvalidRequest(format!(
                "candidate {i} has z = {} in a 2D scene (2D viewpoints are x, y and a heading; z must be 0)",
                cands[i].position.z
            )))
        }
    }
}

/// Runs `f` with wgpu's validation and out-of-memory errors captured, so that a failure on the
/// device comes back as [`PermapError::Gpu`] instead of wgpu's default handler, which panics.
fn on_gpu<T>(g: &mut GpuContext, f: impl FnOnce(&mut GpuContext) -> Result<T>) -> Result<T> {
    let validation = g.device().push_error_scope(wgpu::ErrorFilter::Validation);
    let memory = g.device().push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let out = f(g);
    // Scopes pop in reverse order of their creation.
    let memory = pollster::block_on(memory.pop());
    let validation = pollster::block_on(validation.pop());
    match memory.or(validation) {
        Some(e) => Err(PermapError::Gpu(format!("{} ({e})", g.describe()))),
        None => out,
    }
}
