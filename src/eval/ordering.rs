//! The orders candidates reach the kernels in: tiles of nearby candidates for ln Ψ (small
//! workgroup balls, so few factors to visit) and a coherent order for the utility (similar views
//! side by side), each written by one parallel counting sort.

use crate::eval::layout::{Candidate, GPU_POINTS_PER_TILE};
use crate::eval::packing::PackedScene;
use crate::eval::scatter::{DisjointSlots, SortScratch, counting_sort_with};
use crate::eval::tiling::TileGrid;
use crate::geometry::{Ball, EMPTY_BOX, merge_boxes, widen};
use crate::scene::Viewpoint;

impl PackedScene {
    /// Packs `cands`, candidates `first_index..` of a request, into the slots of `out` sorted
    /// into tiles of about [`GPU_POINTS_PER_TILE`] nearby candidates ([`TileGrid`]; tile by tile x
    /// fastest, in request order within a tile), each keeping its request index, and sets
    /// `rows[i]` to `first_index` plus candidate `i`'s slot (its row in the tiled order of the
    /// whole request, whose chunks are consecutive). Returns the ball around each `group`
    /// consecutive slots' positions ([`Candidate::relative_position`]): the GPU's `ln Ψ` visits,
    /// for each workgroup of consecutive candidates, only the factors that reach their ball
    /// ([`crate::eval::culling::ReachMasks`]), and compact tiles keep those balls small. No pitches (`ln Ψ`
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
            let ih = bin(crate::geometry::wrap_yaw(c.yaw), bh);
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

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    /// The tiled packing writes every candidate once, in tiles, with its request index in its slot
    /// and its slot in `rows`, and each group's ball holds the group's positions (the GPU culls by
    /// them).
    #[test]
    fn tiled_candidates_are_a_permutation_with_balls_around_their_groups() {
        let scene = crate::testkit::workloads::standard_scene(3, 3);
        let packed = PackedScene::new(&scene).unwrap();
        for (n, first) in [(0usize, 0usize), (1, 5), (700, 0), (20_000, 1_000)] {
            let cands = crate::testkit::workloads::standard_candidates(&scene, n, 9);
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
