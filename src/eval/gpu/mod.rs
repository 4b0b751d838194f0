//! The WGSL compute path: a [`GpuContext`] (device, queue, pipelines built once, buffers cached)
//! that runs the kernels of `shaders/` and splits any request too large for one dispatch.
//!
//! Work is split into chunks that each fit the storage-buffer binding size and are dispatched in
//! two dimensions when they need more than the per-dimension workgroup limit. A request that cannot
//! be split small enough (one candidate's outputs, or the scene itself, larger than a binding) is
//! [`PermapError::DoesNotFit`]. One file per concern: `device` (adapter choice), `buffers`
//! (buffers and transfers), `pipelines`, `chunking`, `timing`, and the requests `psi` and `utility`.

mod binding;
mod buffers;
mod chunking;
mod device;
mod pipelines;
mod psi;
pub mod shaders;
mod slots;
mod timing;
mod utility;

use crate::error::{PermapError, Result};
use crate::eval::culling::ReachMasks;
use crate::eval::layout::{Candidate, MAX_WORKGROUPS_PER_DIM, Parabola, Pose, Target};
use crate::eval::ordering::CoherentScratch;
pub use device::{AdapterSummary, GpuOptions, list_adapters};
use device::{instance, sorted_adapters};
use pipelines::{KernelBuilder, Pipelines, UniformCapacity, Variant, bind_group_layout};
use shaders::{Profiles, SceneArrays};
use slots::SLOT_COUNT;
#[cfg(any(test, feature = "testkit"))]
pub use timing::Phases;
use timing::{Phase, PhaseClock};

/// The texture of a map's clearance field, [`MAP_TEXTURE_WIDTH`](crate::eval::layout::MAP_TEXTURE_WIDTH)
/// words a row, and its view.
struct MapTexture {
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    /// Whether the current scene's kernels read it.
    in_use: bool,
}

impl MapTexture {
    fn new(device: &wgpu::Device, [width, height]: [u32; 2]) -> MapTexture {
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("map clearance"),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::R32Uint,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        MapTexture { texture, view, in_use: false }
    }
}

/// A device, its pipelines and its cached buffers.
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    summary: AdapterSummary,
    /// Per [`Variant`]: the bind group layout, its pipeline layout, the pipelines (per variant and
    /// [`Profiles`], built on first use but for the paper-profile pipelines of the first variant)
    /// and the bind group.
    layouts: [wgpu::BindGroupLayout; 2],
    pipeline_layouts: [wgpu::PipelineLayout; 2],
    /// Per variant, per [`GpuContext::kernel_set`].
    pipelines: [[Option<Pipelines>; 8]; 2],
    bind_groups: [Option<wgpu::BindGroup>; 2],
    /// `None` when the uniform binding limit holds not even one element of each array.
    uniform_capacity: Option<UniformCapacity>,
    variant: Variant,
    /// The profiles of the current scene's parabolas.
    profiles: Profiles,
    /// Whether the current scene has the visibility factor (a map).
    visibility: bool,
    /// The texture of the map's clearance field (a placeholder when unused).
    map_texture: MapTexture,
    /// [`GpuOptions::map_in_buffer`].
    map_in_buffer: bool,
    checked: bool,
    buffers: [Option<wgpu::Buffer>; SLOT_COUNT],
    buffers_created: u64,
    /// Bind groups and pipelines created so far (each once, unless a buffer grows).
    bind_groups_created: u64,
    pipeline_sets_built: u64,
    max_binding: u64,
    max_buffer: u64,
    max_groups: u32,
    /// The adapter shares the host's memory (a CPU or integrated GPU) and maps the candidate, side
    /// and output buffers directly: one copy each way instead of two (through staging buffers).
    mapped: bool,
    /// The mapped buffers are ordinary host memory (a CPU adapter, unless
    /// [`GpuOptions::in_order_mapping`]): ln Ψ and the utility (of one chunk) sort their
    /// candidates straight into the mapped candidate buffer, and ln Ψ gathers its rows out of the
    /// mapped output. Otherwise the candidates are packed in host memory and copied in order, and
    /// ln Ψ's rows are gathered out of the staging readback buffer (discrete GPUs) or out of a
    /// copy of the mapped output taken in order (integrated GPUs).
    mapped_is_host_memory: bool,
    /// Host memory of the candidate packing and of the reach masks, kept between calls.
    scratch: CoherentScratch,
    reach_masks: ReachMasks,
    /// The candidates of a chunk packed on the host before they are written in order (adapters
    /// whose mapped memory is not the host's own, or that map nothing).
    host_candidates: Vec<Candidate>,
    /// A mapped output copied out in order before its rows are gathered (see `read_back_rows`).
    host_values: Vec<f32>,
    /// For a kernel that writes its outputs in its own order of the items (ln Ψ: the tiled
    /// order; the utility: the coherent order), the row of that order each item of the request
    /// lands in; kept between calls.
    output_rows: Vec<u32>,
    /// The visibility pairs of a chunk of ln Ψ (see [`crate::eval::visible_pairs`]), kept between calls.
    visibility_pairs: Vec<u32>,
    /// Where the time of the calls went, while phase timing is on.
    clock: Option<PhaseClock>,
    /// [`GpuOptions::poll_timeout`].
    poll_timeout: Option<std::time::Duration>,
}

