//! The bind group of the current scene-array variant, and the pipelines it feeds, built on first
//! use.

use super::GpuContext;
use super::pipelines::{KernelBuilder, Variant};
use super::shaders::SceneArrays;
use super::slots::Slot;

impl GpuContext {
    /// The scene-array declarations of the current variant.
    pub(super) fn scene_arrays(&self) -> SceneArrays {
        match self.variant {
            Variant::Uniform => self.uniform_capacity.expect("uniform variant").arrays(),
            Variant::Storage => SceneArrays::Storage,
        }
    }

    /// What the current scene's kernels are compiled for.
    pub(super) fn kernels(&self) -> KernelBuilder<'_> {
        KernelBuilder {
            device: &self.device,
            layout: &self.pipeline_layouts[self.variant as usize],
            arrays: self.scene_arrays(),
            profiles: self.profiles,
            visibility: self.visibility,
            map_texture: self.map_texture.in_use,
            checked: self.checked,
        }
    }

    /// The index of the current scene's pipeline set within its variant: its profiles, whether
    /// the visibility factor runs, and whether it reads the clearance texture.
    pub(super) fn kernel_set(&self) -> usize {
        self.profiles as usize + 2 * self.visibility as usize + 4 * self.map_texture.in_use as usize
    }

    /// The bind group of the current variant (its pipelines built if needed).
    pub(super) fn bind_group(&mut self) -> &wgpu::BindGroup {
        let (v, p) = (self.variant as usize, self.kernel_set());
        if self.pipelines[v][p].is_none() {
            self.pipelines[v][p] = Some(self.kernels().pipelines());
            self.pipeline_sets_built += 1;
        }
        if self.bind_groups[v].is_none() {
            let slots = [
                Slot::Params,
                Slot::Targets,
                Slot::Parabolas,
                Slot::Poses,
                Slot::Classes,
                Slot::Candidates,
                Slot::Side,
                Slot::Output,
                Slot::Partials,
                Slot::MapParams,
                Slot::MapTargets,
                Slot::MapCells,
            ];
            // The uniform variant binds exactly its arrays' capacity: a scene buffer may have
            // grown past the uniform-binding limit for an earlier scene of the storage variant.
            let uniform = match self.variant {
                Variant::Uniform => self.uniform_capacity,
                Variant::Storage => None,
            };
            let mut entries: Vec<wgpu::BindGroupEntry> = slots
                .iter()
                .enumerate()
                .map(|(i, &s)| {
                    let size = uniform.map_or(0, |c| c.bytes(s));
                    let resource = match wgpu::BufferSize::new(size) {
                        Some(size) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: self.buffer(s),
                            offset: 0,
                            size: Some(size),
                        }),
                        None => self.buffer(s).as_entire_binding(),
                    };
                    wgpu::BindGroupEntry { binding: i as u32, resource }
                })
                .collect();
            entries
                .push(wgpu::BindGroupEntry { binding: 12, resource: wgpu::BindingResource::TextureView(&self.map_texture.view) });
            let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("permap"),
                layout: &self.layouts[v],
                entries: &entries,
            });
            self.bind_groups[v] = Some(bg);
            self.bind_groups_created += 1;
        }
        self.bind_groups[v].as_ref().expect("just created")
    }
}
