//! The fast CPU path: the CPU twin of every WGSL kernel, in `f32` on all cores.
//!
//! Each function has the name of its shader twin (`shaders/*.wgsl`) and reads like it, but works on
//! [`LANES`] items at once (struct-of-arrays blocks, branch-free inside-tests, `exp` only when some
//! lane is inside a parabola), so that the compiler vectorises the factor loops. The hot loops are
//! compiled three times, for the baseline x86-64, AVX2 + FMA and AVX-512 (chosen at run time:
//! [`isa`]), and once per dimension (the 2D kernels carry no z terms).

// Lane loops index several arrays at once, like the shader's per-invocation code; the polynomial
// coefficients are written as published (Cephes); max/min keep NaN handling explicit.
#![allow(clippy::needless_range_loop, clippy::excessive_precision, clippy::manual_clamp)]

use rayon::prelude::*;

use crate::backend::{Best, Task};
use crate::grid::{Grid, TargetSelection};
use crate::packed::{
    FOLD_THRESHOLD, PackedScene, Parabola, Params, REDUCE_MAX, REDUCE_MEAN, REDUCE_MIN, SELECT_REDUCE, TASK_METRIC, Target,
    split, task_code,
};
use crate::reach::{Ball, Reach, TiledPoint, Tiling, ball_around};
use crate::scatter::DisjointSlots;
use crate::scene::Viewpoint;

/// Items (cells or candidates) per block: one AVX-512 register of `f32`, two of AVX2 (measured
/// faster than one on AVX2 too: BENCHMARKS.md).
pub const LANES: usize = 16;
/// Blocks per parallel task.
const BLOCKS_PER_TASK: usize = 64;

type F = [f32; LANES];

/// `exp(x)` in `f32`, branch-free (vectorisable); about 2 ulp; 0 below -87.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let under = x < -87.0;
    let y = exp_clamped(x.max(-87.0).min(88.0));
    if under { 0.0 } else { y }
}

/// `exp(x)` for `x` in [-87, 88] (Cephes' reduction and polynomial).
#[inline(always)]
fn exp_clamped(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_375;
    const C2: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    // t holds round(x·log2 e) in its low mantissa bits (no float-to-int cast: it vectorises).
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let n_int = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let r = x - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5.000_000_1e-1;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits((n_int.wrapping_add(127) as u32) << 23)
}

/// [`exp_f32`] on every lane of a block, bit for bit (a unit test checks it), with a
/// compare-and-select clamp and a bit mask: LLVM vectorises this loop, but not a loop of
/// [`exp_f32`] calls, nor [`exp_f32`] itself written this way (measured: 155 ms vs 420 ms for
/// ln Ψ of 10⁶ candidates; BENCHMARKS.md).
#[inline(always)]
pub fn exp_lanes(x: &F) -> F {
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        let xc = if x[l] < -87.0 {
            -87.0
        } else if x[l] > 88.0 {
            88.0
        } else {
            x[l]
        };
        let v = exp_clamped(xc);
        out[l] = f32::from_bits(v.to_bits() & (((x[l] >= -87.0) as u32).wrapping_neg()));
    }
    out
}

/// `exp(x) - 1` without cancellation for small `|x|` (twin of `expm1_taylor` in common.wgsl below 0.5, of its `exp(x) - 1` branch above).
#[inline(always)]
pub fn expm1_f32(x: f32) -> f32 {
    let mut p = 1.0 / 40320.0;
    p = p * x + 1.0 / 5040.0;
    p = p * x + 1.0 / 720.0;
    p = p * x + 1.0 / 120.0;
    p = p * x + 1.0 / 24.0;
    p = p * x + 1.0 / 6.0;
    p = p * x + 0.5;
    p = p * x + 1.0;
    if x.abs() < 0.5 { p * x } else { exp_f32(x) - 1.0 }
}

/// `ln(x)` in `f32` for positive finite `x`, branch-free (vectorisable); about 1 ulp.
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let bits = x.to_bits();
    let mut e = (((bits >> 23) & 0xff) as i32).wrapping_sub(126);
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000); // in [0.5, 1)
    let small = m < SQRT_HALF;
    e = e.wrapping_sub(small as i32);
    let f = if small { m + m - 1.0 } else { m - 1.0 };
    let z = f * f;
    let mut p = 7.037_683_6e-2;
    p = p * f - 1.151_461e-1;
    p = p * f + 1.167_699_9e-1;
    p = p * f - 1.242_014_1e-1;
    p = p * f + 1.424_932_3e-1;
    p = p * f - 1.666_805_8e-1;
    p = p * f + 2.000_071_4e-1;
    p = p * f - 2.499_999_4e-1;
    p = p * f + 3.333_333e-1;
    let ef = e as f32;
    let y = p * f * z + ef * -2.121_944_4e-4 - 0.5 * z;
    f + y + ef * 0.693_359_375
}

