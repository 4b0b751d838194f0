//! The data layout shared by the fast CPU path and the GPU kernels: every `#[repr(C)]` struct here
//! has a WGSL twin in `shaders/common.wgsl` with the same name and layout (checked against naga's
//! reflection by the tests), and the constants are injected into every shader.

use bytemuck::{Pod, Zeroable};

use crate::vocab::{Reduction, TargetSelection, Task};

/// Invocations per workgroup of every kernel (injected into the WGSL as `WORKGROUP_SIZE`).
pub const WORKGROUP_SIZE: u32 = 64;
/// Items (cells or candidates) one invocation of `psi_grid` / `psi_candidates` evaluates, as the
/// components of two `vec4`s (injected as `PSI_POINTS_PER_INVOCATION`; the kernels are written for
/// exactly 8).
pub const PSI_POINTS_PER_INVOCATION: u32 = 8;
/// Items one workgroup of `psi_grid` / `psi_candidates` covers (one set of reach masks each).
pub const PSI_ITEMS_PER_WORKGROUP: u32 = WORKGROUP_SIZE * PSI_POINTS_PER_INVOCATION;
/// Candidates one invocation of `utility` evaluates, as the components of two `vec4`s (injected
/// as `UTILITY_POINTS_PER_INVOCATION`; the kernel is written for exactly 8).
pub const UTILITY_POINTS_PER_INVOCATION: u32 = 8;
/// Candidates one workgroup of `utility` covers (one argmax partial each).
pub const UTILITY_ITEMS_PER_WORKGROUP: u32 = WORKGROUP_SIZE * UTILITY_POINTS_PER_INVOCATION;
/// Invocations per workgroup of the argmax reduction (injected as `REDUCE_SIZE`).
pub const REDUCE_SIZE: u32 = 256;
// The two reductions share one workgroup array of REDUCE_SIZE slots (utility.wgsl).
const _: () = assert!(REDUCE_SIZE >= WORKGROUP_SIZE);
/// The most workgroups one dispatch dimension may hold (WebGPU's default limit).
pub const MAX_WORKGROUPS_PER_DIM: u32 = 65_535;

/// Words per row of the texture that holds a map's clearance field (a word holds four cells).
pub const MAP_TEXTURE_WIDTH: u32 = 2048;
/// The running product of factors is folded into the log sum when it exceeds this (2^60).
pub const FOLD_THRESHOLD: f32 = 1.152_921_5e18;
/// A redundancy exponent `d²/(2σ²)` above this is always skipped (`e^{-87}` underflows `f32`);
/// [`Params::redundancy_cutoff`] is lower where `δ` makes the factor round to 1 sooner.
pub const REDUNDANCY_CUTOFF: f32 = 87.0;
/// A redundancy factor `1 + y` with `y` below this is summed into ln Ψ as `y - y²/2` instead of
/// multiplied into the product, where it would fall below half an ulp and be lost (a million
/// poses' tails add up).
pub const SMALL_REDUNDANCY: f32 = 1.0 / 4096.0;
/// Above this `w²` the smooth profile is evaluated as the paper's (they differ by < δ·2e-9).
pub const SMOOTH_AS_PAPER_W2: f64 = 20.0;
/// The largest factor strength `δ` the `f32` paths accept: `(1 + δ)·2^60` must stay finite.
pub const MAX_DELTA: f64 = 1e19;
/// The culling margin: a ball is widened by `CULL_MARGIN·(1 + distance)` before a factor is
/// dropped, ≈ 10⁴ times the `f32` rounding of the kernels' inside-tests, so culling never changes
/// a value (`src/eval/culling.rs`; both paths cull on the host, in `f64`).
pub const CULL_MARGIN: f32 = 1e-3;
/// Candidates per tile of the GPU's `ln Ψ` order (`PackedScene::candidates_tiled`): one
/// workgroup's worth, so that the candidates of a workgroup (the unit of its reach masks) fill a
/// compact region (BENCHMARKS.md#tiled-candidate-order-and-side-by-side-rows).
pub const GPU_POINTS_PER_TILE: usize = PSI_ITEMS_PER_WORKGROUP as usize;
/// `selection` value of [`Params`] meaning "reduce over all targets".
pub const SELECT_REDUCE: u32 = u32::MAX;
/// `reduction` codes of [`Params`].
pub const REDUCE_MIN: u32 = 0;
pub const REDUCE_MAX: u32 = 1;
pub const REDUCE_MEAN: u32 = 2;
/// `task` codes of [`Params`].
pub const TASK_METRIC: u32 = 0;
pub const TASK_SEMANTIC: u32 = 1;

