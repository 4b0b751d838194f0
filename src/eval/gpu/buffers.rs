//! The cached buffers, and the transfers through them: the scene upload, mapping, staging, and
//! the readback of results (gathered into the request's order where the kernel permuted them).

use std::sync::mpsc;

use super::GpuContext;
use super::pipelines::Variant;
use super::shaders::Profiles;
use super::slots::{MIN_BUFFER_BYTES, Slot};
use crate::error::{PermapError, Result};
use crate::eval::layout::{Candidate, MapParams, Params};
use crate::eval::packing::PackedScene;
use crate::eval::scatter::DisjointSlots;

/// Loop iterations one invocation may take on a software adapter: lavapipe (Mesa's llvmpipe) ends
/// all of a shader's loops after 65 535 iterations in all (`LP_MAX_TGSI_LOOP_ITERATIONS`), which
/// would cut the factor loops and the visibility rays short; the rest is left to the kernels'
/// other loops.
pub(super) const SOFTWARE_LOOP_ITERATIONS: u64 = 60_000;

impl GpuContext {
    /// Refuses masks whose visits a software adapter would cut short (see
    /// [`SOFTWARE_LOOP_ITERATIONS`]): the factor visits and, where the kernel casts the visibility
    /// rays itself (`rays_in_kernel`, 8 points an invocation), those rays' traversal steps.
    pub(super) fn check_loop_iterations(
        &self,
        masks: &crate::eval::culling::ReachMasks,
        scene: &PackedScene,
        rays_in_kernel: bool,
    ) -> Result<()> {
        if !self.is_software() {
            return Ok(());
        }
        let pair = match &scene.map {
            Some(map) if rays_in_kernel => crate::eval::visible_pairs::pair_loop_bound(map, scene.dims),
            _ => 0,
        };
        let most = masks.most_iterations(8, pair);
        if most > SOFTWARE_LOOP_ITERATIONS {
            let what = if pair > 0 {
                format!("visits factors and casts visibility rays for up to {most} loop iterations")
            } else {
                format!("visits up to {most} factors (previous poses and parabolas)")
            };
            return Err(PermapError::DoesNotFit(format!(
                "an invocation of a workgroup {what}, and this software adapter (lavapipe) ends a shader's loops after \
                 65 535 iterations; the fast CPU path has no such limit"
            )));
        }
        Ok(())
    }

    /// Refuses the visibility pairs' pass where a software adapter would cut its loops short
    /// (see [`SOFTWARE_LOOP_ITERATIONS`] and [`crate::eval::visible_pairs::pair_loop_bound`]).
    pub(super) fn check_pair_loops(&self, map: &crate::eval::packing::PackedMap, dims: usize) -> Result<()> {
        let bound = crate::eval::visible_pairs::pair_loop_bound(map, dims);
        if self.is_software() && bound > SOFTWARE_LOOP_ITERATIONS {
            return Err(PermapError::DoesNotFit(format!(
                "the visibility factor's {} rays of up to {:.0} cells may take {bound} traversal steps per (viewpoint, \
                 target), and this software adapter (lavapipe) ends a shader's loops after 65 535 iterations; the fast \
                 CPU path has no such limit",
                map.params.rays,
                map.params.range_cells + map.largest_radius()
            )));
        }
        Ok(())
    }