/// `ln(1 + x)` for `x ≥ 0` without losing small `x` (twin of `log1p_f32` in common.wgsl).
#[inline(always)]
pub fn log1p_f32(x: f32) -> f32 {
    let u = 1.0 + x;
    if u == 1.0 { x } else { ln_f32(u) * (x / (u - 1.0)) }
}

/// Positions of a block of items (struct of arrays).
#[derive(Clone, Copy, Debug, Default)]
pub struct Lanes {
    pub x: F,
    pub y: F,
    pub z: F,
}

/// Sets lane `l` of the double-`f32` points `q + q_lo` to the position `p` (relative to the
/// scene's origin).
#[inline(always)]
fn set_point(q: &mut Lanes, q_lo: &mut Lanes, l: usize, p: [f64; 3]) {
    (q.x[l], q_lo.x[l]) = split(p[0]);
    (q.y[l], q_lo.y[l]) = split(p[1]);
    (q.z[l], q_lo.z[l]) = split(p[2]);
}

/// Twin of `LogAcc`: a product of factors whose binary exponent is moved into an integer sum when
/// it exceeds 2^60 (exact: the product becomes its mantissa in [1, 2)), per lane.
#[derive(Clone, Copy)]
struct LogAcc {
    product: F,
    exponent: [i32; LANES],
}

impl LogAcc {
    #[inline(always)]
    fn new() -> LogAcc {
        LogAcc { product: [1.0; LANES], exponent: [0; LANES] }
    }

    #[inline(always)]
    fn mul(&mut self, factor: &F) {
        let mut big = false;
        for l in 0..LANES {
            self.product[l] *= factor[l];
            big |= self.product[l] > FOLD_THRESHOLD;
        }
        if big {
            for l in 0..LANES {
                if self.product[l] > FOLD_THRESHOLD {
                    let bits = self.product[l].to_bits();
                    self.exponent[l] += (bits >> 23) as i32 - 127;
                    self.product[l] = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
                }
            }
        }
    }

    #[inline(always)]
    fn value(&self) -> F {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = self.exponent[l] as f32 * std::f32::consts::LN_2 + ln_f32(self.product[l]);
        }
        out
    }
}

/// Twin of `parabola_factor`: multiplies the factor of parabola `p` into `acc` for every lane
/// (exactly 1 outside; `exp` runs only when some lane is inside). The viewpoints are the
/// double-`f32` `q + q_lo`.
#[inline(always)]
fn parabola_factor<const D3: bool>(q: &Lanes, q_lo: &Lanes, p: &Parabola, acc: &mut LogAcc) {
    let mut arg = [0.0f32; LANES];
    let mut any = false;
    for l in 0..LANES {
        let dx = (q.x[l] - p.vertex[0]) + (q_lo.x[l] - p.vertex_lo[0]);
        let dy = (q.y[l] - p.vertex[1]) + (q_lo.y[l] - p.vertex_lo[1]);
        let cz = dx * p.axis[1] - dy * p.axis[0];
        let (a, c2) = if D3 {
            let dz = (q.z[l] - p.vertex[2]) + (q_lo.z[l] - p.vertex_lo[2]);
            let cx = dy * p.axis[2] - dz * p.axis[1];
            let cy = dz * p.axis[0] - dx * p.axis[2];
            (dx * p.axis[0] + dy * p.axis[1] + dz * p.axis[2], cx * cx + cy * cy + cz * cz)
        } else {
            (dx * p.axis[0] + dy * p.axis[1], cz * cz)
        };
        let inside = c2 * p.inv_w2 < a;
        any |= inside;
        arg[l] = if inside { c2 / a } else { 1000.0 };
    }
    if any {
        let mut f = [1.0f32; LANES];
        if p.is_smooth != 0 {
            for l in 0..LANES {
                f[l] = if arg[l] < 1000.0 { 1.0 + p.scale * expm1_f32(p.w2 - arg[l]).max(0.0) } else { 1.0 };
            }
        } else {
            let mut neg = [0.0f32; LANES];
            for l in 0..LANES {
                neg[l] = -arg[l];
            }
            let e = exp_lanes(&neg);
            for l in 0..LANES {
                f[l] = 1.0 + p.scale * e[l];
            }
        }
        acc.mul(&f);
    }
}

/// Twin of `redundancy_log_psi`: ln of the product of the redundancy factors at every lane.
#[inline(always)]
fn redundancy_log_psi<const D3: bool>(scene: &PackedScene, reach: &Reach, q: &Lanes) -> F {
    let params = &scene.params;
    let mut acc = LogAcc::new();
    for &i in reach.poses() {
        let pose = &scene.poses[i as usize];
        let mut e = [0.0f32; LANES];
        let mut any = false;
        for l in 0..LANES {
            let dx = q.x[l] - pose.position[0];
            let dy = q.y[l] - pose.position[1];
            let dz = if D3 { q.z[l] - pose.position[2] } else { 0.0 };
            e[l] = (dx * dx + dy * dy + dz * dz) * params.redundancy_inv_two_sigma2;
            any |= e[l] <= params.redundancy_cutoff;
        }
        if any {
            let mut f = [1.0f32; LANES];
            for l in 0..LANES {
                f[l] = if e[l] <= params.redundancy_cutoff { 1.0 + params.redundancy_scale * exp_f32(-e[l]) } else { 1.0 };
            }
            acc.mul(&f);
        }
    }
    acc.value()
}

