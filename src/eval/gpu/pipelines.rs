//! The kernels' pipelines, compiled per scene-array variant, profile, task, dimension and grid
//! reduction on first use, and the bind groups that feed them.

use super::shaders::{self, Kernel as KernelKind, Profiles, SceneArrays};
use super::slots::Slot;
use crate::eval::layout::{PSI_POINTS_PER_INVOCATION, Params, REDUCE_SIZE, UTILITY_POINTS_PER_INVOCATION, WORKGROUP_SIZE};

pub(super) struct Pipelines {
    /// `psi_grid` per dims - 2 for one target, and reduced by min, max, mean: built on first use.
    pub(super) psi_grid: [[Option<wgpu::ComputePipeline>; 4]; 2],
    /// `psi_candidates` per dims - 2: the 2D one built up front, the 3D one on first use.
    pub(super) psi_candidates: [Option<wgpu::ComputePipeline>; 2],
    /// `visibility_pairs` (of the same module) per dims - 2: built on first use.
    pub(super) visibility_pairs: [Option<wgpu::ComputePipeline>; 2],
    /// `utility` and `argmax_reduce` per (task code, dims - 2): built on first use.
    pub(super) utility: [[Option<(wgpu::ComputePipeline, wgpu::ComputePipeline)>; 2]; 2],
}

/// How the scene arrays of the current request are bound: an index into the per-variant
/// layouts, pipelines and bind groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Variant {
    /// Uniform arrays (the scene fits [`GpuContext::uniform_capacity`]).
    Uniform = 0,
    /// Storage arrays (any scene that fits a storage binding); its pipelines are built on first use.
    Storage = 1,
}

/// Element capacities of the uniform scene arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct UniformCapacity {
    pub(super) targets: u32,
    pub(super) parabolas: u32,
    pub(super) poses: u32,
}

impl UniformCapacity {
    pub(super) fn arrays(self) -> SceneArrays {
        SceneArrays::Uniform { targets: self.targets, parabolas: self.parabolas, poses: self.poses }
    }

    /// Bytes the buffer of `slot` must have to be bound as the uniform array.
    pub(super) fn bytes(self, slot: Slot) -> u64 {
        match slot {
            Slot::Targets => self.targets as u64 * size_of::<crate::eval::layout::Target>() as u64,
            Slot::Parabolas => self.parabolas as u64 * size_of::<crate::eval::layout::Parabola>() as u64,
            Slot::Poses => self.poses as u64 * size_of::<crate::eval::layout::Pose>() as u64,
            _ => 0,
        }
    }
}

/// The bind group layout: binding 0 the params, 1-3 the scene arrays (uniform or storage), 4-6
/// read-only storage, 7-8 read-write storage, 9 the map's parameters (uniform), 10-11 the map's
/// targets and cells (read-only storage), 12 the clearance texture.
pub(super) fn bind_group_layout(device: &wgpu::Device, uniform_scene: bool) -> wgpu::BindGroupLayout {
    let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: match binding {
                0 => wgpu::BufferSize::new(size_of::<Params>() as u64),
                9 => wgpu::BufferSize::new(size_of::<crate::eval::layout::MapParams>() as u64),
                _ => None,
            },
        },
        count: None,
    };
    use wgpu::BufferBindingType as B;
    let mut entries: Vec<_> = (0..=11)
        .map(|b| match b {
            0 | 9 => entry(b, B::Uniform),
            1..=3 if uniform_scene => entry(b, B::Uniform),
            1..=6 | 10 | 11 => entry(b, B::Storage { read_only: true }),
            _ => entry(b, B::Storage { read_only: false }),
        })
        .collect();
    entries.push(wgpu::BindGroupLayoutEntry {
        binding: 12,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Uint,
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    });
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("permap"), entries: &entries })
}

/// What every kernel of one pipeline set is compiled for: the scene arrays' binding, the
/// parabolas' profiles, and wgpu's run-time checks or not.
pub(super) struct KernelBuilder<'a> {
    pub(super) device: &'a wgpu::Device,
    pub(super) layout: &'a wgpu::PipelineLayout,
    pub(super) arrays: SceneArrays,
    pub(super) profiles: Profiles,
    pub(super) visibility: bool,
    pub(super) map_texture: bool,
    pub(super) checked: bool,
}

