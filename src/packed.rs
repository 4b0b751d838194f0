//! The `f32` scene shared by the fast CPU path and the GPU kernels, and their shared constants.
//!
//! Built from a [`Scene`] in `f64`: every position is made relative to an origin (the centre of the
//! scene's bounds) *before* it is rounded to `f32`, so that scenes far from the coordinate origin
//! keep their precision. Every struct here has a WGSL twin in `shaders/common.wgsl` with the same
//! name and layout (checked by `tests/layout.rs` against naga's reflection).

use bytemuck::{Pod, Zeroable};

use crate::backend::Task;
use crate::error::{PermapError, Result};
use crate::grid::{Grid, Reduction, TargetSelection};
use crate::reach::{Ball, EMPTY_BOX, TileGrid, merge_boxes, widen};
use crate::scatter::{DisjointSlots, SortScratch, counting_sort_with};
use crate::scene::{Light, Profile, Scene, Vec3, Viewpoint};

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
/// The running product of factors is folded into the log sum when it exceeds this (2^60).
pub const FOLD_THRESHOLD: f32 = 1.152_921_5e18;
/// A redundancy exponent `d²/(2σ²)` above this is always skipped (`e^{-87}` underflows `f32`);
/// [`Params::redundancy_cutoff`] is lower where `δ` makes the factor round to 1 sooner.
pub const REDUNDANCY_CUTOFF: f32 = 87.0;
/// Above this `w²` the smooth profile is evaluated as the paper's (they differ by < δ·2e-9).
pub const SMOOTH_AS_PAPER_W2: f64 = 20.0;
/// The largest factor strength `δ` the `f32` paths accept: `(1 + δ)·2^60` must stay finite.
pub const MAX_DELTA: f64 = 1e19;
/// The culling margin: a ball is widened by `CULL_MARGIN·(1 + distance)` before a factor is
/// dropped, ≈ 10⁴ times the `f32` rounding of the kernels' inside-tests, so culling never changes
/// a value (`src/reach.rs`; both paths cull on the host, in `f64`).
pub const CULL_MARGIN: f32 = 1e-3;
/// Candidates per tile of the GPU's `ln Ψ` order ([`PackedScene::candidates_tiled`]): one
/// workgroup's worth, so that the candidates of a workgroup (the unit of its reach masks) fill a
/// compact region. (Tiles of 32 made a workgroup a strip of 16 tiles: 36% more instructions in the
/// kernel under callgrind.)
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
         const SELECT_REDUCE: u32 = {SELECT_REDUCE}u;\n\
         const REDUCE_MIN: u32 = {REDUCE_MIN}u;\n\
         const REDUCE_MAX: u32 = {REDUCE_MAX}u;\n\
         const REDUCE_MEAN: u32 = {REDUCE_MEAN}u;\n\
         const TASK_METRIC: u32 = {TASK_METRIC}u;\n\
         const TASK_SEMANTIC: u32 = {TASK_SEMANTIC}u;\n"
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
    /// candidates in [`PackedScene::candidates_coherent`]).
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
    pub _pad2: u32,
    pub grid_spacing_lo: [f32; 3],
    /// `ln Ψ` of candidates: words per target of the reach masks ([`crate::reach::ReachMasks`]).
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
    /// 8 cells an invocation), y and z ([`grid_block_cells`]).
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
    pub _pad1: u32,
}
const _: () = assert!(size_of::<Params>() == 208);

/// A scene in `f32`, relative to `origin`, with everything the kernels read.
#[derive(Clone, Debug)]
pub struct PackedScene {
    pub dims: usize,
    /// The origin (bounds centre) every position is relative to, in `f64`.
    pub origin: Vec3,
    /// The scene's bounds (for [`PackedScene::candidates_coherent`]).
    pub bounds_min: Vec3,
    pub bounds_max: Vec3,
    pub targets: Vec<Target>,
    pub parabolas: Vec<Parabola>,
    /// Sorted by x (the reach masks search them by x); empty when the redundancy family is off.
    pub poses: Vec<Pose>,
    /// `n_classes` entries per target (empty without beliefs).
    pub classes: Vec<ClassBelief>,
    pub n_classes: usize,
    /// The parameters shared by every dispatch (per-dispatch fields are filled in later).
    pub params: Params,
}