/// Twin of `target_log_psi`: ln Ψ_k at every lane, given the redundancy term.
#[inline(always)]
fn target_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    q: &Lanes,
    q_lo: &Lanes,
    k: usize,
    redundancy_log: &F,
) -> F {
    let mut acc = LogAcc::new();
    for &i in reach.parabolas(k) {
        parabola_factor::<D3>(q, q_lo, &scene.parabolas[i as usize], &mut acc);
    }
    let mut out = acc.value();
    for l in 0..LANES {
        out[l] += redundancy_log[l];
    }
    out
}

/// Twin of `reduced_log_psi` (psi_grid.wgsl).
#[inline(always)]
fn reduced_log_psi<const D3: bool>(
    scene: &PackedScene,
    reach: &Reach,
    params: &Params,
    q: &Lanes,
    q_lo: &Lanes,
    redundancy_log: &F,
) -> F {
    if params.selection != SELECT_REDUCE {
        return target_log_psi::<D3>(scene, reach, q, q_lo, params.selection as usize, redundancy_log);
    }
    let mut best = target_log_psi::<D3>(scene, reach, q, q_lo, 0, redundancy_log);
    let mut sum = [1.0f32; LANES];
    for k in 1..scene.targets.len() {
        let v = target_log_psi::<D3>(scene, reach, q, q_lo, k, redundancy_log);
        for l in 0..LANES {
            match params.reduction {
                REDUCE_MIN => best[l] = best[l].min(v[l]),
                REDUCE_MAX => best[l] = best[l].max(v[l]),
                _ => {
                    if v[l] > best[l] {
                        sum[l] = sum[l] * exp_f32(best[l] - v[l]) + 1.0;
                        best[l] = v[l];
                    } else {
                        sum[l] += exp_f32(v[l] - best[l]);
                    }
                }
            }
        }
    }
    if params.reduction == REDUCE_MEAN {
        let n = scene.targets.len() as f32;
        for l in 0..LANES {
            best[l] += ln_f32(sum[l] / n);
        }
    }
    best
}

/// The instruction sets the hot loops are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512 (F, VL, DQ, BW) with AVX2 and FMA.
    Avx512,
}

impl Isa {
    /// The name `PERMAP_CPU_ISA` takes.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// The best instruction set this CPU has.
pub fn detected_isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512vl") && has!("avx512dq") && has!("avx512bw") {
            return Isa::Avx512;
        }
        if avx2 {
            return Isa::Avx2;
        }
    }
    Isa::Baseline
}

/// The instruction set the fast path runs: the detected one, capped by the environment variable
/// `PERMAP_CPU_ISA` (`baseline`, `avx2` or `avx512`; the tests run every path this way). Decided
/// once per process; a value it does not know is reported on stderr and ignored.
pub fn isa() -> Isa {
    static ISA: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ISA.get_or_init(|| {
        let detected = detected_isa();
        match std::env::var("PERMAP_CPU_ISA") {
            Err(_) => detected,
            Ok(v) => match [Isa::Baseline, Isa::Avx2, Isa::Avx512].into_iter().find(|i| i.name() == v) {
                Some(cap) => cap.min(detected),
                None => {
                    eprintln!("permap: ignoring PERMAP_CPU_ISA={v:?}: expected baseline, avx2 or avx512");
                    detected
                }
            },
        }
    })
}

/// Runs `body` compiled for [`isa`]: AVX-512, AVX2 + FMA, or the baseline.
macro_rules! with_best_isa {
    ($body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
            unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            match isa() {
                // SAFETY: `isa` is at most what the CPU supports (`detected_isa`).
                Isa::Avx512 => unsafe {
                    avx512(
                        #[inline(always)]
                        || $body,
                    )
                },
                // SAFETY: as above.
                Isa::Avx2 => unsafe {
                    avx2(
                        #[inline(always)]
                        || $body,
                    )
                },
                Isa::Baseline => $body,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $body
        }
    }};
}

/// Runs `body` with the const `$d3` set to whether the scene is 3D (the 2D kernels drop every z term).
macro_rules! with_dims {
    ($scene:expr, $d3:ident, $body:expr) => {{
        if $scene.dims == 3 {
            const $d3: bool = true;
            $body
        } else {
            const $d3: bool = false;
            $body
        }
    }};
}

/// Twin of the `psi_grid` kernel: ln Ψ at every cell of `grid` (x fastest) for `sel`.
pub fn psi_grid(scene: &PackedScene, grid: &Grid, sel: TargetSelection) -> Vec<f32> {
    let mut out = crate::bigvec::zeroed_f32(grid.cell_count());
    psi_grid_into(scene, grid, sel, &mut out);
    out
}

