//! ln Ψ on the GPU: of (candidate, target) pairs in tiles of nearby candidates, and over dense
//! grids by blocks of cells, each workgroup visiting only the factors its reach masks mark.

use super::GpuContext;
use super::chunking::VisibilityPass;
use super::pipelines::Kernel;
use super::slots::Slot;
use super::timing::Phase;
use crate::error::{PermapError, Result};
use crate::eval::blocks::chunk_blocks;
use crate::eval::culling::ReachMasks;
use crate::eval::layout::{PSI_ITEMS_PER_WORKGROUP, Params};
use crate::eval::packing::PackedScene;
use crate::eval::visible_pairs::{list_pairs, views_by_row};
use crate::scene::{Grid, Viewpoint};
use crate::vocab::TargetSelection;

impl GpuContext {
    /// the grid's ln Ψ into `values`, which then holds just those values (empty
    /// after an error) and keeps its memory between calls.
    pub fn log_psi_grid_into(
        &mut self,
        scene: &PackedScene,
        grid: &Grid,
        sel: TargetSelection,
        values: &mut Vec<f32>,
    ) -> Result<()> {
        values.clear();
        sel.check(scene.targets.len())?;
        let total = grid.cell_count() as u64;
        if total > u32::MAX as u64 {
            return Err(PermapError::DoesNotFit(format!("a grid of {total} cells exceeds the 2^32 cells one request can index")));
        }
        self.clock_start();
        self.upload_scene(scene)?;
        let chunk = self.chunk_items(&[(4, "one grid cell's value")])?;
        let base = scene.grid_params(grid, sel);
        let only_target = match sel {
            TargetSelection::Target(k) => Some(k),
            TargetSelection::Reduce(_) => None,
        };
        // A chunk's workgroups are the blocks its cells touch: as many cells as fit one dispatch,
        // with masks that fit one binding.
        let mask_bytes = ReachMasks::layout(scene).1 as u64 * 4;
        let most_blocks = (self.max_groups as u64).pow(2).min((self.max_binding / mask_bytes).max(1));
        let mut masks = std::mem::take(&mut self.reach_masks);
        let run = self.run_chunked(Kernel::PsiGrid, (total, chunk, 1), false, values, |ctx, start, most| {
            let blocks = |n: u64| {
                let (first, counts) = chunk_blocks(&base, start, n);
                (first, counts, counts.iter().map(|&c| c as u64).product::<u64>())
            };
            // The longest chunk whose blocks fit (they grow with its length; one cell is one block).
            let (mut fits, mut over) = (1, most + 1);
            while over - fits > 1 {
                let mid = fits + (over - fits) / 2;
                if blocks(mid).2 <= most_blocks { fits = mid } else { over = mid }
            }
            let (block_first, block_counts, n_blocks) = blocks(fits);
            // Workgroup g's block, x fastest (as psi_grid.wgsl numbers them).
            let [cx, cy, _] = block_counts;
            let block = |g: usize| {
                let g = g as u32;
                [block_first[0] + g % cx, block_first[1] + (g / cx) % cy, block_first[2] + g / (cx * cy)]
            };
            masks.fill_balls(scene, n_blocks as usize, |g| base.block_ball(block(g)), only_target);
            ctx.check_loop_iterations(&masks, scene, true)?;
            ctx.clock_mark(Phase::Pack)?;
            ctx.upload_side(&[bytemuck::cast_slice(&masks.words)])?;
            let params = Params {
                n_items: fits as u32,
                item_offset: start as u32,
                block_first,
                block_counts,
                n_blocks: n_blocks as u32,
                reach_words: masks.words_per_target as u32,
                ..base
            };
            Ok((fits, params, None))
        });
        self.reach_masks = masks;
        if run.is_err() {
            // Nothing half-written.
            values.clear();
        }
        run
    }

    /// ln Ψ of the candidates into `out`, which then holds just those values (empty
    /// after an error) and keeps its memory between calls.
    pub fn log_psi_candidates_into(&mut self, scene: &PackedScene, cands: &[Viewpoint], out: &mut Vec<f32>) -> Result<()> {
        out.clear();
        let n_targets = scene.targets.len() as u64;
        let total = cands.len() as u64;
        if total == 0 || n_targets == 0 {
            return Ok(());
        }
        self.clock_start();
        self.upload_scene(scene)?;
        let chunk = self.candidate_chunk(total, n_targets)?;
        self.clock_mark(Phase::Upload)?;
        let base = scene.params;
        // Each chunk (consecutive request indices) sorted into tiles of nearby candidates; the
        // kernel writes the chunk's rows in that order, and the readback puts each row back at
        // its candidate's place in the request.
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut masks = std::mem::take(&mut self.reach_masks);
        let group = PSI_ITEMS_PER_WORKGROUP as usize;
        if let Some(map) = &scene.map {
            self.check_pair_loops(map, scene.dims)?;
        }
        let mut pairs = std::mem::take(&mut self.visibility_pairs);
        let run = self.run_chunked(Kernel::PsiCandidates, (total, chunk, n_targets), true, out, |ctx, start, most| {
            let mut n = most;
            loop {
                let (s, e) = (start as usize, (start + n) as usize);
                let mut rows = std::mem::take(&mut ctx.output_rows);
                rows.resize(e, 0);
                let mut balls = Vec::new();
                ctx.write_candidates_with(e - s, |slots| {
                    balls = scene.candidates_tiled(&cands[s..e], s, slots, &mut rows[s..e], group, &mut scratch);
                })?;
                masks.fill_balls(scene, balls.len(), |g| balls[g], None);
                pairs.clear();
                if scene.map.is_some() {
                    let views =
                        views_by_row(n as usize, cands[s..e].iter().zip(&rows[s..e]).map(|(c, &r)| ((r as usize - s), c)));
                    list_pairs(scene, &views, false, &mut pairs);
                }
                ctx.output_rows = rows;
                // The side input holds the masks and then the pairs: a chunk halves until they fit.
                if (masks.words.len() + pairs.len()) as u64 * 4 > ctx.max_binding && n > 1 {
                    n = n.div_ceil(2);
                    continue;
                }
                break;
            }
            ctx.check_loop_iterations(&masks, scene, false)?;
            ctx.clock_mark(Phase::Pack)?;
            if scene.map.is_some() {
                // Room for every pair at once, so that the side buffer does not grow with the
                // share of pairs in range from call to call.
                let most = (masks.words.len() as u64 + n * n_targets) * 4;
                ctx.ensure(Slot::Side, most.min(ctx.max_binding))?;
            }
            ctx.upload_side(&[bytemuck::cast_slice(&masks.words), bytemuck::cast_slice(&pairs)])?;
            let params = Params { n_items: n as u32, reach_words: masks.words_per_target as u32, ..base };
            let then = (!pairs.is_empty()).then_some(VisibilityPass {
                params: Params { n_items: pairs.len() as u32, mask_offset: masks.words.len() as u32, vis_offset: 0, ..params },
                pairs: pairs.len() as u64,
            });
            Ok((n, params, then))
        });
        self.visibility_pairs = pairs;
        self.scratch = scratch;
        self.reach_masks = masks;
        if run.is_err() {
            // Nothing half-written.
            out.clear();
        }
        run
    }
}
