//! Splitting work to fit the device: chunks whose inputs and outputs fit one binding, dispatched
//! in two dimensions past the per-dimension workgroup limit, and run one after the other.

use super::GpuContext;
use super::pipelines::Kernel;
use super::slots::Slot;
use super::timing::Phase;
use crate::error::{PermapError, Result};
use crate::eval::bigvec;
use crate::eval::layout::{Candidate, Params, SELECT_REDUCE, UTILITY_ITEMS_PER_WORKGROUP, WORKGROUP_SIZE};

/// The visibility pairs' pass of a chunk: its params (`n_items` the pairs) and pairs.
#[derive(Clone, Copy, Debug)]
pub(super) struct VisibilityPass {
    pub(super) params: Params,
    pub(super) pairs: u64,
}

impl GpuContext {
    pub(super) fn check_binding(&self, what: &str, bytes: u64) -> Result<()> {
        if bytes > self.max_binding {
            return Err(PermapError::DoesNotFit(format!(
                "{what} takes {bytes} bytes, more than the storage-buffer binding limit of {} bytes; it cannot be split",
                self.max_binding
            )));
        }
        Ok(())
    }

    /// The dispatch size of `which` for `items` items (several per invocation): (x, y) workgroups.
    pub(super) fn dispatch_size(&self, which: Kernel, params: &Params, items: u64) -> (u32, u32) {
        let per_group = (WORKGROUP_SIZE * which.points_per_invocation()) as u64;
        // The grid kernel's workgroups are blocks of cells (eval::blocks::chunk_blocks).
        let groups = if which == Kernel::PsiGrid { params.n_blocks as u64 } else { items.div_ceil(per_group) }.max(1);
        let max = self.max_groups as u64;
        if groups <= max { (groups as u32, 1) } else { (max as u32, groups.div_ceil(max) as u32) }
    }

    /// The most items per chunk: each output (and input) of a chunk fits one binding, and a chunk
    /// fits one 2D dispatch and u32 indices.
    pub(super) fn chunk_items(&self, bytes_per_item: &[(u64, &str)]) -> Result<u64> {
        // Every kernel covers at least UTILITY_ITEMS_PER_WORKGROUP items per workgroup.
        let mut n = (self.max_groups as u64).pow(2) * UTILITY_ITEMS_PER_WORKGROUP as u64;
        n = n.min(u32::MAX as u64 / 2);
        for &(b, what) in bytes_per_item {
            self.check_binding(what, b)?;
            n = n.min(self.max_binding / b);
        }
        Ok(n.max(1))
    }