/// [`psi_grid`] into `out`, which then holds just those values and keeps its memory.
pub fn psi_grid_into(scene: &PackedScene, grid: &Grid, sel: TargetSelection, out: &mut Vec<f32>) {
    let params = scene.grid_params(grid, sel);
    let n = grid.cell_count();
    crate::bigvec::resize_f32(out, n);
    let (nx, rows) = (grid.nx, n / grid.nx.max(1));
    let band = TILE_ROWS.min(rows.max(1)) * nx;
    out.par_chunks_mut(band).enumerate().for_each_init(Reach::default, |reach, (t, band_out)| {
        with_dims!(scene, D3, with_best_isa!(psi_grid_band::<D3>(scene, reach, &params, t * TILE_ROWS, band_out)))
    });
}

/// Rows (of x) and columns of the grid tiles that [`psi_grid`] culls the factors for.
const TILE_ROWS: usize = 16;
const TILE_COLUMNS: usize = 16;

/// The grid rows `first_row..` held by `out` (whole rows of x; a row is a `(y, z)` pair), tile by
/// tile of [`TILE_ROWS`] × [`TILE_COLUMNS`] cells, each with only the factors that reach it.
#[inline(always)]
fn psi_grid_band<const D3: bool>(scene: &PackedScene, reach: &mut Reach, params: &Params, first_row: usize, out: &mut [f32]) {
    let (nx, ny) = (params.nx as usize, params.ny as usize);
    // Twin of `row_points`: the shader's two-sum is an f64 sum here.
    let position = |ix: usize, row: usize| params.cell_position([ix as u64, (row % ny) as u64, (row / ny) as u64]);
    let rows = out.len() / nx;
    // The band's rows may cross a z-slice: the tiles' y and z ranges are those of all its rows.
    let (mut lo_yz, mut hi_yz) = ([usize::MAX; 2], [0usize; 2]);
    for row in first_row..first_row + rows {
        let yz = [row % ny, row / ny];
        for j in 0..2 {
            lo_yz[j] = lo_yz[j].min(yz[j]);
            hi_yz[j] = hi_yz[j].max(yz[j]);
        }
    }
    let corner = |ix: usize, yz: [usize; 2]| position(ix, yz[1] * ny + yz[0]);
    for x0 in (0..nx).step_by(TILE_COLUMNS) {
        let x1 = (x0 + TILE_COLUMNS).min(nx);
        reach.fill(scene, &Ball::around_box(corner(x0, lo_yz), corner(x1 - 1, hi_yz)));
        for r in 0..rows {
            let row_out = &mut out[r * nx + x0..r * nx + x1];
            for (b, block) in row_out.chunks_mut(LANES).enumerate() {
                let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
                for l in 0..LANES {
                    set_point(&mut q, &mut q_lo, l, position(x0 + b * LANES + l.min(block.len() - 1), first_row + r));
                }
                let red = redundancy_log_psi::<D3>(scene, reach, &q);
                let v = reduced_log_psi::<D3>(scene, reach, params, &q, &q_lo, &red);
                block.copy_from_slice(&v[..block.len()]);
            }
        }
    }
}

/// The positions of a block of candidates relative to the scene's origin, as double-`f32`
/// (hi, lo) lanes (the tail repeats the last candidate).
#[inline(always)]
fn candidate_lanes(scene: &PackedScene, cands: &[Viewpoint]) -> (Lanes, Lanes) {
    let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
    let o = &scene.origin;
    for l in 0..LANES {
        let p = &cands[l.min(cands.len() - 1)].position;
        set_point(&mut q, &mut q_lo, l, [p.x - o.x, p.y - o.y, p.z - o.z]);
    }
    (q, q_lo)
}

/// Twin of the `psi_candidates` kernel: ln Ψ_k(q) for every pair, candidate-major. The
/// candidates are evaluated tile by tile ([`Tiling`]), each tile with only the factors that reach
/// it ([`Reach`]); the results land in the request's order.
pub fn psi_candidates(scene: &PackedScene, cands: &[Viewpoint]) -> Vec<f32> {
    let mut out = crate::bigvec::zeroed_f32(cands.len() * scene.targets.len());
    psi_candidates_into(scene, cands, &mut out);
    out
}

/// [`psi_candidates`] into `out`, which then holds just those values and keeps its memory (a
/// planning loop that passes the same vector touches no new pages).
pub fn psi_candidates_into(scene: &PackedScene, cands: &[Viewpoint], out: &mut Vec<f32>) {
    let nt = scene.targets.len();
    crate::bigvec::resize_f32(out, cands.len() * nt);
    if out.is_empty() {
        return;
    }
    let o = &scene.origin;
    let tiling = Tiling::new(cands.len(), |i| {
        let p = &cands[i].position;
        [p.x - o.x, p.y - o.y, p.z - o.z]
    });
    let tiles: Vec<&[TiledPoint]> = tiling.tiles().collect();
    let rows = DisjointSlots::new(out);
    tiles.par_iter().for_each_init(Reach::default, |reach, tile| {
        reach.fill(scene, &ball_around(tile));
        with_dims!(scene, D3, with_best_isa!(psi_candidates_tile::<D3>(scene, reach, tile, &rows)))
    });
}

