//! Twin of `shaders/psi_candidates.wgsl`: ln Ψ_k of every (candidate, target) pair, tile by tile
//! of nearby candidates, each tile with only the factors that reach it.

use rayon::prelude::*;

use super::factors::{redundancy_log_psi, target_log_psi};
use super::lanes::{LANES, Lanes, set_point};
use crate::eval::bigvec;
use crate::eval::culling::Reach;
use crate::eval::packing::PackedScene;
use crate::eval::scatter::DisjointSlots;
use crate::eval::tiling::{TiledPoint, Tiling, ball_around};
use crate::scene::Viewpoint;

/// Twin of the `psi_candidates` kernel: ln Ψ_k(q) for every pair, candidate-major, into `out`
/// (which then holds just those values and keeps its memory). The candidates are evaluated tile by
/// tile ([`Tiling`]), each tile with only the factors that reach it ([`Reach`]).
pub fn psi_candidates_into(scene: &PackedScene, cands: &[Viewpoint], out: &mut Vec<f32>) {
    let nt = scene.targets.len();
    bigvec::resize_f32(out, cands.len() * nt);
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
            // ln Ψ^p: the scene's psi_power scales each target's ln Ψ (MODEL.md).
            let v = target_log_psi::<D3>(scene, reach, &q, &q_lo, k, &red);
            for (l, p) in block.iter().enumerate() {
                // SAFETY: the tiles are disjoint parts of one permutation of the candidates, so
                // each (candidate, target) slot is written by exactly one task, once.
                unsafe { rows.write(p.index as usize * nt + k, v[l] * scene.params.psi_power) };
            }
        }
    }
}
