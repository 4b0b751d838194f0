//! The evaluator: one entry point that runs the perceptual map and the utility on the GPU or on
//! the fast CPU path, chosen by [`BackendChoice`], over the `f32` scene both share.
//!
//! The shared parts come first: the `#[repr(C)]` [`layout`] the kernels read, the [`packing`] of a
//! scene into it, the candidate [`ordering`]s, the [`tiling`] and [`culling`] that skip factors
//! that cannot reach a region, and the grid kernel's [`blocks`]; then the paths: [`cpu`] (one
//! file per shader twin), [`gpu`], and the `f64` [`reference`].

pub mod bigvec;
pub mod block_packing;
pub mod blocks;
mod clearance;
pub mod cpu;
pub mod culling;
pub mod env;
pub mod gpu;
pub mod layout;
pub mod ordering;
pub mod packing;
pub mod reference;
pub mod scatter;
pub mod tiling;
pub mod visible_pairs;

use crate::error::{PermapError, Result};
use crate::scene::{Grid, Scene, Viewpoint};
use crate::vocab::{BackendChoice, Best, TargetSelection, Task};
use gpu::{AdapterSummary, GpuContext, GpuOptions};
use packing::PackedScene;

/// Under [`BackendChoice::Auto`] with a real GPU, candidate sets smaller than this go to the fast
/// CPU path for [`Evaluator::utilities`] and [`Evaluator::best`]; a software adapter sends every
/// candidate set there (BENCHMARKS.md#the-auto-policy-small-candidate-sets-and-software-adapters-on-the-cpu).
pub const AUTO_GPU_MIN_CANDIDATES: usize = 4096;

/// Host bytes a request takes per candidate for its packing and orderings (the 32-byte packed
/// candidate, its row, pitch and sort key, and the visibility pairs' point in cells), an upper
/// bound.
const PACKED_CANDIDATE_BYTES: usize = 72;