/// The candidates of one tile, with the factors of `reach`.
#[inline(always)]
fn psi_candidates_tile<const D3: bool>(scene: &PackedScene, reach: &Reach, tile: &[TiledPoint], rows: &DisjointSlots<f32>) {
    let nt = scene.targets.len();
    for block in tile.chunks(LANES) {
        let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
        for l in 0..LANES {
            set_point(&mut q, &mut q_lo, l, block[l.min(block.len() - 1)].position);
        }
        let red = redundancy_log_psi::<D3>(scene, reach, &q);
        for k in 0..nt {
            let v = target_log_psi::<D3>(scene, reach, &q, &q_lo, k, &red);
            for (l, p) in block.iter().enumerate() {
                // SAFETY: the tiles are disjoint parts of one permutation of the candidates, so
                // each (candidate, target) slot is written by exactly one task, once.
                unsafe { rows.write(p.index as usize * nt + k, v[l]) };
            }
        }
    }
}

/// `sin(x)` and `cos(x)` in `f32`, branch-free (vectorisable), for `|x|` up to about 1e4.
#[inline(always)]
pub fn sin_cos_f32(x: f32) -> (f32, f32) {
    const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
    const DP1: f32 = 1.570_312_5;
    const DP2: f32 = 4.837_513e-4;
    const DP3: f32 = 7.549_79e-8;
    const ROUND: f32 = 12_582_912.0;
    let t = x * TWO_OVER_PI + ROUND;
    let q = t - ROUND;
    let quadrant = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32) & 3;
    let r = x - q * DP1 - q * DP2 - q * DP3; // in [-π/4, π/4]
    let r2 = r * r;
    let sin_r = r + r * r2 * (-1.666_665_5e-1 + r2 * (8.332_161e-3 + r2 * -1.951_529_6e-4));
    let cos_r = 1.0 - 0.5 * r2 + r2 * r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5));
    let (s, c) = if quadrant & 1 == 0 { (sin_r, cos_r) } else { (cos_r, -sin_r) };
    if quadrant & 2 == 0 { (s, c) } else { (-s, -c) }
}

/// `yaw` wrapped to `[0, 2π)` in `f64` (before the rounding to `f32`).
#[inline(always)]
pub fn wrap_yaw(yaw: f64) -> f64 {
    use std::f64::consts::TAU;
    if (0.0..TAU).contains(&yaw) {
        return yaw;
    }
    let w = yaw - TAU * (yaw / TAU).floor();
    if w >= TAU { 0.0 } else { w }
}

/// Twin of `View`: a block of camera frames (forward, left, up), from the candidates' angles.
struct View {
    q: Lanes,
    q_lo: Lanes,
    forward: Lanes,
    left: Lanes,
    up: Lanes,
}

/// Twin of `candidate_view`.
#[inline(always)]
fn candidate_view(scene: &PackedScene, cands: &[Viewpoint]) -> View {
    let (q, q_lo) = candidate_lanes(scene, cands);
    let (mut forward, mut left, mut up) = (Lanes::default(), Lanes::default(), Lanes::default());
    let mut yaw = [0.0f32; LANES];
    let mut pitch = [0.0f32; LANES];
    for l in 0..LANES {
        let c = &cands[l.min(cands.len() - 1)];
        yaw[l] = wrap_yaw(c.yaw) as f32;
        pitch[l] = if scene.dims == 3 { c.pitch as f32 } else { 0.0 };
    }
    for l in 0..LANES {
        let (sy, cy) = sin_cos_f32(yaw[l]);
        let (sp, cp) = sin_cos_f32(pitch[l]);
        forward.x[l] = cp * cy;
        forward.y[l] = cp * sy;
        forward.z[l] = sp;
        left.x[l] = -sy;
        left.y[l] = cy;
        left.z[l] = 0.0;
        // up = forward x left
        up.x[l] = forward.y[l] * left.z[l] - forward.z[l] * left.y[l];
        up.y[l] = forward.z[l] * left.x[l] - forward.x[l] * left.z[l];
        up.z[l] = forward.x[l] * left.y[l] - forward.y[l] * left.x[l];
    }
    View { q, q_lo, forward, left, up }
}

/// Twin of `target_visible`: the visibility mask of target `t` from every lane of a block.
#[inline(always)]
fn target_visible(params: &Params, view: &View, t: &Target, visible: &mut [bool; LANES]) -> bool {
    let mut any = false;
    for l in 0..LANES {
        let dx = t.position[0] - view.q.x[l];
        let dy = t.position[1] - view.q.y[l];
        let dz = t.position[2] - view.q.z[l];
        let rr = (dx * dx + dy * dy + dz * dz).sqrt();
        let in_range = rr > 1e-9 && rr <= params.range;
        let xf = dx * view.forward.x[l] + dy * view.forward.y[l] + dz * view.forward.z[l];
        let v = if params.dims == 2 {
            xf >= rr * params.cos_half_fov
        } else {
            let yl = dx * view.left.x[l] + dy * view.left.y[l] + dz * view.left.z[l];
            let zu = dx * view.up.x[l] + dy * view.up.y[l] + dz * view.up.z[l];
            xf > 0.0 && yl.abs() <= xf * params.tan_half_hfov && zu.abs() <= xf * params.tan_half_vfov
        };
        visible[l] = in_range & v;
        any |= visible[l];
    }
    any
}