/// The WGSL text of the constants above, prepended to every shader (one source of truth).
pub fn wgsl_constants() -> String {
    format!(
        "const WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n\
         const PSI_POINTS_PER_INVOCATION: u32 = {PSI_POINTS_PER_INVOCATION}u;\n\
         const UTILITY_POINTS_PER_INVOCATION: u32 = {UTILITY_POINTS_PER_INVOCATION}u;\n\
         const UTILITY_ITEMS_PER_WORKGROUP: u32 = {UTILITY_ITEMS_PER_WORKGROUP}u;\n\
         const REDUCE_SIZE: u32 = {REDUCE_SIZE}u;\n\
         const FOLD_THRESHOLD: f32 = {FOLD_THRESHOLD:e};\n\
         const REDUNDANCY_CUTOFF: f32 = {REDUNDANCY_CUTOFF:.1};\n\
         const SMALL_REDUNDANCY: f32 = {SMALL_REDUNDANCY:e};\n\
         const SELECT_REDUCE: u32 = {SELECT_REDUCE}u;\n\
         const REDUCE_MIN: u32 = {REDUCE_MIN}u;\n\
         const REDUCE_MAX: u32 = {REDUCE_MAX}u;\n\
         const REDUCE_MEAN: u32 = {REDUCE_MEAN}u;\n\
         const TASK_METRIC: u32 = {TASK_METRIC}u;\n\
         const TASK_SEMANTIC: u32 = {TASK_SEMANTIC}u;\n\
         const MAP_TEXTURE_WIDTH: u32 = {MAP_TEXTURE_WIDTH}u;\n"
    )
}

/// One occlusion or back-lighting parabola of one target. WGSL twin: `Parabola` in common.wgsl.
///
/// Inside (`c²·inv_w2 < a`) the factor is `1 + scale·exp(-c²/a)` (the paper profile, `is_smooth = 0`,
/// `scale = δ`) or `1 + scale·expm1(w² - c²/a)` (the smooth profile, `is_smooth = 1`,
/// `scale = δ/(e^{w²} - 1)`: the same as `δ·(e^{-c²/a} - e^{-w²})/(1 - e^{-w²})` without its
/// cancellation); outside it is 1.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Parabola {
    /// The vertex relative to the origin, as `vertex + vertex_lo` (a double-`f32`: the factor is
    /// ill-conditioned next to its vertex, so `q - v` is formed from both parts).
    pub vertex: [f32; 3],
    pub inv_w2: f32,
    pub axis: [f32; 3],
    pub scale: f32,
    pub vertex_lo: [f32; 3],
    /// `w²` (smooth profile).
    pub w2: f32,
    /// 1 for the smooth profile, 0 for the paper's.
    pub is_smooth: u32,
    pub _pad: [u32; 3],
}
const _: () = assert!(size_of::<Parabola>() == 64);

/// A previous pose (its position only; the redundancy factor ignores the heading).
/// WGSL twin: `Pose` in common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Pose {
    pub position: [f32; 3],
    pub _pad: f32,
}
const _: () = assert!(size_of::<Pose>() == 16);

/// A target: its parabolas (a range of the parabola array), its belief for the gains.
/// WGSL twin: `Target` in common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Target {
    pub position: [f32; 3],
    pub first_parabola: u32,
    pub parabola_count: u32,
    /// First entry of this target's class beliefs in the class array (semantic task).
    pub first_class: u32,
    pub _pad: [u32; 2],
    /// The covariance `P`: `p00, p01, p02, p11`.
    pub cov_a: [f32; 4],
    /// `p12, p22, det P` and the belief's entropy `H(x) = -Σ x ln x`.
    pub cov_b: [f32; 4],
}
const _: () = assert!(size_of::<Target>() == 64);

