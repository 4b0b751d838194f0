//! The utility on the GPU: every candidate's, or only the best one's through the argmax
//! reduction, in a coherent order of the candidates.

use super::GpuContext;
use super::chunking::VisibilityPass;
use super::pipelines::Kernel;
use super::slots::Slot;
use super::timing::Phase;
use crate::error::{PermapError, Result};
use crate::eval::bigvec;
use crate::eval::layout::{ArgmaxPartial, Params, UTILITY_ITEMS_PER_WORKGROUP, task_code};
use crate::eval::packing::PackedScene;
use crate::eval::visible_pairs::{list_pairs, views_by_row};
use crate::scene::Viewpoint;
use crate::vocab::{Best, Task, better};

impl GpuContext {
    /// The utility of every candidate (and, through [`GpuContext::best`], its argmax).
    pub fn utilities(&mut self, scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Result<Vec<f32>> {
        Ok(self.utility_run(scene, cands, task, true)?.0)
    }

    /// The candidate with the largest utility (ties: the lowest index); only the winner of each
    /// chunk comes back from the device.
    pub fn best(&mut self, scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Result<Best> {
        self.utility_run(scene, cands, task, false)?.1.ok_or_else(crate::vocab::best::no_finite_utility)
    }

    pub(super) fn utility_run(
        &mut self,
        scene: &PackedScene,
        cands: &[Viewpoint],
        task: Task,
        write_all: bool,
    ) -> Result<(Vec<f32>, Option<Best>)> {
        let total = cands.len() as u64;
        if total == 0 {
            return Ok((Vec::new(), None));
        }
        self.clock_start();
        self.upload_scene(scene)?;
        // With a map, each candidate's h of every target follows the utilities in the output
        // (from word `chunk`), written by the visibility pairs' pass, whose pairs follow the masks
        // in the side input.
        let n_targets = scene.targets.len() as u64;
        let with_map = scene.map.is_some();
        if let Some(map) = &scene.map {
            self.check_pair_loops(map, scene.dims)?;
        }
        let outputs = if with_map { 1 + n_targets } else { write_all as u64 };
        let mut chunk = self.candidate_chunk(total, outputs)?;
        if with_map {
            // A pitch and up to a pair a target per candidate in the side input.
            chunk = chunk.min((self.max_binding / (4 + 4 * n_targets)).max(1));
        }
        // Partials: one per workgroup of a chunk, then one result slot per chunk.
        let n_chunks = total.div_ceil(chunk);
        let groups = chunk.div_ceil(UTILITY_ITEMS_PER_WORKGROUP as u64);
        let partial_bytes = (groups + n_chunks) * size_of::<ArgmaxPartial>() as u64;
        self.check_binding("the argmax partials (one per workgroup and chunk)", partial_bytes)?;
        self.ensure(Slot::Partials, partial_bytes)?;
        self.ensure(
            Slot::Output,
            if with_map {
                chunk * outputs * 4
            } else if write_all {
                chunk * 4
            } else {
                4
            },
        )?;
        let readback = if write_all { total * 4 } else { 0 } + n_chunks * 8;
        let rb_bytes = readback.min(self.max_buffer);
        if rb_bytes < readback {
            return Err(PermapError::DoesNotFit(format!("{total} utilities exceed the adapter's maximum buffer size")));
        }
        self.ensure(Slot::Readback, rb_bytes)?;
        // A coherent order (similar views side by side): the kernel's per-target branch then skips
        // the targets no candidate of a SIMD batch (warp) sees. The kernel reports request indices.
        // One chunk on a CPU adapter: the sort writes straight into the mapped candidate buffer,
        // with each candidate's slot and the workgroups' balls; otherwise into host memory, then
        // chunk by chunk into the buffers.
        let mut scratch = std::mem::take(&mut self.scratch);
        let group = UTILITY_ITEMS_PER_WORKGROUP as usize;
        let direct = chunk >= total && self.mapped_is_host_memory;
        let mut rows = std::mem::take(&mut self.output_rows);
        let mut balls = Vec::new();
        if direct {
            scratch.packed.clear();
            rows.resize(cands.len(), 0);
            self.write_candidates_with(cands.len(), |slots| {
                balls = scene.candidates_coherent_into(cands, slots, Some(&mut rows), Some(group), &mut scratch);
            })?;
        } else {
            scene.candidates_coherent(cands, &mut scratch);
        }
        self.clock_mark(Phase::Pack)?;
        let (packed, pitches): (_, &[u8]) = (&scratch.packed, bytemuck::cast_slice(&scratch.pitches));
        let base = Params { task: task_code(task), write_all: write_all as u32, ..scene.params };
        let mut masks = std::mem::take(&mut self.reach_masks);
        let mut pairs = std::mem::take(&mut self.visibility_pairs);
        let mut start = 0;
        let mut chunk_index = 0;
        while start < total {
            let n = chunk.min(total - start);
            let (s, e) = (start as usize, (start + n) as usize);
            // The side input: the chunk's pitches (3D), then its workgroups' reach masks.
            let chunk_pitches: &[u8] = if pitches.is_empty() { &[] } else { &pitches[s * 4..e * 4] };
            pairs.clear();
            if direct {
                masks.fill_balls(scene, balls.len(), |g| balls[g], None);
                if with_map {
                    let views = views_by_row(n as usize, cands.iter().zip(&rows).map(|(c, &r)| (r as usize, c)));
                    list_pairs(scene, &views, true, &mut pairs);
                }
            } else {
                masks.fill(scene, n as usize, |i| packed[s + i].relative_position(), group);
                if with_map {
                    let views =
                        views_by_row(n as usize, packed[s..e].iter().enumerate().map(|(j, p)| (j, &cands[p.index as usize])));
                    list_pairs(scene, &views, true, &mut pairs);
                }
            }
            self.check_loop_iterations(&masks, scene, false)?;
            self.clock_mark(Phase::Pack)?;
            let side = [chunk_pitches, bytemuck::cast_slice(&masks.words), bytemuck::cast_slice(&pairs)];
            if with_map {
                // Room for every pair at once, so that the side buffer does not grow from call to call.
                let most = (chunk_pitches.len() + masks.words.len() * 4) as u64 + n * n_targets * 4;
                self.ensure(Slot::Side, most.min(self.max_binding))?;
            }
            if direct {
                self.upload_side(&side)?;
            } else {
                self.upload_candidates(&packed[s..e], &side)?;
            }
            self.clock_mark(Phase::Upload)?;
            let params = Params {
                n_items: n as u32,
                item_offset: start as u32,
                partial_offset: (groups + chunk_index) as u32,
                reach_words: masks.words_per_target as u32,
                mask_offset: (chunk_pitches.len() / 4) as u32,
                vis_offset: if with_map { chunk as u32 } else { 0 },
                ..base
            };
            let visibility = with_map.then(|| VisibilityPass {
                params: Params {
                    n_items: pairs.len() as u32,
                    mask_offset: (chunk_pitches.len() / 4 + masks.words.len()) as u32,
                    ..params
                },
                pairs: pairs.len() as u64,
            });
            self.run_chunk(Kernel::Utility, params, n, visibility, write_all.then_some((start * 4, n * 4)))?;
            start += n;
            chunk_index += 1;
        }
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let results_at = if write_all { total * 4 } else { 0 };
        encoder.copy_buffer_to_buffer(
            self.buffer(Slot::Partials),
            groups * 8,
            self.buffer(Slot::Readback),
            results_at,
            n_chunks * 8,
        );
        self.queue.submit([encoder.finish()]);
        let mut words: Vec<u32> = Vec::new();
        self.read_back(Slot::Readback, rb_bytes, &mut words)?;
        self.clock_mark(Phase::Readback)?;
        // The utilities come back in the coherent order: put each at its request index.
        let mut utilities = bigvec::zeroed_f32(if write_all { total as usize } else { 0 });
        if direct {
            for (i, u) in utilities.iter_mut().enumerate() {
                *u = f32::from_bits(words[rows[i] as usize]);
            }
        } else {
            for (j, &w) in words[..utilities.len()].iter().enumerate() {
                utilities[packed[j].index as usize] = f32::from_bits(w);
            }
        }
        let results: &[ArgmaxPartial] = bytemuck::cast_slice(&words[results_at as usize / 4..]);
        let mut best: Option<Best> = None;
        for r in results {
            let v = r.value as f64;
            // Ties: the lowest request index (the chunks are in the coherent order).
            let better = |b: Best| better(r.value, r.index as usize, b.utility as f32, b.index);
            if r.index != u32::MAX && best.is_none_or(better) {
                best = Some(Best { index: r.index as usize, utility: v });
            }
        }
        self.scratch = scratch;
        self.reach_masks = masks;
        self.visibility_pairs = pairs;
        self.output_rows = rows;
        Ok((utilities, best))
    }
}
