//! Twin of `shaders/psi_grid.wgsl`: ln Ψ over a dense grid, band by band of rows, each tile of
//! cells with only the factors that reach it.

use rayon::prelude::*;

use super::factors::{reduced_log_psi, redundancy_log_psi};
use super::lanes::{LANES, Lanes, set_point};
use crate::eval::bigvec;
use crate::eval::culling::Reach;
use crate::eval::layout::Params;
use crate::eval::packing::PackedScene;
use crate::geometry::Ball;
use crate::scene::Grid;
use crate::vocab::TargetSelection;

/// Twin of the `psi_grid` kernel: ln Ψ at every cell of `grid` (x fastest) for `sel`, into `out`
/// (which then holds just those values and keeps its memory).
pub fn psi_grid_into(scene: &PackedScene, grid: &Grid, sel: TargetSelection, out: &mut Vec<f32>) {
    let params = scene.grid_params(grid, sel);
    let n = grid.cell_count();
    bigvec::resize_f32(out, n);
    let (nx, rows) = (grid.nx, n / grid.nx.max(1));
    let band = TILE_ROWS.min(rows.max(1)) * nx;
    out.par_chunks_mut(band).enumerate().for_each_init(Reach::default, |reach, (t, band_out)| {
        with_dims!(scene, D3, with_best_isa!(psi_grid_band::<D3>(scene, reach, &params, t * TILE_ROWS, band_out)))
    });
}

/// Rows (of x) and columns of the grid tiles that the grid kernel culls the factors for.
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