impl GpuContext {
    /// Opens the preferred adapter (a real GPU first; the fallback one under `force_fallback`) and
    /// builds the first pipelines; the others are built once, on first use. No adapter:
    /// [`PermapError::NoAdapter`].
    pub fn new(options: GpuOptions) -> Result<GpuContext> {
        let instance = instance();
        let adapter = if options.force_fallback {
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::None,
                force_fallback_adapter: true,
                compatible_surface: None,
                apply_limit_buckets: false,
            }))
            .map_err(|e| PermapError::NoAdapter(format!("no fallback (software) adapter: {e}")))?
        } else {
            sorted_adapters(&instance).into_iter().next().ok_or_else(|| {
                PermapError::NoAdapter(
                    "wgpu found no adapter with compute shaders (install a Vulkan driver, e.g. Mesa's lavapipe)".into(),
                )
            })?
        };
        GpuContext::from_adapter(&adapter, options)
    }

    fn from_adapter(adapter: &wgpu::Adapter, options: GpuOptions) -> Result<GpuContext> {
        let summary = AdapterSummary::of(adapter);
        let limits = adapter.limits();
        let shares_memory = matches!(adapter.get_info().device_type, wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu);
        let mapped = shares_memory
            && !options.limits.staging_only
            && adapter.features().contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS);
        let mapped_is_host_memory =
            mapped && adapter.get_info().device_type == wgpu::DeviceType::Cpu && !options.limits.in_order_mapping;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("permap"),
            required_features: if mapped { wgpu::Features::MAPPABLE_PRIMARY_BUFFERS } else { wgpu::Features::empty() },
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| PermapError::Gpu(format!("requesting a device on {}: {e}", summary.name)))?;

        let checked = options.checked_shaders;
        let device_binding = limits.max_storage_buffer_binding_size;
        let max_binding = options.limits.max_binding_bytes.map_or(device_binding, |b| b.min(device_binding)) & !3;
        // Uniform scene arrays: at most 64 KiB each (and no more than the binding limits).
        let uniform_bytes = limits.max_uniform_buffer_binding_size.min(64 << 10).min(max_binding);
        let uniform_capacity = UniformCapacity {
            targets: (uniform_bytes / size_of::<Target>() as u64) as u32,
            parabolas: (uniform_bytes / size_of::<Parabola>() as u64) as u32,
            poses: (uniform_bytes / size_of::<Pose>() as u64) as u32,
        };
        let uniform_capacity = (uniform_capacity.targets > 0 && uniform_capacity.parabolas > 0 && uniform_capacity.poses > 0)
            .then_some(uniform_capacity);
        let layouts = [true, false].map(|uniform_scene| bind_group_layout(&device, uniform_scene));
        let pipeline_layouts = [0, 1].map(|v| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("permap"),
                bind_group_layouts: &[Some(&layouts[v])],
                immediate_size: 0,
            })
        });
        let mut pipelines: [[Option<Pipelines>; 8]; 2] = Default::default();
        let first = match uniform_capacity {
            Some(c) => (Variant::Uniform, c.arrays()),
            None => (Variant::Storage, SceneArrays::Storage),
        };
        pipelines[first.0 as usize][Profiles::Paper as usize] = Some(
            KernelBuilder {
                device: &device,
                layout: &pipeline_layouts[first.0 as usize],
                arrays: first.1,
                profiles: Profiles::Paper,
                visibility: false,
                map_texture: false,
                checked,
            }
            .pipelines(),
        );
        let max_groups = options
            .limits
            .max_workgroups_per_dim
            .map_or(limits.max_compute_workgroups_per_dimension, |g| g.min(limits.max_compute_workgroups_per_dimension))
            .clamp(1, MAX_WORKGROUPS_PER_DIM);
        let map_texture = MapTexture::new(&device, [1, 1]);
        Ok(GpuContext {
            map_texture,
            map_in_buffer: options.map_in_buffer,
            device,
            queue,
            summary,
            layouts,
            pipeline_layouts,
            pipelines,
            bind_groups: [None, None],
            uniform_capacity,
            variant: first.0,
            profiles: Profiles::Paper,
            visibility: false,
            checked,
            buffers: Default::default(),
            buffers_created: 0,
            bind_groups_created: 0,
            pipeline_sets_built: 1,
            max_binding,
            max_buffer: limits.max_buffer_size,
            max_groups,
            mapped,
            mapped_is_host_memory,
            scratch: CoherentScratch::default(),
            reach_masks: ReachMasks::default(),
            host_candidates: Vec::new(),
            host_values: Vec::new(),
            output_rows: Vec::new(),
            visibility_pairs: Vec::new(),
            clock: None,
            poll_timeout: options.poll_timeout,
        })
    }

    /// The adapter, e.g. `llvmpipe (LLVM 15.0.7, 256 bits) (Vulkan, Cpu)`.
    pub fn describe(&self) -> String {
        format!("{} ({}, {})", self.summary.name, self.summary.backend, self.summary.device_type)
    }

    /// Whether the host maps the candidate, side and output buffers directly (an adapter that
    /// shares the host's memory, unless [`GpuOptions::staging_only`]) instead of copying through
    /// staging buffers.
    #[cfg(any(test, feature = "testkit"))]
    pub fn maps_buffers_directly(&self) -> bool {
        self.mapped
    }

    /// Whether the adapter is a software one (device type `Cpu`, e.g. lavapipe).
    pub fn is_software(&self) -> bool {
        self.summary.device_type == format!("{:?}", wgpu::DeviceType::Cpu)
    }

    /// The adapter's information and limits.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.summary
    }

    /// How many buffers this context has created so far (they are reused and grown only when a
    /// request is larger).
    #[cfg(any(test, feature = "testkit"))]
    pub fn buffers_created(&self) -> u64 {
        self.buffers_created
    }

    /// How many bind groups this context has created (one per scene-array variant, and again
    /// only after a buffer grew).
    #[cfg(any(test, feature = "testkit"))]
    pub fn bind_groups_created(&self) -> u64 {
        self.bind_groups_created
    }

    /// How many sets of pipelines this context has built (the first at creation; a grid
    /// reduction, a task and dimension of the utility, or the storage variant, each on first use).
    #[cfg(any(test, feature = "testkit"))]
    pub fn pipeline_sets_built(&self) -> u64 {
        self.pipeline_sets_built
    }

    /// The storage-buffer binding limit this context splits work by.
    #[cfg(any(test, feature = "testkit"))]
    pub fn max_binding_bytes(&self) -> u64 {
        self.max_binding
    }

    /// The device (its error scopes catch what a request does wrong).
    pub(crate) fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// Destroys the device, as a lost device would be: every later request fails (tests of the
    /// failure paths).
    #[cfg(any(test, feature = "testkit"))]
    pub fn lose_device(&self) {
        self.device.destroy();
    }

    /// Switches phase timing on (from zero) or off. While it is on, every call waits for the
    /// device after its upload and after its kernels, so that [`GpuContext::phases`] can tell
    /// them apart; the waits serialise what would otherwise overlap, so time whole calls with it
    /// off.
    #[cfg(any(test, feature = "testkit"))]
    pub fn set_phase_timing(&mut self, on: bool) {
        self.clock = on.then(PhaseClock::new);
    }

    /// The phases of the calls since phase timing was switched on (zero while it is off).
    #[cfg(any(test, feature = "testkit"))]
    pub fn phases(&self) -> Phases {
        self.clock.map(|c| c.phases).unwrap_or_default()
    }

    /// Starts timing a call (a no-op while phase timing is off).
    fn clock_start(&mut self) {
        if let Some(c) = &mut self.clock {
            c.restart();
        }
    }

    /// Ends the stretch of `phase` once the device has done all that was queued (a no-op while
    /// phase timing is off).
    fn clock_mark(&mut self, phase: Phase) -> Result<()> {
        if self.clock.is_none() {
            return Ok(());
        }
        self.queue.submit([]);
        self.wait_idle()?;
        if let Some(c) = &mut self.clock {
            c.add(phase);
        }
        Ok(())
    }
}