fn rel(p: &Vec3, origin: &Vec3) -> [f32; 3] {
    let d = p - origin;
    [d.x as f32, d.y as f32, d.z as f32]
}

/// `x` as a double-`f32`: `hi = x as f32`, `lo = (x - hi) as f32`.
pub fn split(x: f64) -> (f32, f32) {
    let hi = x as f32;
    (hi, (x - hi as f64) as f32)
}

/// `p - origin` as a double-`f32` (hi, lo) per component.
pub fn rel_split(p: &Vec3, origin: &Vec3) -> ([f32; 3], [f32; 3]) {
    let d = p - origin;
    let (x, y, z) = (split(d.x), split(d.y), split(d.z));
    ([x.0, y.0, z.0], [x.1, y.1, z.1])
}

/// `x` as (hi, lo) with `hi` rounded to 11 significant bits (so `i·hi` is exact for `i < 2^13`).
fn split_short(x: f64) -> (f32, f32) {
    let hi = f32::from_bits((x as f32).to_bits() & 0xFFFF_E000);
    (hi, (x - hi as f64) as f32)
}

fn unit(v: &Vec3) -> [f32; 3] {
    let u = v.normalize();
    [u.x as f32, u.y as f32, u.z as f32]
}

fn check_delta(name: &str, delta: f64) -> Result<()> {
    if delta > MAX_DELTA {
        return Err(PermapError::InvalidRequest(format!(
            "factors.{name}.delta = {delta:e} is above {MAX_DELTA:e}, the largest strength the f32 paths accept"
        )));
    }
    Ok(())
}

/// The packed parabola of vertex `v`, axis `u`, width `w`, strength `delta`.
fn parabola(v: &Vec3, u: &Vec3, w: f64, delta: f64, profile: Profile, origin: &Vec3) -> Parabola {
    let w2 = w * w;
    // Beyond w² = 20 the smooth profile differs from the paper's by less than δ·2e-9.
    let (scale, smooth) = match profile {
        Profile::Smooth if w2 <= SMOOTH_AS_PAPER_W2 => (delta / w2.exp_m1(), 1),
        _ => (delta, 0),
    };
    let (vertex, vertex_lo) = rel_split(v, origin);
    Parabola {
        vertex,
        inv_w2: (1.0 / w2) as f32,
        axis: unit(u),
        scale: scale as f32,
        vertex_lo,
        w2: w2 as f32,
        is_smooth: smooth,
        _pad: [0; 3],
    }
}

