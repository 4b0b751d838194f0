//! The CPU lane types: a block of `LANES` items (cells or candidates) as one `f32` per lane, their
//! positions as struct-of-arrays, and the block sizes of the parallel tasks.

use crate::eval::packing::{PackedScene, split};
use crate::scene::Viewpoint;

/// Items (cells or candidates) per block: one AVX-512 register of `f32`, two of AVX2
/// (BENCHMARKS.md#16-lane-blocks-and-a-run-time-instruction-set-choice).
pub(super) const LANES: usize = 16;
/// Blocks per parallel task.
pub(super) const BLOCKS_PER_TASK: usize = 64;

/// A block of lanes.
pub(super) type F = [f32; LANES];

/// Positions of a block of items (struct of arrays).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Lanes {
    pub x: F,
    pub y: F,
    pub z: F,
}

/// Sets lane `l` of the double-`f32` points `q + q_lo` to the position `p` (relative to the
/// scene's origin).
#[inline(always)]
pub(super) fn set_point(q: &mut Lanes, q_lo: &mut Lanes, l: usize, p: [f64; 3]) {
    (q.x[l], q_lo.x[l]) = split(p[0]);
    (q.y[l], q_lo.y[l]) = split(p[1]);
    (q.z[l], q_lo.z[l]) = split(p[2]);
}

/// Twin of `candidates_points`: the positions of a block of candidates relative to the scene's origin, as double-`f32`
/// (hi, lo) lanes (the tail repeats the last candidate).
#[inline(always)]
pub(super) fn candidate_lanes(scene: &PackedScene, cands: &[Viewpoint]) -> (Lanes, Lanes) {
    let (mut q, mut q_lo) = (Lanes::default(), Lanes::default());
    let o = &scene.origin;
    for l in 0..LANES {
        let p = &cands[l.min(cands.len() - 1)].position;
        set_point(&mut q, &mut q_lo, l, [p.x - o.x, p.y - o.y, p.z - o.z]);
    }
    (q, q_lo)
}