    /// Makes the buffer of `slot` at least `bytes` long (growing it only when needed).
    pub(super) fn ensure(&mut self, slot: Slot, bytes: u64) -> Result<()> {
        let bytes = bytes.max(MIN_BUFFER_BYTES).next_multiple_of(16);
        if let Some(b) = &self.buffers[slot as usize]
            && b.size() >= bytes
        {
            return Ok(());
        }
        if bytes > self.max_buffer {
            return Err(PermapError::DoesNotFit(format!(
                "a {slot:?} buffer of {bytes} bytes exceeds the adapter's maximum buffer size of {} bytes",
                self.max_buffer
            )));
        }
        self.buffers[slot as usize] = Some(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(&format!("{slot:?}")),
            size: bytes,
            usage: slot.usage(self.mapped),
            mapped_at_creation: false,
        }));
        self.buffers_created += 1;
        if slot != Slot::Readback && slot != Slot::Staging {
            self.bind_groups = [None, None];
        }
        Ok(())
    }

    pub(super) fn buffer(&self, slot: Slot) -> &wgpu::Buffer {
        self.buffers[slot as usize].as_ref().expect("buffer ensured before use")
    }

    /// Uploads the scene arrays (and makes sure every bound buffer exists).
    pub(super) fn upload_scene(&mut self, scene: &PackedScene) -> Result<()> {
        let arrays: [(Slot, &[u8], &str); 4] = [
            (Slot::Targets, bytemuck::cast_slice(&scene.targets), "the scene's targets"),
            (Slot::Parabolas, bytemuck::cast_slice(&scene.parabolas), "the scene's parabolas (targets x (occluders + lights))"),
            (Slot::Poses, bytemuck::cast_slice(&scene.poses), "the scene's previous poses"),
            (Slot::Classes, bytemuck::cast_slice(&scene.classes), "the targets' class beliefs"),
        ];
        let fits_uniform = self.uniform_capacity.is_some_and(|c| {
            scene.targets.len() <= c.targets as usize
                && scene.parabolas.len() <= c.parabolas as usize
                && scene.poses.len() <= c.poses as usize
        });
        self.variant = if fits_uniform { Variant::Uniform } else { Variant::Storage };
        self.profiles = Profiles::of(scene);
        for (slot, bytes, what) in arrays {
            self.check_binding(what, bytes.len() as u64)?;
            // Always large enough for the uniform arrays: switching variants allocates nothing.
            let uniform = self.uniform_capacity.map_or(0, |c| c.bytes(slot));
            self.ensure(slot, (bytes.len() as u64).max(uniform))?;
            if !bytes.is_empty() {
                self.queue.write_buffer(self.buffer(slot), 0, bytes);
            }
        }
        self.ensure(Slot::Params, size_of::<Params>() as u64)?;
        self.upload_map(scene)?;
        for slot in [Slot::Candidates, Slot::Side, Slot::Output, Slot::Partials] {
            self.ensure(slot, MIN_BUFFER_BYTES)?;
        }
        Ok(())
    }

    /// Uploads the visibility factor's map (bindings 9-11; minimal buffers when the scene has none)
    /// and selects the kernels with or without the factor.
    fn upload_map(&mut self, scene: &PackedScene) -> Result<()> {
        self.visibility = scene.map.is_some();
        self.upload_map_texture(scene)?;
        // The clearance field, unless the texture holds it.
        let (params, targets, cells) = match &scene.map {
            Some(m) => {
                let cells = if self.map_texture.in_use { &[][..] } else { bytemuck::cast_slice(&m.clearance[..]) };
                (m.params, bytemuck::cast_slice(&m.targets), cells)
            }
            None => (MapParams::default(), &[][..], &[][..]),
        };
        self.ensure(Slot::MapParams, size_of::<MapParams>() as u64)?;
        self.queue.write_buffer(self.buffer(Slot::MapParams), 0, bytemuck::bytes_of(&params));
        for (slot, bytes, what) in
            [(Slot::MapTargets, targets, "the map's targets"), (Slot::MapCells, cells, "the map's cells (a clearance byte each)")]
        {
            self.check_binding(what, bytes.len() as u64)?;
            self.ensure(slot, bytes.len() as u64)?;
            if !bytes.is_empty() {
                self.queue.write_buffer(self.buffer(slot), 0, bytes);
            }
        }
        Ok(())
    }

    /// Puts the map's clearance field into the texture where it fits one (and the options allow),
    /// growing the texture only when needed.
    fn upload_map_texture(&mut self, scene: &PackedScene) -> Result<()> {
        use crate::eval::layout::MAP_TEXTURE_WIDTH;
        let words = scene.map.as_ref().map_or(&[][..], |m| &m.clearance[..]);
        let rows = (words.len() as u64).div_ceil(MAP_TEXTURE_WIDTH as u64);
        let fits = rows <= self.device.limits().max_texture_dimension_2d as u64;
        self.map_texture.in_use = !words.is_empty() && fits && !self.map_in_buffer;
        if !self.map_texture.in_use {
            return Ok(());
        }
        let size = self.map_texture.texture.size();
        if size.width != MAP_TEXTURE_WIDTH || (size.height as u64) < rows {
            self.map_texture = super::MapTexture::new(&self.device, [MAP_TEXTURE_WIDTH, rows as u32]);
            self.map_texture.in_use = true;
            self.bind_groups = [None, None];
        }
        let mut padded = words.to_vec();
        padded.resize((rows * MAP_TEXTURE_WIDTH as u64) as usize, 0);
        self.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &self.map_texture.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(&padded),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(MAP_TEXTURE_WIDTH * 4),
                rows_per_image: Some(rows as u32),
            },
            wgpu::Extent3d { width: MAP_TEXTURE_WIDTH, height: rows as u32, depth_or_array_layers: 1 },
        );
        Ok(())
    }

    /// Maps the first `bytes` of the buffer of `slot` (the readback buffer, or the output buffer
    /// itself where it is mapped) and appends them to `out` as `T`s.
    pub(super) fn read_back<T: bytemuck::Pod>(&self, slot: Slot, bytes: u64, out: &mut Vec<T>) -> Result<()> {
        if bytes == 0 {
            return Ok(());
        }
        self.with_mapped_read(slot, bytes, |view| out.extend_from_slice(bytemuck::cast_slice(view)))
    }

    /// Maps the first `bytes` of the buffer of `slot` for reading, hands them to `read`, and
    /// unmaps the buffer again whatever happens.
    pub(super) fn with_mapped_read<R>(&self, slot: Slot, bytes: u64, read: impl FnOnce(&[u8]) -> R) -> Result<R> {
        let buffer = self.buffer(slot);
        let slice = buffer.slice(0..bytes);
        self.map(slice, wgpu::MapMode::Read, &format!("{slot:?}"))?;
        let result = slice
            .get_mapped_range()
            .map(|view| read(&view[..]))
            .map_err(|e| PermapError::Gpu(format!("reading the {slot:?} buffer: {e}")));
        buffer.unmap();
        result
    }

    /// Maps the first `bytes` of the buffer of `slot` for writing, hands the view to `write`, and
    /// unmaps the buffer again whatever happens.
    pub(super) fn with_mapped_write<R>(
        &self,
        slot: Slot,
        bytes: u64,
        write: impl FnOnce(&mut wgpu::BufferViewMut) -> Result<R>,
    ) -> Result<R> {
        let buffer = self.buffer(slot);
        let slice = buffer.slice(0..bytes);
        self.map(slice, wgpu::MapMode::Write, &format!("{slot:?}"))?;
        let result = slice
            .get_mapped_range_mut()
            .map_err(|e| PermapError::Gpu(format!("writing the {slot:?} buffer: {e}")))
            .and_then(|mut view| write(&mut view));
        buffer.unmap();
        result
    }

    /// Maps the first `rows · per_row` values of the buffer of `slot` (as [`GpuContext::read_back`]),
    /// rows `first_row ..` of the kernel's order, and fills rows `first_row .. first_row + rows` of
    /// `out` (request order) from them, row `r` from the kernel's row `output_rows[r]`, in
    /// parallel (BENCHMARKS.md#gathered-not-scattered-readback).
    pub(super) fn read_back_rows(
        &mut self,
        slot: Slot,
        first_row: usize,
        rows: usize,
        per_row: usize,
        out: &mut [f32],
    ) -> Result<()> {
        use rayon::prelude::*;
        if rows == 0 || per_row == 0 {
            return Ok(());
        }
        // A mapped output that may be uncached memory is copied out in order first.
        let copy_first = self.mapped && !self.mapped_is_host_memory;
        let mut host = std::mem::take(&mut self.host_values);
        let read = self.with_mapped_read(slot, (rows * per_row * 4) as u64, |view| {
            let mut values: &[f32] = bytemuck::cast_slice(view);
            if copy_first {
                host.clear();
                host.extend_from_slice(values);
                values = &host;
            }
            let from = &self.output_rows[first_row..first_row + rows];
            let out = &mut out[first_row * per_row..(first_row + rows) * per_row];
            out.par_chunks_mut(per_row * 4096).zip(from.par_chunks(4096)).for_each(|(out, from)| {
                for (row, &f) in out.chunks_exact_mut(per_row).zip(from) {
                    let at = (f as usize - first_row) * per_row;
                    row.copy_from_slice(&values[at..at + per_row]);
                }
            });
        });
        self.host_values = host;
        read
    }

    /// Uploads `cands` into the candidate buffer and the `side` parts one after the other (the
    /// chunk's side input: its pitches, then its reach masks) into the side buffer.
    pub(super) fn upload_candidates(&mut self, cands: &[Candidate], side: &[&[u8]]) -> Result<()> {
        self.write_in_order(Slot::Candidates, &[bytemuck::cast_slice(cands)])?;
        self.upload_side(side)
    }

    /// Writes `n` candidates into the candidate buffer through `fill`, which must write every
    /// slot it is given: straight into the mapped buffer where that is host memory, otherwise
    /// into host memory and then in order into the mapped or the staging buffer (scattered writes
    /// into memory that may be write-combined would be slow).
    pub(super) fn write_candidates_with(&mut self, n: usize, fill: impl FnOnce(&mut DisjointSlots<Candidate>)) -> Result<()> {
        let bytes = (n * size_of::<Candidate>()) as u64;
        if bytes == 0 {
            fill(&mut DisjointSlots::new(&mut []));
            return Ok(());
        }
        if !self.mapped_is_host_memory {
            let mut host = std::mem::take(&mut self.host_candidates);
            if host.len() < n {
                host.resize(n, bytemuck::Zeroable::zeroed());
            }
            fill(&mut DisjointSlots::new(&mut host[..n]));
            let written = self.write_in_order(Slot::Candidates, &[bytemuck::cast_slice(&host[..n])]);
            self.host_candidates = host;
            return written;
        }
        self.with_mapped_write(Slot::Candidates, bytes, |view| {
            let ptr = view.slice(..).as_raw_element_ptr().as_ptr().cast::<Candidate>();
            if !ptr.is_aligned() {
                return Err(PermapError::Gpu("the mapped Candidates buffer is not aligned for candidates".into()));
            }
            // SAFETY: the view maps `n` candidates' bytes, aligned (checked), written only through
            // the slots while the view lives.
            fill(&mut unsafe { DisjointSlots::from_raw(ptr, n) });
            Ok(())
        })
    }

    /// Writes `parts` one after the other at the start of the buffer of `slot`, in order: into
    /// the buffer itself where it is mapped, otherwise through the staging buffer.
    pub(super) fn write_in_order(&mut self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
        if self.mapped { self.write_mapped(slot, parts) } else { self.stage(slot, parts) }
    }

    /// Uploads the `side` parts one after the other into the side buffer (sized for them here).
    /// `Queue::write_buffer` is not used: it allocates a new staging buffer for every write
    /// (BENCHMARKS.md#no-queuewrite_buffer-for-large-side-inputs).
    pub(super) fn upload_side(&mut self, side: &[&[u8]]) -> Result<()> {
        let side_bytes = side.iter().map(|p| p.len() as u64).sum::<u64>();
        self.check_binding("a chunk's side input (pitches and reach masks)", side_bytes)?;
        self.ensure(Slot::Side, side_bytes)?;
        self.write_in_order(Slot::Side, side)
    }

    /// Writes `parts` one after the other into the staging buffer this context keeps and copies
    /// them to the start of the buffer of `slot` on the device. Mapping the staging buffer waits
    /// for the device, so the chunks of a request too large for one dispatch do not overlap their
    /// upload with the previous chunk's kernels.
    pub(super) fn stage(&mut self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
        let bytes = parts.iter().map(|p| p.len() as u64).sum::<u64>();
        if bytes == 0 {
            return Ok(());
        }
        self.ensure(Slot::Staging, bytes)?;
        self.write_mapped(Slot::Staging, parts)?;
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        encoder.copy_buffer_to_buffer(self.buffer(Slot::Staging), 0, self.buffer(slot), 0, bytes);
        self.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Writes `parts` one after the other at the start of the buffer of `slot` (mapped for it;
    /// waits until the device is done with the buffer).
    pub(super) fn write_mapped(&self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
        let total: u64 = parts.iter().map(|p| p.len() as u64).sum();
        if total == 0 {
            return Ok(());
        }
        self.with_mapped_write(slot, total, |view| {
            let mut at = 0;
            for bytes in parts {
                view.slice(at..at + bytes.len()).copy_from_slice(bytes);
                at += bytes.len();
            }
            Ok(())
        })
    }

    /// Maps `slice` for `mode` and waits until it is mapped (`which` names the buffer in errors).
    pub(super) fn map(&self, slice: wgpu::BufferSlice<'_>, mode: wgpu::MapMode, which: &str) -> Result<()> {
        let (tx, rx) = mpsc::channel();
        slice.map_async(mode, move |r| {
            let _ = tx.send(r);
        });
        self.wait_idle()?;
        rx.recv()
            .map_err(|_| PermapError::Gpu(format!("the {which} buffer's map callback never ran")))?
            .map_err(|e| PermapError::Gpu(format!("mapping the {which} buffer: {e}")))
    }

    /// Waits until the device has done everything queued.
    pub(super) fn wait_idle(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: self.poll_timeout })
            .map(|_| ())
            .map_err(|e| PermapError::Gpu(format!("waiting for the device: {e}")))
    }
}