impl PackedScene {
    /// Packs `scene` (it must be valid).
    pub fn new(scene: &Scene) -> Result<PackedScene> {
        let f = &scene.factors;
        check_delta("occlusion", f.occlusion.delta)?;
        check_delta("light", f.light.delta)?;
        check_delta("redundancy", f.redundancy.delta)?;
        let origin = (scene.bounds.min + scene.bounds.max) * 0.5;
        let n_classes = scene.class_count().unwrap_or(0);
        let mut targets = Vec::with_capacity(scene.targets.len());
        let mut parabolas = Vec::new();
        let mut classes = Vec::new();
        for (k, t) in scene.targets.iter().enumerate() {
            let first = parabolas.len();
            if f.occlusion.enabled {
                for (j, o) in scene.occluders.iter().enumerate() {
                    let axis = o.position - t.position;
                    parabolas.push(parabola(
                        &o.position,
                        &axis,
                        scene.occlusion_width(k, j),
                        f.occlusion.delta,
                        f.profile,
                        &origin,
                    ));
                }
            }
            if f.light.enabled {
                for light in &scene.lights {
                    let axis = match light {
                        Light::Point { position } => t.position - position,
                        Light::Directional { direction } => *direction,
                    };
                    parabolas.push(parabola(&t.position, &axis, f.light.width, f.light.delta, f.profile, &origin));
                }
            }
            let p = &t.covariance;
            let det = if scene.dims == 2 { p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)] } else { p.determinant() };
            let mut entropy = 0.0;
            let first_class = classes.len();
            if let Some(probs) = &t.class_probs {
                for &x in probs {
                    let xlx = if x > 0.0 { x * x.ln() } else { 0.0 };
                    entropy -= xlx;
                    classes.push(ClassBelief { x: x as f32, x_ln_x: xlx as f32 });
                }
            }
            targets.push(Target {
                position: rel(&t.position, &origin),
                first_parabola: first as u32,
                parabola_count: (parabolas.len() - first) as u32,
                first_class: first_class as u32,
                _pad: [0; 2],
                cov_a: [p[(0, 0)] as f32, p[(0, 1)] as f32, p[(0, 2)] as f32, p[(1, 1)] as f32],
                cov_b: [p[(1, 2)] as f32, p[(2, 2)] as f32, det as f32, entropy as f32],
            });
        }
        let mut poses: Vec<Pose> = if f.redundancy.enabled {
            scene.previous_poses.iter().map(|p| Pose { position: rel(&p.position, &origin), _pad: 0.0 }).collect()
        } else {
            Vec::new()
        };
        poses.sort_by(|a, b| a.position[0].total_cmp(&b.position[0]));
        let s = &scene.sensor;
        let half_fov = (s.fov_deg / 2.0).to_radians();
        let half_vfov = (s.vfov_deg / 2.0).to_radians();
        let tan_or_inf = |h: f64| {
            if h >= std::f64::consts::FRAC_PI_2 { 3e38 } else { h.tan() as f32 }
        };
        let sigma = f.redundancy.sigma;
        let params = Params {
            n_targets: targets.len() as u32,
            n_poses: poses.len() as u32,
            dims: scene.dims as u32,
            redundancy_scale: f.redundancy.delta as f32,
            redundancy_inv_two_sigma2: (1.0 / (2.0 * sigma * sigma)) as f32,
            redundancy_cutoff: redundancy_cutoff(f.redundancy.delta),
            n_classes: n_classes as u32,
            range: s.range as f32,
            cos_half_fov: if half_fov >= std::f64::consts::PI { -2.0 } else { half_fov.cos() as f32 },
            tan_half_hfov: tan_or_inf(half_fov),
            tan_half_vfov: tan_or_inf(half_vfov),
            inv_var_range: (1.0 / (s.sigma_range * s.sigma_range)) as f32,
            inv_var_bearing: (1.0 / (s.sigma_bearing * s.sigma_bearing)) as f32,
            confidence_near: s.confidence_near as f32,
            confidence_far: s.confidence_far as f32,
            ..Params::default()
        };
        Ok(PackedScene {
            dims: scene.dims,
            origin,
            bounds_min: scene.bounds.min,
            bounds_max: scene.bounds.max,
            targets,
            parabolas,
            poses,
            classes,
            n_classes,
            params,
        })
    }

    /// Checks that `sel` names an existing target.
    pub fn check_selection(&self, sel: TargetSelection) -> Result<()> {
        if let TargetSelection::Target(k) = sel
            && k >= self.targets.len()
        {
            return Err(PermapError::InvalidRequest(format!(
                "target {k} does not exist; the scene has {} targets (0..{})",
                self.targets.len(),
                self.targets.len().saturating_sub(1)
            )));
        }
        Ok(())
    }

    /// Checks that `task` can run on this scene (the semantic task needs class beliefs).
    pub fn check_task(&self, task: Task) -> Result<()> {
        if task == Task::Semantic && self.n_classes < 2 {
            return Err(PermapError::InvalidRequest(
                "the semantic task needs class beliefs: give every target \"class_probs\"".into(),
            ));
        }
        Ok(())
    }

    /// The parameters of a grid over `grid` for `sel` (all cells; chunks set `n_items`/`item_offset`).
    pub fn grid_params(&self, grid: &Grid, sel: TargetSelection) -> Params {
        let h = grid.spacing();
        let c0 = grid.cell_centre(0);
        let mut p = self.params;
        (p.grid_origin, p.grid_origin_lo) = rel_split(&c0, &self.origin);
        let (hx, hy, hz) = (split_short(h.x), split_short(h.y), split_short(h.z));
        p.grid_spacing = [hx.0, hy.0, hz.0];
        p.grid_spacing_lo = [hx.1, hy.1, hz.1];
        p.nx = grid.nx as u32;
        p.ny = grid.ny as u32;
        p.nz = grid.nz as u32;
        p.n_items = grid.cell_count() as u32;
        p.block_cells = grid_block_cells([grid.nx, grid.ny, grid.nz]);
        (p.selection, p.reduction) = selection_codes(sel);
        p
    }

    /// The candidates relative to the origin in request order, each with its index, and their pitches (empty in 2D).
    pub fn candidates(&self, cands: &[Viewpoint]) -> (Vec<Candidate>, Vec<f32>) {
        use rayon::prelude::*;
        let packed = cands.par_iter().enumerate().with_min_len(4096).map(|(i, c)| self.candidate(i, c)).collect();
        let pitches =
            if self.dims == 3 { cands.par_iter().with_min_len(4096).map(|c| c.pitch as f32).collect() } else { Vec::new() };
        (packed, pitches)
    }

    /// Candidate `i` of a request, packed.
    fn candidate(&self, i: usize, c: &Viewpoint) -> Candidate {
        let (position, position_lo) = rel_split(&c.position, &self.origin);
        Candidate { position, yaw: crate::fast::wrap_yaw(c.yaw) as f32, position_lo, index: i as u32 }
    }

    /// Packs `cands`, candidates `first_index..` of a request, into the slots of `out` sorted
    /// into tiles of about [`GPU_POINTS_PER_TILE`] nearby candidates ([`TileGrid`]; tile by tile x
    /// fastest, in request order within a tile), each keeping its request index, and sets
    /// `rows[i]` to `first_index` plus candidate `i`'s slot (its row in the tiled order of the
    /// whole request, whose chunks are consecutive). Returns the ball around each `group`
    /// consecutive slots' positions ([`Candidate::relative_position`]): the GPU's `ln Ψ` visits,
    /// for each workgroup of consecutive candidates, only the factors that reach their ball
    /// ([`crate::reach::ReachMasks`]), and compact tiles keep those balls small. No pitches (`ln Ψ`
    /// does not depend on the orientation). One parallel counting sort reading the request in
    /// order writes the candidates, their rows and the balls' boxes, so `out` can be the mapped
    /// buffer the kernel reads; the scratch keeps its memory between calls.
    pub fn candidates_tiled(
        &self,
        cands: &[Viewpoint],
        first_index: usize,
        out: &mut DisjointSlots<Candidate>,
        rows: &mut [u32],
        group: usize,
        scratch: &mut CoherentScratch,
    ) -> Vec<Ball> {
        let n = cands.len();
        assert!(out.len() == n && rows.len() == n, "one slot and one row per candidate");
        let rel = |i: usize| {
            let p = cands[i].position - self.origin;
            [p.x, p.y, p.z]
        };
        let grid = TileGrid::over(n, &rel, GPU_POINTS_PER_TILE);
        let CoherentScratch { sort, starts, .. } = scratch;
        let n_groups = n.div_ceil(group);
        let rows = DisjointSlots::new(rows);
        let tile = |i: usize| grid.tile_of(rel(i));
        let boxes = counting_sort_with(
            n,
            grid.tile_count(),
            tile,
            sort,
            starts,
            || vec![EMPTY_BOX; n_groups],
            |boxes, i, slot| {
                let c = self.candidate(first_index + i, &cands[i]);
                let (lo, hi) = &mut boxes[slot / group];
                widen(lo, hi, c.relative_position());
                // SAFETY: the sort hands every slot to exactly one call.
                unsafe {
                    out.write(slot, c);
                    rows.write(i, (first_index + slot) as u32);
                }
            },
        );
        merged_balls(&boxes, n_groups)
    }

    /// Packs the candidates into `scratch` in a coherent order that puts similar views next to
    /// each other (`scratch.packed`, and `scratch.pitches`, empty in 2D); see
    /// [`PackedScene::candidates_coherent_into`]. The scratch keeps its memory between calls (the
    /// candidates, pitches and the sort's keys; only the sort's per-thread parts are new each call).
    pub fn candidates_coherent(&self, cands: &[Viewpoint], scratch: &mut CoherentScratch) {
        let n = cands.len();
        let mut packed = std::mem::take(&mut scratch.packed);
        packed.clear();
        packed.reserve(n);
        let mut slots = DisjointSlots::uninit(&mut packed.spare_capacity_mut()[..n]);
        self.candidates_coherent_into(cands, &mut slots, None, None, scratch);
        // SAFETY: the sort wrote every one of the n slots.
        unsafe { packed.set_len(n) };
        scratch.packed = packed;
    }

    /// Packs the candidates into the slots of `out` in a coherent order that puts similar views
    /// next to each other: a counting sort by (cell of a 32 x 32 (x 8) grid over the scene's
    /// bounds, heading in 32 bins (x pitch in 4)). Neighbouring candidates then see the same
    /// targets, so the utility kernel's per-target work is uniform across a SIMD batch or warp and
    /// skips the targets none of them sees. Every candidate is still evaluated and keeps its
    /// request index ([`Candidate::index`]); only the order changes. `scratch.pitches` (3D: one
    /// per candidate; 2D: none) receives each slot's pitch (`scratch.packed` is left alone); with
    /// `rows`, `rows[i]` receives candidate `i`'s slot; with `group`, the balls around each `group`
    /// consecutive slots' positions come back (otherwise none). One parallel sort reading the
    /// request in order writes them all, so `out` can be the mapped buffer the kernel reads.
    pub fn candidates_coherent_into(
        &self,
        cands: &[Viewpoint],
        out: &mut DisjointSlots<Candidate>,
        rows: Option<&mut [u32]>,
        group: Option<usize>,
        scratch: &mut CoherentScratch,
    ) -> Vec<Ball> {
        use std::f64::consts::{FRAC_PI_2, PI, TAU};
        const CELLS: usize = 32;
        const HEADINGS: usize = 32;
        let n = cands.len();
        let (nz, pitch_bins) = if self.dims == 3 { (8, 4) } else { (1, 1) };
        assert!(out.len() == n && rows.as_ref().is_none_or(|r| r.len() == n), "one slot and one row per candidate");
        let CoherentScratch { sort, starts, pitches, .. } = scratch;
        pitches.clear();
        pitches.resize(if self.dims == 3 { n } else { 0 }, 0.0);
        let n_keys = CELLS * CELLS * nz * HEADINGS * pitch_bins;
        let extent = (self.bounds_max - self.bounds_min).map(|e| e.max(1e-12));
        // Bin `v` of the range from `lo` over `e` into `n` bins (the division hoisted), clamped in
        // `f64` (NaN to bin 0) and truncated, as `TileGrid::tile_of`.
        let bins = |lo: f64, e: f64, n: usize| (lo, n as f64 / e, (n - 1) as f64);
        let bin = |v: f64, (lo, scale, last): (f64, f64, f64)| {
            // SAFETY: clamped to 0..=last (at most 31), so the conversion is exact.
            unsafe { ((v - lo) * scale).max(0.0).min(last).to_int_unchecked::<u32>() as usize }
        };
        let (bx, by) = (bins(self.bounds_min.x, extent.x, CELLS), bins(self.bounds_min.y, extent.y, CELLS));
        let (bz, bh, bp) = (bins(self.bounds_min.z, extent.z, nz), bins(0.0, TAU, HEADINGS), bins(-FRAC_PI_2, PI, pitch_bins));
        let key = |c: &Viewpoint| {
            let p = &c.position;
            let (ix, iy, iz) = (bin(p.x, bx), bin(p.y, by), bin(p.z, bz));
            let ih = bin(crate::fast::wrap_yaw(c.yaw), bh);
            let ip = bin(c.pitch, bp);
            ((((ix * CELLS + iy) * nz + iz) * HEADINGS + ih) * pitch_bins + ip) as u32
        };
        let n_groups = group.map_or(0, |g| n.div_ceil(g));
        let pitch_slots = DisjointSlots::new(pitches);
        let row_slots = rows.map(DisjointSlots::new);
        let boxes = counting_sort_with(
            n,
            n_keys,
            |i| key(&cands[i]),
            sort,
            starts,
            || vec![EMPTY_BOX; n_groups],
            |boxes, i, slot| {
                let c = self.candidate(i, &cands[i]);
                if let Some(g) = group {
                    let (lo, hi) = &mut boxes[slot / g];
                    widen(lo, hi, c.relative_position());
                }
                // SAFETY: the sort hands every slot to exactly one call, and each i to one.
                unsafe {
                    out.write(slot, c);
                    if !pitch_slots.is_empty() {
                        pitch_slots.write(slot, cands[i].pitch as f32);
                    }
                    if let Some(rows) = &row_slots {
                        rows.write(i, slot as u32);
                    }
                }
            },
        );
        merged_balls(&boxes, n_groups)
    }
}