    /// Encodes one dispatch of `pipeline` over `items` items with `params` (groups filled in).
    pub(super) fn dispatch(&mut self, encoder: &mut wgpu::CommandEncoder, which: Kernel, mut params: Params, items: u64) {
        let (gx, gy) = self.dispatch_size(which, &params, items);
        params.groups_x = gx;
        self.queue.write_buffer(self.buffer(Slot::Params), 0, bytemuck::bytes_of(&params));
        self.bind_group();
        let (v, p) = (self.variant as usize, self.kernel_set());
        let (task, dims) = (params.task.min(1) as usize, (params.dims.clamp(2, 3) - 2) as usize);
        let grid_slot = if params.selection == SELECT_REDUCE { 1 + params.reduction.min(2) as usize } else { 0 };
        if which == Kernel::PsiGrid && self.pipelines[v][p].as_ref().expect("built").psi_grid[dims][grid_slot].is_none() {
            let built = self.kernels().grid_pipeline(params.selection, params.reduction, dims as u32 + 2);
            self.pipelines[v][p].as_mut().expect("built").psi_grid[dims][grid_slot] = Some(built);
            self.pipeline_sets_built += 1;
        }
        if which == Kernel::PsiCandidates && self.pipelines[v][p].as_ref().expect("built").psi_candidates[dims].is_none() {
            let built = self.kernels().psi_candidates_pipeline(dims as u32 + 2);
            self.pipelines[v][p].as_mut().expect("built").psi_candidates[dims] = Some(built);
            self.pipeline_sets_built += 1;
        }
        if which == Kernel::VisibilityPairs && self.pipelines[v][p].as_ref().expect("built").visibility_pairs[dims].is_none() {
            let built = self.kernels().visibility_pairs_pipeline(dims as u32 + 2);
            self.pipelines[v][p].as_mut().expect("built").visibility_pairs[dims] = Some(built);
            self.pipeline_sets_built += 1;
        }
        if which == Kernel::Utility && self.pipelines[v][p].as_ref().expect("built").utility[task][dims].is_none() {
            let built = self.kernels().utility_pipelines(task as u32, dims as u32 + 2);
            self.pipelines[v][p].as_mut().expect("built").utility[task][dims] = Some(built);
            self.pipeline_sets_built += 1;
        }
        let bg = self.bind_groups[v].as_ref().expect("bind group");
        let pipelines = self.pipelines[v][p].as_ref().expect("pipelines built with the bind group");
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
        let pipeline = match which {
            Kernel::PsiGrid => pipelines.psi_grid[dims][grid_slot].as_ref().expect("built"),
            Kernel::PsiCandidates => pipelines.psi_candidates[dims].as_ref().expect("built"),
            Kernel::VisibilityPairs => pipelines.visibility_pairs[dims].as_ref().expect("built"),
            Kernel::Utility => &pipelines.utility[task][dims].as_ref().expect("built").0,
        };
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bg, &[]);
        pass.dispatch_workgroups(gx, gy, 1);
        if which == Kernel::Utility {
            pass.set_pipeline(&pipelines.utility[task][dims].as_ref().expect("built").1);
            pass.dispatch_workgroups(1, 1, 1);
        }
    }

    /// Dispatches one chunk of `n` items and its visibility pairs' pass, if any (after the kernel
    /// for ln Ψ, before it for the utility), with `readback = Some((at, bytes))` copying the first
    /// `bytes` of its output to `at` in the readback buffer, submits it and marks the kernels'
    /// time. Each pass is its own submission: the params buffer is written before each.
    pub(super) fn run_chunk(
        &mut self,
        which: Kernel,
        params: Params,
        n: u64,
        visibility: Option<VisibilityPass>,
        readback: Option<(u64, u64)>,
    ) -> Result<()> {
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let before = visibility.filter(|v| v.params.vis_offset != 0);
        if let Some(v) = before {
            // The utility's h: zero where no pair is listed.
            let at = v.params.vis_offset as u64 * 4;
            encoder.clear_buffer(self.buffer(Slot::Output), at, Some(n * v.params.n_targets as u64 * 4));
            self.dispatch(&mut encoder, Kernel::VisibilityPairs, v.params, v.pairs);
            self.queue.submit([encoder.finish()]);
            encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        }
        self.dispatch(&mut encoder, which, params, n);
        if let Some(v) = visibility.filter(|v| v.params.vis_offset == 0) {
            self.queue.submit([encoder.finish()]);
            encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            self.dispatch(&mut encoder, Kernel::VisibilityPairs, v.params, v.pairs);
        }
        if let Some((at, bytes)) = readback {
            encoder.copy_buffer_to_buffer(self.buffer(Slot::Output), 0, self.buffer(Slot::Readback), at, bytes);
        }
        self.queue.submit([encoder.finish()]);
        self.clock_mark(Phase::Kernels)
    }

    /// Runs `which` over `total` items in chunks of at most `chunk` items, `out_per_item` f32
    /// outputs each, and reads every output back into `out` (which then holds just them).
    /// `prepare(ctx, start, most)` picks the length of the chunk from `start` (at most `most`, at
    /// least 1), uploads its inputs, and returns the length, the chunk's params and the
    /// visibility pairs' pass, if any (see [`GpuContext::run_chunk`]). With
    /// `permuted`, the kernel writes each chunk's rows in its own order and `prepare` sets, for
    /// each of the chunk's items, the row of that order it lands in (`output_rows`, over the
    /// whole request), by which the rows are put back in the request's order
    /// (`out` keeps its memory: a caller that passes the same vector again touches no new pages).
    pub(super) fn run_chunked(
        &mut self,
        which: Kernel,
        (total, chunk, out_per_item): (u64, u64, u64),
        permuted: bool,
        out: &mut Vec<f32>,
        mut prepare: impl FnMut(&mut GpuContext, u64, u64) -> Result<(u64, Params, Option<VisibilityPass>)>,
    ) -> Result<()> {
        let chunk_bytes = chunk * out_per_item * 4;
        let total_bytes = total * out_per_item * 4;
        // The readback buffer holds a whole number of chunks, at most 256 MiB (or one chunk); a
        // mapped output buffer is read after each chunk instead.
        let per_round = if self.mapped { 1 } else { ((256u64 << 20) / chunk_bytes.max(1)).max(1) };
        let rb_bytes = (per_round * chunk_bytes).min(total_bytes.next_multiple_of(4)).min(self.max_buffer);
        let per_round = (rb_bytes / chunk_bytes.max(1)).max(1);
        self.ensure(Slot::Output, chunk_bytes)?;
        if !self.mapped {
            self.ensure(Slot::Readback, rb_bytes)?;
        }
        let values = (total * out_per_item) as usize;
        if permuted {
            bigvec::resize_f32(out, values);
        } else if out.capacity() < values {
            *out = bigvec::with_capacity_f32(values);
        } else {
            out.clear();
        }
        self.output_rows.clear();
        let mut start = 0;
        while start < total {
            let (round_start, mut rb_used) = (start, 0);
            for _ in 0..per_round {
                if start >= total {
                    break;
                }
                let (n, params, then) = prepare(self, start, chunk.min(total - start))?;
                self.clock_mark(Phase::Upload)?;
                let bytes = n * out_per_item * 4;
                self.run_chunk(which, params, n, then, (!self.mapped).then_some((rb_used, bytes)))?;
                rb_used += bytes;
                start += n;
            }
            let slot = if self.mapped { Slot::Output } else { Slot::Readback };
            if permuted {
                let (first, rows) = (round_start as usize, (start - round_start) as usize);
                assert_eq!(self.output_rows.len(), start as usize, "prepare gives every item its row");
                self.read_back_rows(slot, first, rows, out_per_item as usize, out)?;
            } else {
                self.read_back(slot, rb_used, out)?;
            }
            self.clock_mark(Phase::Readback)?;
        }
        Ok(())
    }

    pub(super) fn candidate_chunk(&mut self, n_cands: u64, outputs_per_candidate: u64) -> Result<u64> {
        let mut sizes = vec![(size_of::<Candidate>() as u64, "one candidate"), (4, "one candidate's pitch")];
        if outputs_per_candidate > 0 {
            sizes.push((outputs_per_candidate * 4, "one candidate's outputs (one ln Ψ per target)"));
        }
        let chunk = self.chunk_items(&sizes)?.min(n_cands.max(1));
        // (The side input, pitches and reach masks, is sized by upload_candidates.)
        self.ensure(Slot::Candidates, chunk * size_of::<Candidate>() as u64)?;
        Ok(chunk)
    }
}