impl KernelBuilder<'_> {
    fn kind(&self, dims: u32) -> KernelKind {
        let (arrays, profiles, visibility, map_texture) = (self.arrays, self.profiles, self.visibility, self.map_texture);
        KernelKind { arrays, profiles, dims, visibility, map_texture }
    }

    /// Compiles `source` (named `label` in errors).
    pub(super) fn module(&self, label: &str, source: String) -> wgpu::ShaderModule {
        let desc = wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(source.into()) };
        if self.checked {
            self.device.create_shader_module(desc)
        } else {
            // SAFETY: these are our own kernels, not untrusted code. Every loop is bounded by a
            // count from the uniform parameters (or by the 32 bits of a mask); every index stays
            // inside the arrays, which `upload_scene`, `candidate_chunk` and `upload_candidates`
            // size for the request (checked against the same counts, and against the uniform
            // capacities for the uniform variant; the reach masks hold every workgroup's words);
            // every integer divisor (grid sizes) is at least 1. wgpu's injected bounds checks and
            // loop counters cost a large factor on lavapipe.
            unsafe { self.device.create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked()) }
        }
    }

    /// The pipeline of `module`'s entry point `entry`.
    pub(super) fn pipeline(&self, module: &wgpu::ShaderModule, entry: &str) -> wgpu::ComputePipeline {
        self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(self.layout),
            module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        })
    }

    /// The pipelines built up front (`ln Ψ` of candidates in 2D; the others on first use).
    pub(super) fn pipelines(&self) -> Pipelines {
        Pipelines {
            psi_grid: Default::default(),
            psi_candidates: [Some(self.psi_candidates_pipeline(2)), None],
            visibility_pairs: Default::default(),
            utility: Default::default(),
        }
    }

    /// The `psi_candidates` kernel for `dims` dimensions.
    pub(super) fn psi_candidates_pipeline(&self, dims: u32) -> wgpu::ComputePipeline {
        let module = self.module("psi_candidates.wgsl", shaders::psi_candidates_source(self.kind(dims)));
        self.pipeline(&module, "psi_candidates")
    }

    /// The `visibility_pairs` kernel for `dims` dimensions.
    pub(super) fn visibility_pairs_pipeline(&self, dims: u32) -> wgpu::ComputePipeline {
        let module = self.module("psi_candidates.wgsl", shaders::psi_candidates_source(self.kind(dims)));
        self.pipeline(&module, "visibility_pairs")
    }

    /// The `psi_grid` kernel for one selection and reduction code and `dims` dimensions.
    pub(super) fn grid_pipeline(&self, selection: u32, reduction: u32, dims: u32) -> wgpu::ComputePipeline {
        let module = self.module("psi_grid.wgsl", shaders::grid_source(self.kind(dims), selection, reduction));
        self.pipeline(&module, "psi_grid")
    }

    /// The `utility` and `argmax_reduce` kernels for one task code and dimension.
    pub(super) fn utility_pipelines(&self, task: u32, dims: u32) -> (wgpu::ComputePipeline, wgpu::ComputePipeline) {
        let module = self.module("utility.wgsl", shaders::utility_source(self.kind(dims), task));
        (self.pipeline(&module, "utility"), self.pipeline(&module, "argmax_reduce"))
    }
}

/// Which compute pipeline a dispatch runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kernel {
    PsiGrid,
    PsiCandidates,
    /// The visibility factor of listed (candidate, target) pairs, added to `PsiCandidates`' output.
    VisibilityPairs,
    Utility,
}

const _: () = assert!(REDUCE_SIZE.is_power_of_two() && WORKGROUP_SIZE.is_power_of_two());
// The kernels hold their points in vec4s.
const _: () = assert!(PSI_POINTS_PER_INVOCATION == 8 && UTILITY_POINTS_PER_INVOCATION == 8);

impl Kernel {
    /// Items one invocation evaluates.
    pub(super) fn points_per_invocation(self) -> u32 {
        match self {
            Kernel::PsiGrid | Kernel::PsiCandidates => PSI_POINTS_PER_INVOCATION,
            Kernel::VisibilityPairs => 1,
            Kernel::Utility => UTILITY_POINTS_PER_INVOCATION,
        }
    }
}