/// The ball around each group's box, the boxes of the sort's parts merged (a part that holds none
/// of a group's slots has an empty box: +inf..-inf).
fn merged_balls(parts: &[Vec<([f64; 3], [f64; 3])>], n_groups: usize) -> Vec<Ball> {
    (0..n_groups)
        .map(|g| {
            let (lo, hi) = parts.iter().fold(EMPTY_BOX, |merged, part| merge_boxes(merged, part[g]));
            Ball::around_box(lo, hi)
        })
        .collect()
}

/// The host memory of [`PackedScene::candidates_coherent`] (and of the sort of
/// [`PackedScene::candidates_tiled`]), kept between calls.
#[derive(Debug, Default)]
pub struct CoherentScratch {
    sort: SortScratch,
    starts: Vec<u32>,
    /// The packed candidates, in the coherent order.
    pub packed: Vec<Candidate>,
    /// Their pitches (3D; empty in 2D).
    pub pitches: Vec<f32>,
}

/// The block of cells one workgroup of the grid kernel covers, along x, y and z, for a grid of
/// `n` cells along each: [`WORKGROUP_SIZE`] rows of 8 cells, as close to a cube in cells as the
/// grid allows (8 × 8 × 8 in 3D, 32 × 16 in 2D), so that the block's ball, which the workgroup
/// culls the factors against, stays small.
pub fn grid_block_cells(n: [usize; 3]) -> [u32; 3] {
    let fit = |n: usize, most: u32| (n.max(1).next_power_of_two() as u32).min(most);
    let z = fit(n[2], 8);
    let y = fit(n[1], if z <= 2 { 16 } else { 8 });
    let runs = WORKGROUP_SIZE / (y * z);
    [8 * runs, y, z]
}