/// One class of a target's belief: `x` and `x ln x` (0 when `x = 0`). WGSL twin: `ClassBelief`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClassBelief {
    pub x: f32,
    pub x_ln_x: f32,
}
const _: () = assert!(size_of::<ClassBelief>() == 8);

/// A candidate: its position relative to the origin and its yaw; the pitch travels apart (3D only).
/// WGSL twin: `Candidate` in common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Candidate {
    /// The position relative to the origin, as `position + position_lo` (a double-`f32`).
    pub position: [f32; 3],
    pub yaw: f32,
    pub position_lo: [f32; 3],
    /// The candidate's index in the request (the argmax reports it; the utility kernel sees the
    /// candidates in `PackedScene::candidates_coherent`).
    pub index: u32,
}
const _: () = assert!(size_of::<Candidate>() == 32);

impl Candidate {
    /// The position relative to the origin in `f64` (`position + position_lo`).
    pub fn relative_position(&self) -> [f64; 3] {
        std::array::from_fn(|j| self.position[j] as f64 + self.position_lo[j] as f64)
    }
}

/// A per-workgroup partial of the argmax: the best utility and its candidate index.
/// WGSL twin: `ArgmaxPartial` in utility.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ArgmaxPartial {
    pub value: f32,
    pub index: u32,
}
const _: () = assert!(size_of::<ArgmaxPartial>() == 8);

/// The uniform parameters of every kernel. WGSL twin: `Params` in common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Params {
    pub n_targets: u32,
    pub n_poses: u32,
    /// Items (cells or candidates) of this dispatch.
    pub n_items: u32,
    /// Global index of the first item of this dispatch (grids and argmax chunks).
    pub item_offset: u32,
    pub dims: u32,
    /// A target index, or [`SELECT_REDUCE`].
    pub selection: u32,
    pub reduction: u32,
    pub task: u32,
    pub redundancy_scale: f32,
    pub redundancy_inv_two_sigma2: f32,
    pub n_classes: u32,
    /// Whether the utility kernel writes every utility (1) or only the argmax partials (0).
    pub write_all: u32,
    /// Centre of cell 0, relative to the origin (`grid_origin + grid_origin_lo`).
    pub grid_origin: [f32; 3],
    pub nx: u32,
    /// The cell size as `grid_spacing + grid_spacing_lo`, where `grid_spacing` has 11 significant
    /// bits so that `i·grid_spacing` is exact for `i < 2^13`.
    pub grid_spacing: [f32; 3],
    pub ny: u32,
    pub grid_origin_lo: [f32; 3],
    /// The visibility pairs' pass: 0 to add `ln f_v` to the ln Ψ output; else where in the output
    /// it writes each listed pair's `h` (`vis_offset + row·n_targets + k`), which the utility reads.
    pub vis_offset: u32,
    pub grid_spacing_lo: [f32; 3],
    /// `ln Ψ` of candidates: words per target of the reach masks ([`crate::eval::culling::ReachMasks`]).
    pub reach_words: u32,
    pub nz: u32,
    /// Workgroups along x of a 2D dispatch (the linear workgroup index is `y·groups_x + x`).
    pub groups_x: u32,
    /// The argmax: where the reduction of this chunk writes its result in the partials array.
    pub partial_offset: u32,
    /// Redundancy exponents `d²/(2σ²)` above this are skipped: `min(87, ln δ + 25 ln 2)`, beyond
    /// which `1 + δ·e^{-e}` rounds to exactly 1 in `f32` anyway.
    pub redundancy_cutoff: f32,
    pub range: f32,
    /// 2D: `cos(fov/2)` (or -2 when the field of view is a full turn).
    pub cos_half_fov: f32,
    /// 3D: `tan(hfov/2)` and `tan(vfov/2)` (infinite, as 3e38, at or above 90°).
    pub tan_half_hfov: f32,
    pub tan_half_vfov: f32,
    pub inv_var_range: f32,
    pub inv_var_bearing: f32,
    pub confidence_near: f32,
    pub confidence_far: f32,
    /// The grid kernel: the cells of one workgroup's block along x (a multiple of 8: one row of
    /// 8 cells an invocation), y and z (`grid_block_cells`).
    pub block_cells: [u32; 3],
    /// The grid kernel: the blocks of this dispatch.
    pub n_blocks: u32,
    /// The grid kernel: this chunk's first block, in blocks along x, y and z.
    pub block_first: [u32; 3],
    /// Where the reach masks start in the side input (binding 6), in words: after the
    /// utility's pitches in 3D, else 0.
    pub mask_offset: u32,
    /// The grid kernel: this chunk's blocks along x, y and z (x fastest).
    pub block_counts: [u32; 3],
    /// The scene's `psi_power` `p`: every target's ln Ψ is multiplied by it (ln Ψ^p, MODEL.md).
    pub psi_power: f32,
    /// The sensor's minimum range: a target closer than it is not visible (MODEL.md).
    pub min_range: f32,
    pub _pad: [u32; 3],
}
const _: () = assert!(size_of::<Params>() == 224);