/// `P e` for the target's covariance (twin of `cov_mul`).
#[inline(always)]
fn cov_mul(t: &Target, e: [f32; 3]) -> [f32; 3] {
    let [p00, p01, p02, p11] = t.cov_a;
    let [p12, p22, _, _] = t.cov_b;
    [p00 * e[0] + p01 * e[1] + p02 * e[2], p01 * e[0] + p11 * e[1] + p12 * e[2], p02 * e[0] + p12 * e[1] + p22 * e[2]]
}

#[inline(always)]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Twin of `metric_gain`, per lane (branch-free): `delta` = target − viewpoint, `r = |delta|`.
#[inline(always)]
fn metric_gain(params: &Params, t: &Target, delta: &Lanes, r: &F, inv_psi: &F) -> F {
    let det_p = t.cov_b[2];
    let w0 = params.inv_var_range;
    let mut out = [0.0f32; LANES];
    if params.dims == 2 {
        for l in 0..LANES {
            let e0 = [delta.x[l] / r[l], delta.y[l] / r[l], 0.0];
            let e1 = [-e0[1], e0[0], 0.0];
            let w1 = params.inv_var_bearing / (r[l] * r[l]);
            let m00 = dot3(e0, cov_mul(t, e0));
            let m11 = dot3(e1, cov_mul(t, e1));
            let ip = inv_psi[l];
            let trace = (w0 * m00 + w1 * m11) * ip;
            let det = det_p * w0 * w1 * ip * ip;
            out[l] = 0.5 * log1p_f32((trace + det).max(0.0));
        }
        return out;
    }
    for l in 0..LANES {
        let d = [delta.x[l], delta.y[l], delta.z[l]];
        let rho_raw = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let valid = rho_raw >= 1e-9;
        let rho = if valid { rho_raw } else { 1.0 };
        let r = r[l];
        let e0 = [d[0] / r, d[1] / r, d[2] / r];
        let e1 = [-d[1] / rho, d[0] / rho, 0.0];
        let e2 = [-d[0] * d[2] / (rho * r), -d[1] * d[2] / (rho * r), rho / r];
        let w1 = params.inv_var_bearing / (rho * rho);
        let w2 = params.inv_var_bearing / (r * r);
        let (pe0, pe1, pe2) = (cov_mul(t, e0), cov_mul(t, e1), cov_mul(t, e2));
        let (m00, m11, m22) = (dot3(e0, pe0), dot3(e1, pe1), dot3(e2, pe2));
        let (m01, m02, m12) = (dot3(e0, pe1), dot3(e0, pe2), dot3(e1, pe2));
        let ip = inv_psi[l];
        let i1 = (w0 * m00 + w1 * m11 + w2 * m22) * ip;
        let i2 =
            (w0 * w1 * (m00 * m11 - m01 * m01) + w0 * w2 * (m00 * m22 - m02 * m02) + w1 * w2 * (m11 * m22 - m12 * m12)) * ip * ip;
        let i3 = det_p * w0 * w1 * w2 * ip * ip * ip;
        let g = 0.5 * log1p_f32((i1 + i2 + i3).max(0.0));
        out[l] = if valid { g } else { 0.0 };
    }
    out
}

/// Twin of `semantic_gain`, per lane (the O(1)-per-class closed form).
#[inline(always)]
fn semantic_gain(scene: &PackedScene, t: &Target, r: &F, inv_psi: &F) -> F {
    let params = &scene.params;
    let n = params.n_classes as usize;
    let (mut ln_a, mut ln_b, mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    for l in 0..LANES {
        let p = params.confidence_near + (params.confidence_far - params.confidence_near) * (r[l] / params.range).min(1.0);
        let q = (1.0 - p) / (n - 1) as f32;
        ln_a[l] = inv_psi[l] * ln_f32(p);
        ln_b[l] = inv_psi[l] * ln_f32(q);
        a[l] = exp_f32(ln_a[l]);
        b[l] = exp_f32(ln_b[l]);
    }
    let entropy = t.cov_b[3];
    let s = -entropy;
    let mut expected = [0.0f32; LANES];
    let first = t.first_class as usize;
    for belief in &scene.classes[first..first + n] {
        let x = belief.x;
        for l in 0..LANES {
            let z = b[l] + (a[l] - b[l]) * x;
            let h =
                ln_f32(z) - (b[l] * (s - belief.x_ln_x) + b[l] * (1.0 - x) * ln_b[l] + a[l] * (belief.x_ln_x + x * ln_a[l])) / z;
            expected[l] += x * h;
        }
    }
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        out[l] = entropy - expected[l];
    }
    out
}