impl Params {
    /// The centre of grid cell `c` (along x, y, z) relative to the scene's origin, in `f64`: the
    /// kernels' double-`f32` `origin + c·spacing`.
    pub fn cell_position(&self, c: [u64; 3]) -> [f64; 3] {
        std::array::from_fn(|j| {
            let origin = self.grid_origin[j] as f64 + self.grid_origin_lo[j] as f64;
            origin + c[j] as f64 * (self.grid_spacing[j] as f64 + self.grid_spacing_lo[j] as f64)
        })
    }

    /// The ball around grid block `b` ([`grid_block_cells`]; along x, y, z) clipped to the grid.
    pub fn block_ball(&self, b: [u32; 3]) -> Ball {
        let dims = [self.nx, self.ny, self.nz];
        let lo: [u64; 3] = std::array::from_fn(|j| b[j] as u64 * self.block_cells[j] as u64);
        let hi = std::array::from_fn(|j| (lo[j] + self.block_cells[j] as u64 - 1).min(dims[j] as u64 - 1));
        Ball::around_box(self.cell_position(lo), self.cell_position(hi))
    }
}

/// The blocks ([`grid_block_cells`]) that hold the cells `start..start + n` (x fastest) of the grid
/// of `params`: the first block along x, y and z and the counts along each (every block the
/// chunk's rows touch: whole rows of blocks once it spans two rows, whole planes once it spans two
/// planes).
pub fn chunk_blocks(params: &Params, start: u64, n: u64) -> ([u32; 3], [u32; 3]) {
    let dims = [params.nx as u64, params.ny as u64, params.nz as u64];
    let cell = |i: u64| [i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1])];
    let (a, b) = (cell(start), cell(start + n.max(1) - 1));
    let mut first = [0u32; 3];
    let mut counts = [0u32; 3];
    for j in 0..3 {
        let size = params.block_cells[j] as u64;
        // Along x (y) the chunk covers everything once it spans two rows (planes).
        let whole = (j + 1..3).any(|k| a[k] != b[k]);
        let (lo, hi) = if whole { (0, dims[j] - 1) } else { (a[j], b[j]) };
        first[j] = (lo / size) as u32;
        counts[j] = (hi / size - lo / size + 1) as u32;
    }
    (first, counts)
}