/// The visibility factor's map (MAPS.md). WGSL twin: `MapParams` in visibility.wgsl. Positions in
/// the kernels are in cells relative to the map's min corner (for a map in blocks, its block
/// grid's: `size` then counts the margin before the map too): `p = (q - origin) · inv_res`, with
/// `q` and the origin relative to the scene's origin as double-`f32`s.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MapParams {
    /// The map's min corner relative to the scene's origin, as `origin + origin_lo`.
    pub origin: [f32; 3],
    pub inv_res: f32,
    pub origin_lo: [f32; 3],
    /// `δ_v`.
    pub delta: f32,
    /// Cells along x, y and z (1 in 2D).
    pub size: [u32; 3],
    /// `K`, the rays per (viewpoint, target).
    pub rays: u32,
    /// 1 when unknown cells (and space outside the map) block.
    pub outside_blocks: u32,
    /// The sensor's range in cells.
    pub range_cells: f32,
    /// `√D / 2`: a cell belongs to a target when its centre is within `radius + reach_extra` cells.
    pub reach_extra: f32,
    /// 1 when the clearance field is kept in blocks (`block_packing`), 0 when dense.
    pub blocks: u32,
}
const _: () = assert!(size_of::<MapParams>() == 64);

/// A target as the visibility factor sees it: its position in cells relative to the map's min
/// corner, and its radius in cells. WGSL twin: `MapTarget` in visibility.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MapTarget {
    pub position: [f32; 3],
    pub radius: f32,
}
const _: () = assert!(size_of::<MapTarget>() == 16);

/// The exponent beyond which the redundancy factors of strength `delta` of `poses` previous poses
/// are skipped: together they would add at most `2^-25` to ln Ψ.
pub fn redundancy_cutoff(delta: f64, poses: usize) -> f32 {
    if delta <= 0.0 {
        return 0.0;
    }
    ((delta.ln() + (poses.max(1) as f64).ln() + 25.0 * std::f64::consts::LN_2) as f32).clamp(0.0, REDUNDANCY_CUTOFF)
}

/// The (`selection`, `reduction`) codes of [`Params`] for a target selection.
pub fn selection_codes(sel: TargetSelection) -> (u32, u32) {
    match sel {
        TargetSelection::Target(k) => (k as u32, REDUCE_MIN),
        TargetSelection::Reduce(Reduction::Min) => (SELECT_REDUCE, REDUCE_MIN),
        TargetSelection::Reduce(Reduction::Max) => (SELECT_REDUCE, REDUCE_MAX),
        TargetSelection::Reduce(Reduction::Mean) => (SELECT_REDUCE, REDUCE_MEAN),
    }
}

/// The task code of [`Params`].
pub fn task_code(task: Task) -> u32 {
    match task {
        Task::Metric => TASK_METRIC,
        Task::Semantic => TASK_SEMANTIC,
    }
}