/// Candidates per parallel task of the utility.
const UTILITY_TASK: usize = LANES * BLOCKS_PER_TASK;

/// Twin of the `utility` kernel: `U(q)` of every candidate.
pub fn utility(scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Vec<f32> {
    let params = Params { task: task_code(task), ..scene.params };
    let reach = Reach::all(scene);
    let mut out = crate::bigvec::zeroed_f32(cands.len());
    out.par_chunks_mut(UTILITY_TASK)
        .zip(cands.par_chunks(UTILITY_TASK))
        .for_each(|(out, cands)| with_dims!(scene, D3, with_best_isa!(utility_chunk::<D3>(scene, &reach, &params, cands, out))));
    out
}

/// Twin of `candidate_utilities` for up to [`UTILITY_TASK`] candidates. Where the shader skips an
/// invisible target per invocation, this gathers the visible (candidate, target) pairs of the
/// chunk by target first, so that every lane of a block evaluates a visible pair.
#[inline(always)]
fn utility_chunk<const D3: bool>(scene: &PackedScene, reach: &Reach, params: &Params, cands: &[Viewpoint], out: &mut [f32]) {
    let n = cands.len();
    let nt = scene.targets.len();
    let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
    let mut pos = [[0.0f32; UTILITY_TASK]; 3];
    let mut pos_lo = [[0.0f32; UTILITY_TASK]; 3];
    let mut redundancy = [0.0f32; UTILITY_TASK];
    let mut any_visible = [false; UTILITY_TASK];
    let mut pairs = vec![0u16; nt * UTILITY_TASK];
    let mut counts = vec![0usize; nt];
    let mut visible = [false; LANES];
    // Visibility of every (candidate, target), gathered by target.
    for (b, block) in cands.chunks(LANES).enumerate() {
        let view = candidate_view(scene, block);
        let base = b * LANES;
        for l in 0..block.len() {
            pos[0][base + l] = view.q.x[l];
            pos[1][base + l] = view.q.y[l];
            pos[2][base + l] = view.q.z[l];
            pos_lo[0][base + l] = view.q_lo.x[l];
            pos_lo[1][base + l] = view.q_lo.y[l];
            pos_lo[2][base + l] = view.q_lo.z[l];
        }
        for (k, t) in scene.targets.iter().enumerate() {
            if !target_visible(params, &view, t, &mut visible) {
                continue;
            }
            for l in 0..block.len() {
                if visible[l] {
                    pairs[k * UTILITY_TASK + counts[k]] = (base + l) as u16;
                    counts[k] += 1;
                    any_visible[base + l] = true;
                }
            }
        }
    }
    // The redundancy term of every candidate that sees some target.
    if !scene.poses.is_empty() {
        for b in 0..n.div_ceil(LANES) {
            let base = b * LANES;
            let len = LANES.min(n - base);
            if !any_visible[base..base + len].iter().any(|&v| v) {
                continue;
            }
            for l in 0..LANES {
                let i = base + l.min(len - 1);
                q.x[l] = pos[0][i];
                q.y[l] = pos[1][i];
                q.z[l] = pos[2][i];
            }
            let red = redundancy_log_psi::<D3>(scene, reach, &q);
            redundancy[base..base + len].copy_from_slice(&red[..len]);
        }
    }
    // Ψ and the gain of every visible pair, target by target, in dense blocks.
    let mut u = [0.0f32; UTILITY_TASK];
    let mut red = [0.0f32; LANES];
    let mut delta = Lanes::default();
    let mut r = [0.0f32; LANES];
    for (k, t) in scene.targets.iter().enumerate() {
        let list = &pairs[k * UTILITY_TASK..k * UTILITY_TASK + counts[k]];
        for block in list.chunks(LANES) {
            for l in 0..LANES {
                let i = block[l.min(block.len() - 1)] as usize;
                q.x[l] = pos[0][i];
                q.y[l] = pos[1][i];
                q.z[l] = pos[2][i];
                q_lo.x[l] = pos_lo[0][i];
                q_lo.y[l] = pos_lo[1][i];
                q_lo.z[l] = pos_lo[2][i];
                red[l] = redundancy[i];
            }
            let log_psi = target_log_psi::<D3>(scene, reach, &q, &q_lo, k, &red);
            let mut inv_psi = [0.0f32; LANES];
            for l in 0..LANES {
                inv_psi[l] = exp_f32(-log_psi[l]);
                delta.x[l] = t.position[0] - q.x[l];
                delta.y[l] = t.position[1] - q.y[l];
                delta.z[l] = t.position[2] - q.z[l];
                r[l] = (delta.x[l] * delta.x[l] + delta.y[l] * delta.y[l] + delta.z[l] * delta.z[l]).sqrt();
            }
            let gain = if params.task == TASK_METRIC {
                metric_gain(params, t, &delta, &r, &inv_psi)
            } else {
                semantic_gain(scene, t, &r, &inv_psi)
            };
            for l in 0..block.len() {
                u[block[l] as usize] += gain[l];
            }
        }
    }
    out.copy_from_slice(&u[..n]);
}

/// Twin of `argmax_better`: a larger value wins, ties go to the lower index; NaN never wins.
#[inline(always)]
pub(crate) fn argmax_better(v1: f32, i1: usize, v2: f32, i2: usize) -> bool {
    v1 > v2 || (v1 == v2 && i1 < i2)
}

/// Twin of `argmax_reduce`: the largest utility and its index (ties: the lowest index).
pub fn argmax_reduce(utilities: &[f32]) -> Option<Best> {
    let mut best: Option<(f32, usize)> = None;
    for (i, &u) in utilities.iter().enumerate() {
        if u.is_nan() {
            continue;
        }
        if best.is_none_or(|(v, j)| argmax_better(u, i, v, j)) {
            best = Some((u, i));
        }
    }
    best.map(|(v, i)| Best { index: i, utility: v as f64 })
}

/// The best candidate without keeping every utility: per-task argmax, then a reduction.
pub fn best(scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Option<Best> {
    let params = Params { task: task_code(task), ..scene.params };
    let reach = Reach::all(scene);
    let task = UTILITY_TASK;
    cands
        .par_chunks(task)
        .enumerate()
        .filter_map(|(t, cands)| {
            let mut u = [0.0f32; UTILITY_TASK];
            let u = &mut u[..cands.len()];
            with_dims!(scene, D3, with_best_isa!(utility_chunk::<D3>(scene, &reach, &params, cands, u)));
            argmax_reduce(u).map(|b| Best { index: b.index + t * task, ..b })
        })
        .reduce_with(|a, b| if argmax_better(b.utility as f32, b.index, a.utility as f32, a.index) { b } else { a })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f32, b: f64) -> f64 {
        (a as f64 - b).abs() / b.abs().max(1e-30)
    }

    #[test]
    fn polynomial_exp_ln_sincos_are_accurate() {
        let mut worst = [0.0f64; 5];
        for i in 0..200_000 {
            let x = -87.0 + 175.0 * i as f64 / 200_000.0;
            let xf = x as f32;
            worst[0] = worst[0].max(rel(exp_f32(xf), (xf as f64).exp()));
            let y = (1e-30f64).max(10f64.powf(-30.0 + 60.0 * i as f64 / 200_000.0)) as f32;
            worst[1] = worst[1].max((ln_f32(y) as f64 - (y as f64).ln()).abs() / (y as f64).ln().abs().max(1.0));
            let a = (std::f64::consts::TAU * i as f64 / 200_000.0) as f32;
            let (s, c) = sin_cos_f32(a);
            worst[2] = worst[2].max((s as f64 - (a as f64).sin()).abs().max((c as f64 - (a as f64).cos()).abs()));
            let m = (-3.0 + 6.0 * i as f64 / 200_000.0) as f32;
            worst[3] = worst[3].max(rel(expm1_f32(m), (m as f64).exp_m1()));
            let p = (i as f64 * 1e-4) as f32;
            if p > 0.0 {
                worst[4] = worst[4].max(rel(log1p_f32(p), (p as f64).ln_1p()));
            }
        }
        assert!(worst[0] < 5e-7, "exp: worst relative error {:e}", worst[0]);
        assert!(worst[1] < 5e-7, "ln: worst error {:e}", worst[1]);
        assert!(worst[2] < 5e-7, "sin/cos: worst absolute error {:e}", worst[2]);
        assert!(worst[3] < 1e-6, "expm1: worst relative error {:e}", worst[3]);
        assert!(worst[4] < 1e-6, "log1p: worst relative error {:e}", worst[4]);
        for i in 0..20_000 {
            let x: F = std::array::from_fn(|l| -100.0 + 190.0 * (i * LANES + l) as f32 / (20_000 * LANES) as f32);
            let lanes = exp_lanes(&x);
            for l in 0..LANES {
                assert_eq!(lanes[l].to_bits(), exp_f32(x[l]).to_bits(), "exp_lanes({}) differs from exp_f32", x[l]);
            }
        }
        assert_eq!(exp_f32(-100.0), 0.0);
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(log1p_f32(1e-12), 1e-12);
    }

    #[test]
    fn yaw_wraps_into_one_turn() {
        for y in [-1e4, -7.0, -0.0, 0.0, 3.0, std::f64::consts::TAU, 1e4] {
            let w = wrap_yaw(y);
            assert!((0.0..std::f64::consts::TAU).contains(&w), "{y} -> {w}");
            assert!(((w - y) / std::f64::consts::TAU - ((w - y) / std::f64::consts::TAU).round()).abs() < 1e-9);
        }
    }

    #[test]
    fn argmax_prefers_the_lowest_index_and_skips_nan() {
        let b = argmax_reduce(&[1.0, f32::NAN, 3.0, 3.0, -1.0]).unwrap();
        assert_eq!((b.index, b.utility), (2, 3.0));
        assert!(argmax_reduce(&[f32::NAN]).is_none());
        assert!(argmax_reduce(&[]).is_none());
    }
}