/// The exponent beyond which a redundancy factor of strength `delta` is exactly 1 in `f32`.
pub fn redundancy_cutoff(delta: f64) -> f32 {
    if delta <= 0.0 {
        return 0.0;
    }
    ((delta.ln() + 25.0 * std::f64::consts::LN_2) as f32).clamp(0.0, REDUNDANCY_CUTOFF)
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // Seeded: the same cases every run (and no regression files written).
        #![proptest_config(ProptestConfig {
            cases: 512,
            rng_seed: proptest::test_runner::RngSeed::Fixed(2024),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// A grid kernel workgroup is WORKGROUP_SIZE rows of 8 cells, and the blocks of a chunk hold
        /// every cell of it (the kernel stores only the cells of the chunk it meets in them).
        #[test]
        fn chunk_blocks_hold_every_cell_of_the_chunk(
            nx in 1usize..70, ny in 1usize..40, nz in 1usize..12, a in 0.0f64..1.0, b in 0.0f64..1.0,
        ) {
            let cells = grid_block_cells([nx, ny, nz]);
            prop_assert_eq!(cells[0] % 8, 0);
            prop_assert_eq!(cells[0] / 8 * cells[1] * cells[2], WORKGROUP_SIZE);
            let params = Params { nx: nx as u32, ny: ny as u32, nz: nz as u32, block_cells: cells, ..Params::default() };
            let total = (nx * ny * nz) as u64;
            let start = ((a * total as f64) as u64).min(total - 1);
            let n = (((b * (total - start) as f64) as u64).max(1)).min(total - start);
            let (first, counts) = chunk_blocks(&params, start, n);
            for i in start..start + n {
                let c = [i % nx as u64, (i / nx as u64) % ny as u64, i / (nx * ny) as u64];
                for j in 0..3 {
                    let block = c[j] / cells[j] as u64;
                    prop_assert!(block >= first[j] as u64 && block < (first[j] + counts[j]) as u64, "cell {} axis {}", i, j);
                }
            }
            // No block lies wholly outside the grid.
            let dims = [nx, ny, nz];
            for j in 0..3 {
                prop_assert!(((first[j] + counts[j] - 1) * cells[j]) < dims[j] as u32);
            }
        }
    }

    /// The tiled packing writes every candidate once, in tiles, with its request index in its slot
    /// and its slot in `rows`, and each group's ball holds the group's positions (the GPU culls by
    /// them).
    #[test]
    fn tiled_candidates_are_a_permutation_with_balls_around_their_groups() {
        let scene = crate::bench::standard_scene(3, 3);
        let packed = PackedScene::new(&scene).unwrap();
        for (n, first) in [(0usize, 0usize), (1, 5), (700, 0), (20_000, 1_000)] {
            let cands = crate::bench::standard_candidates(&scene, n, 9);
            let (mut out, mut rows) = (vec![Candidate::zeroed(); n], vec![u32::MAX; n]);
            let group = 512;
            let balls = packed.candidates_tiled(
                &cands,
                first,
                &mut DisjointSlots::new(&mut out),
                &mut rows,
                group,
                &mut Default::default(),
            );
            assert_eq!(balls.len(), n.div_ceil(group));
            let mut seen = vec![false; n];
            for (slot, c) in out.iter().enumerate() {
                let i = c.index as usize - first;
                assert!(!seen[i], "candidate {i} packed twice");
                seen[i] = true;
                assert_eq!(rows[i] as usize, first + slot);
                assert_eq!(*c, packed.candidate(c.index as usize, &cands[i]));
                let ball = &balls[slot / group];
                let p = c.relative_position();
                let d = (0..3).map(|j| (p[j] - ball.centre[j]).powi(2)).sum::<f64>().sqrt();
                assert!(d <= ball.radius * (1.0 + 1e-12), "slot {slot} outside its group's ball");
            }
            assert!(seen.iter().all(|&s| s));
        }
    }
}