/// Runs the perceptual map and the utility on the GPU or on the fast CPU path.
pub struct Evaluator {
    choice: BackendChoice,
    gpu: Option<GpuContext>,
    /// Under `auto`: the GPU failures this evaluator recovered from on the fast CPU path.
    fallbacks: Vec<String>,
    /// The most memory one request may take (besides what the machine has available).
    memory_limit: Option<u64>,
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
            BackendChoice::Cpu | BackendChoice::Reference => None,
            BackendChoice::Gpu => Some(GpuContext::new(options)?),
            BackendChoice::Auto => GpuContext::new(options).ok(),
        };
        Ok(Evaluator { choice, gpu, fallbacks: Vec::new(), memory_limit: None })
    }

    /// Which path runs, e.g. `gpu: llvmpipe (Vulkan, Cpu)` or `cpu: fast path (avx2), 2 threads`,
    /// and, under `auto`, any GPU failure it recovered from on the fast CPU path.
    pub fn describe(&self) -> String {
        let mut s = self.describe_path();
        if let Some(last) = self.fallbacks.last() {
            s.push_str(&format!(
                "; {} request(s) retried on the fast CPU path after a GPU failure ({last})",
                self.fallbacks.len()
            ));
        }
        s
    }

    /// Limits the memory one request may take to `bytes` (`None`: what the machine has available).
    /// A larger request is refused with [`PermapError::OutOfMemory`] before anything is allocated.
    pub fn set_memory_limit(&mut self, bytes: Option<u64>) {
        self.memory_limit = bytes;
    }

    /// The limit of [`Evaluator::set_memory_limit`], if one is set.
    pub fn memory_limit(&self) -> Option<u64> {
        self.memory_limit
    }

    /// Refuses a request for `items` items of `bytes_per_item` each, named `what`, that would not
    /// fit in memory.
    fn check_memory(&self, items: usize, bytes_per_item: usize, what: &str) -> Result<()> {
        crate::memory::check(items as u128 * bytes_per_item as u128, self.memory_limit, what)
    }

    /// The GPU failures this evaluator recovered from on the fast CPU path (under `auto`; under
    /// `gpu` a failure is an error).
    pub fn fallbacks(&self) -> &[String] {
        &self.fallbacks
    }

    fn describe_path(&self) -> String {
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
            None if self.choice == BackendChoice::Reference => {
                format!("reference: f64 model, {} threads", rayon::current_num_threads())
            }
            None => format!("cpu: fast path ({}), {} threads", cpu::isa().name(), rayon::current_num_threads()),
        }
    }

    /// The GPU adapter in use, if any.
    pub fn adapter(&self) -> Option<&AdapterSummary> {
        self.gpu.as_ref().map(GpuContext::adapter)
    }

    /// The path this evaluator runs: `gpu` when it holds a GPU context (under `auto` small
    /// candidate sets still go to the fast CPU path), `cpu` or `reference` otherwise.
    pub fn backend(&self) -> BackendChoice {
        match (&self.gpu, self.choice) {
            (Some(_), _) => BackendChoice::Gpu,
            (None, BackendChoice::Reference) => BackendChoice::Reference,
            (None, _) => BackendChoice::Cpu,
        }
    }

    /// Whether a GPU context is in use.
    pub fn uses_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// The GPU context, if any (tests and benchmarks).
    #[cfg(any(test, feature = "testkit"))]
    pub fn gpu(&self) -> Option<&GpuContext> {
        self.gpu.as_ref()
    }

    /// The GPU context, mutably (e.g. to switch its phase timing on), if this evaluator has one.
    #[cfg(any(test, feature = "testkit"))]
    pub fn gpu_mut(&mut self) -> Option<&mut GpuContext> {
        self.gpu.as_mut()
    }

    /// `ln Ψ` at every cell of `grid` (x fastest), for one target or reduced over targets.
    pub fn log_psi_grid(&mut self, scene: &Scene, grid: &Grid, sel: TargetSelection) -> Result<Vec<f32>> {
        // (Zeroed lazily by the system: the CPU path overwrites it in place, the GPU path refills it.)
        let mut values = bigvec::zeroed_f32(grid.cell_count());
        self.log_psi_grid_into(scene, grid, sel, &mut values)?;
        Ok(values)
    }

    /// [`Evaluator::log_psi_grid`] into `values`, which then holds just those values (empty after
    /// an error) and keeps its memory: a loop that passes the same vector touches no new pages
    /// (67 MB for 256³ cells).
    pub fn log_psi_grid_into(&mut self, scene: &Scene, grid: &Grid, sel: TargetSelection, values: &mut Vec<f32>) -> Result<()> {
        let run = sel.check(scene.targets.len()).and_then(|()| {
            // One f32 a cell (the reference also holds one f64 a cell).
            self.check_memory(grid.cell_count(), 12, &format!("a grid of {} cells", grid.cell_count()))?;
            if self.choice == BackendChoice::Reference {
                reference::log_psi_grid_into(scene, grid, sel, values);
                return Ok(());
            }
            let packed = PackedScene::new(scene)?;
            let cpu_path = |values: &mut Vec<f32>| cpu::psi_grid_into(&packed, grid, sel, values);
            match &mut self.gpu {
                Some(g) => {
                    let run = on_gpu(g, |g| g.log_psi_grid_into(&packed, grid, sel, values));
                    self.recover(run, || {
                        cpu_path(values);
                        Ok(())
                    })
                }
                None => {
                    cpu_path(values);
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
        let mut out = bigvec::zeroed_f32(cands.len() * scene.targets.len());
        self.log_psi_candidates_into(scene, cands, &mut out)?;
        Ok(out)
    }

    /// [`Evaluator::log_psi_candidates`] into `out`, which then holds just those values (empty
    /// after an error). A loop that passes the same vector each time reuses its memory: for 10⁶
    /// candidates and 10 targets that spares touching 40 MB of new pages a call (BENCHMARKS.md#reused-output-vectors-_into-calls).
    pub fn log_psi_candidates_into(&mut self, scene: &Scene, cands: &[Viewpoint], out: &mut Vec<f32>) -> Result<()> {
        let run = check_planar(scene, cands).and_then(|()| {
            let pairs = cands.len().saturating_mul(scene.targets.len());
            // One f32 a pair (the reference also one f64), and each candidate packed (at most 48 bytes).
            self.check_memory(pairs, 12, &format!("ln Ψ of {pairs} (candidate, target) pairs"))?;
            self.check_memory(cands.len(), PACKED_CANDIDATE_BYTES, &format!("packing {} candidates", cands.len()))?;
            if self.choice == BackendChoice::Reference {
                reference::log_psi_candidates_into(scene, cands, out);
                return Ok(());
            }
            let packed = PackedScene::new(scene)?;
            let cpu_path = |out: &mut Vec<f32>| cpu::psi_candidates_into(&packed, cands, out);
            match &mut self.gpu {
                Some(g) => {
                    let run = on_gpu(g, |g| g.log_psi_candidates_into(&packed, cands, out));
                    self.recover(run, || {
                        cpu_path(out);
                        Ok(())
                    })
                }
                None => {
                    cpu_path(out);
                    Ok(())
                }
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
        scene.check_task(task)?;
        self.check_memory(cands.len(), 12 + PACKED_CANDIDATE_BYTES, &format!("the utilities of {} candidates", cands.len()))?;
        if self.choice == BackendChoice::Reference {
            return Ok(reference::utilities(scene, cands, task));
        }
        let packed = PackedScene::new(scene)?;
        match self.gpu_for(cands.len()) {
            Some(g) => {
                let run = on_gpu(g, |g| g.utilities(&packed, cands, task));
                self.recover(run, || Ok(cpu::utility(&packed, cands, task)))
            }
            None => Ok(cpu::utility(&packed, cands, task)),
        }
    }

    /// [`Evaluator::utilities`] of several requests, each `(scene, candidates)`, with the same
    /// values: on the fast CPU path the requests are packed and evaluated in one parallel loop
    /// (many small requests share the cores); on the reference and GPU paths one request after
    /// another.
    pub fn utilities_many(&mut self, requests: &[(&Scene, &[Viewpoint])], task: Task) -> Result<Vec<Vec<f32>>> {
        use rayon::prelude::*;
        let total: usize = requests.iter().map(|(_, c)| c.len()).sum();
        if self.choice == BackendChoice::Reference || self.gpu_for(total).is_some() {
            return requests.iter().map(|(scene, cands)| self.utilities(scene, cands, task)).collect();
        }
        for (scene, cands) in requests {
            check_planar(scene, cands)?;
            scene.check_task(task)?;
        }
        self.check_memory(total, 12 + PACKED_CANDIDATE_BYTES, &format!("the utilities of {total} candidates"))?;
        let packed: Vec<PackedScene> = requests.par_iter().map(|(scene, _)| PackedScene::new(scene)).collect::<Result<_>>()?;
        let batch: Vec<(&PackedScene, &[Viewpoint])> = packed.iter().zip(requests).map(|(p, (_, c))| (p, *c)).collect();
        Ok(cpu::utility_many(&batch, task))
    }

    /// The candidate with the largest utility (ties: the lowest index). Only the best comes back
    /// from the GPU.
    pub fn best(&mut self, scene: &Scene, cands: &[Viewpoint], task: Task) -> Result<Best> {
        check_planar(scene, cands)?;
        scene.check_task(task)?;
        if cands.is_empty() {
            return Err(PermapError::InvalidRequest("no candidates to choose from".into()));
        }
        self.check_memory(cands.len(), 12 + PACKED_CANDIDATE_BYTES, &format!("choosing among {} candidates", cands.len()))?;
        if self.choice == BackendChoice::Reference {
            return reference::best(scene, cands, task).ok_or_else(crate::vocab::best::no_finite_utility);
        }
        let packed = PackedScene::new(scene)?;
        let cpu_path = || cpu::best(&packed, cands, task).ok_or_else(crate::vocab::best::no_finite_utility);
        match self.gpu_for(cands.len()) {
            Some(g) => {
                let run = on_gpu(g, |g| g.best(&packed, cands, task));
                self.recover(run, cpu_path)
            }
            None => cpu_path(),
        }
    }

    /// A GPU request's outcome; under `auto`, a GPU failure (a wgpu error, or a request the device
    /// cannot hold) is retried on the fast CPU path and noted. A failed device (not a request too
    /// large for it) is given up: later requests run on the CPU.
    fn recover<T>(&mut self, run: Result<T>, cpu_path: impl FnOnce() -> Result<T>) -> Result<T> {
        match run {
            Err(e @ (PermapError::Gpu(_) | PermapError::DoesNotFit(_))) if self.choice == BackendChoice::Auto => {
                if matches!(e, PermapError::Gpu(_)) {
                    self.gpu = None;
                }
                self.fallbacks.push(e.to_string());
                cpu_path()
            }
            other => other,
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
    // Parts of 16 384 candidates scanned by a plain loop (BENCHMARKS.md#planar-check-per-part-of-candidates).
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
