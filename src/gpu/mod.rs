//! The WGSL compute path: a [`GpuContext`] (device, queue, pipelines built once, buffers cached)
//! that runs the kernels of `shaders/` and splits any request too large for one dispatch.
//!
//! Work is split into chunks that each fit the storage-buffer binding size (or the smaller
//! [`GpuOptions::max_binding_bytes`]) and are dispatched in two dimensions when they need more than
//! the per-dimension workgroup limit. A request that cannot be split small enough (one candidate's
//! outputs, or the scene itself, larger than a binding) is [`PermapError::DoesNotFit`].

pub mod shaders;

use std::sync::mpsc;

use crate::backend::{Best, Task};
use crate::error::{PermapError, Result};
use crate::fast;
use crate::grid::{Grid, TargetSelection};
use crate::packed::{
    ArgmaxPartial, Candidate, CoherentScratch, MAX_WORKGROUPS_PER_DIM, PSI_ITEMS_PER_WORKGROUP, PSI_POINTS_PER_INVOCATION,
    PackedScene, Params, REDUCE_SIZE, SELECT_REDUCE, UTILITY_ITEMS_PER_WORKGROUP, UTILITY_POINTS_PER_INVOCATION, WORKGROUP_SIZE,
    chunk_blocks, task_code,
};
use crate::reach::ReachMasks;
use crate::scatter::DisjointSlots;
use crate::scene::Viewpoint;
use shaders::{Module, Profiles, SceneArrays};

/// How to choose and limit the adapter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuOptions {
    /// Take the fallback (software) adapter, e.g. lavapipe, even when a real GPU exists.
    pub force_fallback: bool,
    /// A storage-buffer binding limit smaller than the adapter's (tests of the splitting).
    pub max_binding_bytes: Option<u64>,
    /// A workgroups-per-dimension limit smaller than the adapter's (tests of 2D dispatch).
    pub max_workgroups_per_dim: Option<u32>,
    /// Compile the kernels with wgpu's run-time checks (bounds checks, loop bounding); also set by
    /// `PERMAP_GPU_CHECKED=1`. Off by default: the kernels are trusted and much faster without.
    pub checked_shaders: bool,
    /// Move the candidates and the results through staging buffers even where the adapter shares
    /// the host's memory (the path of discrete GPUs; tests of it on lavapipe).
    pub staging_only: bool,
    /// Where the buffers are mapped directly, write and read them only in order, as on an
    /// integrated GPU (whose mapped memory may be uncached or write-combined, where scattered
    /// writes and gathered reads are slow); tests of that path on lavapipe. A CPU adapter's
    /// mapped memory is the host's own, which the sorts of ln Ψ and of the utility fill out of
    /// order, and ln Ψ's readback reads out of order.
    pub in_order_mapping: bool,
}

impl GpuOptions {
    /// The defaults, with `PERMAP_FORCE_FALLBACK=1` forcing the fallback adapter.
    pub fn from_env() -> GpuOptions {
        let force = std::env::var("PERMAP_FORCE_FALLBACK").map(|v| v == "1" || v.eq_ignore_ascii_case("true"));
        GpuOptions { force_fallback: force.unwrap_or(false), ..GpuOptions::default() }
    }
}

/// What `permap info` prints about an adapter.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_compute_invocations_per_workgroup: u32,
}

impl AdapterSummary {
    fn of(adapter: &wgpu::Adapter) -> AdapterSummary {
        let info = adapter.get_info();
        let limits = adapter.limits();
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
            max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
            max_buffer_size: limits.max_buffer_size,
            max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
            max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
        }
    }
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

fn preference(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn sorted_adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
    adapters.retain(|a| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS));
    adapters.sort_by_key(|a| preference(a.get_info().device_type));
    adapters
}

/// Every adapter wgpu sees (with compute shaders), best first: the one [`GpuContext::new`] takes
/// without `force_fallback` is the first.
pub fn list_adapters() -> Vec<AdapterSummary> {
    sorted_adapters(&instance()).iter().map(AdapterSummary::of).collect()
}

/// The cached buffers, one per binding plus the readback buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    Params,
    Targets,
    Parabolas,
    Poses,
    Classes,
    Candidates,
    /// Binding 6, each kernel's side input: the reach masks of its workgroups (after the
    /// candidates' pitches for the utility in 3D).
    Side,
    Output,
    Partials,
    Readback,
    /// The host-visible buffer that candidates are uploaded through.
    Staging,
}

const SLOT_COUNT: usize = 11;

impl Slot {
    /// The buffer's usages; with `mapped`, the host maps the candidate, side and output buffers
    /// themselves (adapters that share the host's memory).
    fn usage(self, mapped: bool) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as U;
        let map = |usage: U| if mapped { usage } else { U::empty() };
        match self {
            Slot::Params => U::UNIFORM | U::COPY_DST,
            Slot::Output => U::STORAGE | U::COPY_SRC | map(U::MAP_READ),
            Slot::Candidates | Slot::Side => U::STORAGE | U::COPY_DST | map(U::MAP_WRITE),
            Slot::Partials => U::STORAGE | U::COPY_SRC,
            Slot::Readback => U::MAP_READ | U::COPY_DST,
            Slot::Staging => U::MAP_WRITE | U::COPY_SRC,
            Slot::Targets | Slot::Parabolas | Slot::Poses => U::UNIFORM | U::STORAGE | U::COPY_DST,
            _ => U::STORAGE | U::COPY_DST,
        }
    }
}

/// Bytes of the smallest buffer of any slot (at least one element of every bound struct).
const MIN_BUFFER_BYTES: u64 = 64;

struct Pipelines {
    /// `psi_grid` per dims - 2 for one target, and reduced by min, max, mean: built on first use.
    psi_grid: [[Option<wgpu::ComputePipeline>; 4]; 2],
    /// `psi_candidates` per dims - 2: the 2D one built up front, the 3D one on first use.
    psi_candidates: [Option<wgpu::ComputePipeline>; 2],
    /// `utility` and `argmax_reduce` per (task code, dims - 2): built on first use.
    utility: [[Option<(wgpu::ComputePipeline, wgpu::ComputePipeline)>; 2]; 2],
}

/// How the scene arrays of the current request are bound: an index into the per-variant
/// layouts, pipelines and bind groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Variant {
    /// Uniform arrays (the scene fits [`GpuContext::uniform_capacity`]).
    Uniform = 0,
    /// Storage arrays (any scene that fits a storage binding); its pipelines are built on first use.
    Storage = 1,
}

/// Element capacities of the uniform scene arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct UniformCapacity {
    targets: u32,
    parabolas: u32,
    poses: u32,
}

impl UniformCapacity {
    fn arrays(self) -> SceneArrays {
        SceneArrays::Uniform { targets: self.targets, parabolas: self.parabolas, poses: self.poses }
    }

    /// Bytes the buffer of `slot` must have to be bound as the uniform array.
    fn bytes(self, slot: Slot) -> u64 {
        match slot {
            Slot::Targets => self.targets as u64 * size_of::<crate::packed::Target>() as u64,
            Slot::Parabolas => self.parabolas as u64 * size_of::<crate::packed::Parabola>() as u64,
            Slot::Poses => self.poses as u64 * size_of::<crate::packed::Pose>() as u64,
            _ => 0,
        }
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
    pipelines: [[Option<Pipelines>; 2]; 2],
    bind_groups: [Option<wgpu::BindGroup>; 2],
    /// `None` when the uniform binding limit holds not even one element of each array.
    uniform_capacity: Option<UniformCapacity>,
    variant: Variant,
    /// The profiles of the current scene's parabolas.
    profiles: Profiles,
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
    /// Where the time of the calls went, while phase timing is on.
    clock: Option<PhaseClock>,
}

/// Where the time of GPU calls went, summed over the calls since phase timing was switched on
/// ([`GpuContext::set_phase_timing`]), in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Phases {
    /// Packing the candidates on the host (the utility's coherent order included).
    pub pack: f64,
    /// Writing the scene and the candidates, until the device holds them.
    pub upload: f64,
    /// The kernels (and, for the utility, the argmax), with the device-side copy of their
    /// outputs into the readback buffer where there is one, until the device is idle.
    pub kernels: f64,
    /// Mapping the readback (or the mapped output) buffer and reading the results out of it.
    pub readback: f64,
}

/// Which part of a call a stretch of time belongs to.
#[derive(Clone, Copy, Debug)]
enum Phase {
    Pack,
    Upload,
    Kernels,
    Readback,
}

#[derive(Clone, Copy, Debug)]
struct PhaseClock {
    since: std::time::Instant,
    phases: Phases,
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
        let mapped =
            shares_memory && !options.staging_only && adapter.features().contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS);
        let mapped_is_host_memory =
            mapped && adapter.get_info().device_type == wgpu::DeviceType::Cpu && !options.in_order_mapping;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("permap"),
            required_features: if mapped { wgpu::Features::MAPPABLE_PRIMARY_BUFFERS } else { wgpu::Features::empty() },
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| PermapError::Gpu(format!("requesting a device on {}: {e}", summary.name)))?;

        let checked = options.checked_shaders || std::env::var("PERMAP_GPU_CHECKED").is_ok_and(|v| v == "1");
        let device_binding = limits.max_storage_buffer_binding_size;
        let max_binding = options.max_binding_bytes.map_or(device_binding, |b| b.min(device_binding)) & !3;
        // Uniform scene arrays: at most 64 KiB each (and no more than the binding limits).
        let uniform_bytes = limits.max_uniform_buffer_binding_size.min(64 << 10).min(max_binding);
        let uniform_capacity = UniformCapacity {
            targets: (uniform_bytes / size_of::<crate::packed::Target>() as u64) as u32,
            parabolas: (uniform_bytes / size_of::<crate::packed::Parabola>() as u64) as u32,
            poses: (uniform_bytes / size_of::<crate::packed::Pose>() as u64) as u32,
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
        let mut pipelines = [[None, None], [None, None]];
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
                checked,
            }
            .pipelines(),
        );
        let max_groups = options
            .max_workgroups_per_dim
            .map_or(limits.max_compute_workgroups_per_dimension, |g| g.min(limits.max_compute_workgroups_per_dimension))
            .clamp(1, MAX_WORKGROUPS_PER_DIM);
        Ok(GpuContext {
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
            clock: None,
        })
    }

    /// The adapter, e.g. `llvmpipe (LLVM 15.0.7, 256 bits) (Vulkan, Cpu)`.
    pub fn describe(&self) -> String {
        format!("{} ({}, {})", self.summary.name, self.summary.backend, self.summary.device_type)
    }

    /// Whether the host maps the candidate, side and output buffers directly (an adapter that
    /// shares the host's memory, unless [`GpuOptions::staging_only`]) instead of copying through
    /// staging buffers.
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
    pub fn buffers_created(&self) -> u64 {
        self.buffers_created
    }

    /// How many bind groups this context has created (one per scene-array variant, and again
    /// only after a buffer grew).
    pub fn bind_groups_created(&self) -> u64 {
        self.bind_groups_created
    }

    /// How many sets of pipelines this context has built (the first at creation; a grid
    /// reduction, a task and dimension of the utility, or the storage variant, each on first use).
    pub fn pipeline_sets_built(&self) -> u64 {
        self.pipeline_sets_built
    }

    /// The storage-buffer binding limit this context splits work by.
    pub fn max_binding_bytes(&self) -> u64 {
        self.max_binding
    }

    /// The device (for benchmarks).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// Switches phase timing on (from zero) or off. While it is on, every call waits for the
    /// device after its upload and after its kernels, so that [`GpuContext::phases`] can tell
    /// them apart; the waits serialise what would otherwise overlap, so time whole calls with it
    /// off.
    pub fn set_phase_timing(&mut self, on: bool) {
        self.clock = on.then(|| PhaseClock { since: std::time::Instant::now(), phases: Phases::default() });
    }

    /// The phases of the calls since phase timing was switched on (zero while it is off).
    pub fn phases(&self) -> Phases {
        self.clock.map(|c| c.phases).unwrap_or_default()
    }

    /// Starts timing a call (a no-op while phase timing is off).
    fn clock_start(&mut self) {
        if let Some(c) = &mut self.clock {
            c.since = std::time::Instant::now();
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
        let c = self.clock.as_mut().expect("checked above");
        let now = std::time::Instant::now();
        let t = (now - c.since).as_secs_f64();
        c.since = now;
        match phase {
            Phase::Pack => c.phases.pack += t,
            Phase::Upload => c.phases.upload += t,
            Phase::Kernels => c.phases.kernels += t,
            Phase::Readback => c.phases.readback += t,
        }
        Ok(())
    }

    /// Makes the buffer of `slot` at least `bytes` long (growing it only when needed).
    fn ensure(&mut self, slot: Slot, bytes: u64) -> Result<()> {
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

    fn buffer(&self, slot: Slot) -> &wgpu::Buffer {
        self.buffers[slot as usize].as_ref().expect("buffer ensured before use")
    }

    /// The scene-array declarations of the current variant.
    fn scene_arrays(&self) -> SceneArrays {
        match self.variant {
            Variant::Uniform => self.uniform_capacity.expect("uniform variant").arrays(),
            Variant::Storage => SceneArrays::Storage,
        }
    }

    /// What the current scene's kernels are compiled for.
    fn kernels(&self) -> KernelBuilder<'_> {
        KernelBuilder {
            device: &self.device,
            layout: &self.pipeline_layouts[self.variant as usize],
            arrays: self.scene_arrays(),
            profiles: self.profiles,
            checked: self.checked,
        }
    }

    /// The bind group of the current variant (its pipelines built if needed).
    fn bind_group(&mut self) -> &wgpu::BindGroup {
        let (v, p) = (self.variant as usize, self.profiles as usize);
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
            ];
            // The uniform variant binds exactly its arrays' capacity: a scene buffer may have
            // grown past the uniform-binding limit for an earlier scene of the storage variant.
            let uniform = match self.variant {
                Variant::Uniform => self.uniform_capacity,
                Variant::Storage => None,
            };
            let entries: Vec<wgpu::BindGroupEntry> = slots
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

    fn check_binding(&self, what: &str, bytes: u64) -> Result<()> {
        if bytes > self.max_binding {
            return Err(PermapError::DoesNotFit(format!(
                "{what} takes {bytes} bytes, more than the storage-buffer binding limit of {} bytes; it cannot be split",
                self.max_binding
            )));
        }
        Ok(())
    }

    /// Uploads the scene arrays (and makes sure every bound buffer exists).
    fn upload_scene(&mut self, scene: &PackedScene) -> Result<()> {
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
        for slot in [Slot::Candidates, Slot::Side, Slot::Output, Slot::Partials] {
            self.ensure(slot, MIN_BUFFER_BYTES)?;
        }
        Ok(())
    }

    /// The dispatch size of `which` for `items` items (several per invocation): (x, y) workgroups.
    fn dispatch_size(&self, which: Kernel, params: &Params, items: u64) -> (u32, u32) {
        let per_group = (WORKGROUP_SIZE * which.points_per_invocation()) as u64;
        // The grid kernel's workgroups are blocks of cells (packed::chunk_blocks).
        let groups = if which == Kernel::PsiGrid { params.n_blocks as u64 } else { items.div_ceil(per_group) }.max(1);
        let max = self.max_groups as u64;
        if groups <= max { (groups as u32, 1) } else { (max as u32, groups.div_ceil(max) as u32) }
    }

    /// The most items per chunk: each output (and input) of a chunk fits one binding, and a chunk
    /// fits one 2D dispatch and u32 indices.
    fn chunk_items(&self, bytes_per_item: &[(u64, &str)]) -> Result<u64> {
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
    fn dispatch(&mut self, encoder: &mut wgpu::CommandEncoder, which: Kernel, mut params: Params, items: u64) {
        let (gx, gy) = self.dispatch_size(which, &params, items);
        params.groups_x = gx;
        self.queue.write_buffer(self.buffer(Slot::Params), 0, bytemuck::bytes_of(&params));
        self.bind_group();
        let (v, p) = (self.variant as usize, self.profiles as usize);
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

    /// Maps the first `bytes` of the buffer of `slot` (the readback buffer, or the output buffer
    /// itself where it is mapped) and appends them to `out` as `T`s.
    fn read_back<T: bytemuck::Pod>(&self, slot: Slot, bytes: u64, out: &mut Vec<T>) -> Result<()> {
        if bytes == 0 {
            return Ok(());
        }
        self.with_mapped_read(slot, bytes, |view| out.extend_from_slice(bytemuck::cast_slice(view)))
    }

    /// Maps the first `bytes` of the buffer of `slot` for reading, hands them to `read`, and
    /// unmaps the buffer again whatever happens.
    fn with_mapped_read<R>(&self, slot: Slot, bytes: u64, read: impl FnOnce(&[u8]) -> R) -> Result<R> {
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
    fn with_mapped_write<R>(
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
    /// parallel. (Gathering into `out` in order took lavapipe 8 ms for 10⁶ rows of 10, scattering
    /// the kernel's rows 13-14 ms.)
    fn read_back_rows(&mut self, slot: Slot, first_row: usize, rows: usize, per_row: usize, out: &mut [f32]) -> Result<()> {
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

    /// Runs `which` over `total` items in chunks of at most `chunk` items, `out_per_item` f32
    /// outputs each, and reads every output back into `out` (which then holds just them).
    /// `prepare(ctx, start, most)` picks the length of the chunk from `start` (at most `most`, at
    /// least 1), uploads its inputs, and returns the length and the chunk's params. With
    /// `permuted`, the kernel writes each chunk's rows in its own order and `prepare` sets, for
    /// each of the chunk's items, the row of that order it lands in (`output_rows`, over the
    /// whole request), by which the rows are put back in the request's order
    /// (`out` keeps its memory: a caller that passes the same vector again touches no new pages).
    fn run_chunked(
        &mut self,
        which: Kernel,
        (total, chunk, out_per_item): (u64, u64, u64),
        permuted: bool,
        out: &mut Vec<f32>,
        mut prepare: impl FnMut(&mut GpuContext, u64, u64) -> Result<(u64, Params)>,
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
            crate::bigvec::resize_f32(out, values);
        } else if out.capacity() < values {
            *out = crate::bigvec::with_capacity_f32(values);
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
                let (n, params) = prepare(self, start, chunk.min(total - start))?;
                self.clock_mark(Phase::Upload)?;
                let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                self.dispatch(&mut encoder, which, params, n);
                let bytes = n * out_per_item * 4;
                if !self.mapped {
                    encoder.copy_buffer_to_buffer(self.buffer(Slot::Output), 0, self.buffer(Slot::Readback), rb_used, bytes);
                }
                self.queue.submit([encoder.finish()]);
                self.clock_mark(Phase::Kernels)?;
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

    /// `ln Ψ` at every cell of `grid` (x fastest) for `sel`; see [`crate::fast::psi_grid`].
    pub fn log_psi_grid(&mut self, scene: &PackedScene, grid: &Grid, sel: TargetSelection) -> Result<Vec<f32>> {
        let mut values = crate::bigvec::with_capacity_f32(grid.cell_count());
        self.log_psi_grid_into(scene, grid, sel, &mut values)?;
        Ok(values)
    }

    /// [`GpuContext::log_psi_grid`] into `values`, which then holds just those values (empty
    /// after an error) and keeps its memory between calls.
    pub fn log_psi_grid_into(
        &mut self,
        scene: &PackedScene,
        grid: &Grid,
        sel: TargetSelection,
        values: &mut Vec<f32>,
    ) -> Result<()> {
        values.clear();
        scene.check_selection(sel)?;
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
            Ok((fits, params))
        });
        self.reach_masks = masks;
        if run.is_err() {
            // Nothing half-written.
            values.clear();
        }
        run
    }

    /// Uploads `cands` into the candidate buffer and the `side` parts one after the other (the
    /// chunk's side input: its pitches, then its reach masks) into the side buffer.
    fn upload_candidates(&mut self, cands: &[Candidate], side: &[&[u8]]) -> Result<()> {
        self.write_in_order(Slot::Candidates, &[bytemuck::cast_slice(cands)])?;
        self.upload_side(side)
    }

    /// Writes `n` candidates into the candidate buffer through `fill`, which must write every
    /// slot it is given: straight into the mapped buffer where that is host memory, otherwise
    /// into host memory and then in order into the mapped or the staging buffer (scattered writes
    /// into memory that may be write-combined would be slow).
    fn write_candidates_with(&mut self, n: usize, fill: impl FnOnce(&mut DisjointSlots<Candidate>)) -> Result<()> {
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
    fn write_in_order(&mut self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
        if self.mapped { self.write_mapped(slot, parts) } else { self.stage(slot, parts) }
    }

    /// Uploads the `side` parts one after the other into the side buffer (sized for them here).
    /// `Queue::write_buffer` is not used: it allocates a new staging buffer for every write, which
    /// cost 5 to 20 ms for 32 MB on lavapipe depending on the allocator's history (BENCHMARKS.md).
    fn upload_side(&mut self, side: &[&[u8]]) -> Result<()> {
        let side_bytes = side.iter().map(|p| p.len() as u64).sum::<u64>();
        self.check_binding("a chunk's side input (pitches and reach masks)", side_bytes)?;
        self.ensure(Slot::Side, side_bytes)?;
        self.write_in_order(Slot::Side, side)
    }

    /// Writes `parts` one after the other into the staging buffer this context keeps and copies
    /// them to the start of the buffer of `slot` on the device. Mapping the staging buffer waits
    /// for the device, so the chunks of a request too large for one dispatch do not overlap their
    /// upload with the previous chunk's kernels.
    fn stage(&mut self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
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
    fn write_mapped(&self, slot: Slot, parts: &[&[u8]]) -> Result<()> {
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
    fn map(&self, slice: wgpu::BufferSlice<'_>, mode: wgpu::MapMode, which: &str) -> Result<()> {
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
    fn wait_idle(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| PermapError::Gpu(format!("waiting for the device: {e}")))
    }

    fn candidate_chunk(&mut self, n_cands: u64, outputs_per_candidate: u64) -> Result<u64> {
        let mut sizes = vec![(size_of::<Candidate>() as u64, "one candidate"), (4, "one candidate's pitch")];
        if outputs_per_candidate > 0 {
            sizes.push((outputs_per_candidate * 4, "one candidate's outputs (one ln Ψ per target)"));
        }
        let chunk = self.chunk_items(&sizes)?.min(n_cands.max(1));
        // (The side input, pitches and reach masks, is sized by upload_candidates.)
        self.ensure(Slot::Candidates, chunk * size_of::<Candidate>() as u64)?;
        Ok(chunk)
    }

    /// `ln Ψ_k(q)` for every (candidate, target) pair, candidate-major.
    pub fn log_psi_candidates(&mut self, scene: &PackedScene, cands: &[Viewpoint]) -> Result<Vec<f32>> {
        let mut out = crate::bigvec::zeroed_f32(cands.len() * scene.targets.len());
        self.log_psi_candidates_into(scene, cands, &mut out)?;
        Ok(out)
    }

    /// [`GpuContext::log_psi_candidates`] into `out`, which then holds just those values (empty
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
        let run = self.run_chunked(Kernel::PsiCandidates, (total, chunk, n_targets), true, out, |ctx, start, n| {
            let (s, e) = (start as usize, (start + n) as usize);
            let mut rows = std::mem::take(&mut ctx.output_rows);
            rows.resize(e, 0);
            let mut balls = Vec::new();
            ctx.write_candidates_with(e - s, |slots| {
                balls = scene.candidates_tiled(&cands[s..e], s, slots, &mut rows[s..e], group, &mut scratch);
            })?;
            ctx.output_rows = rows;
            masks.fill_balls(scene, balls.len(), |g| balls[g], None);
            ctx.clock_mark(Phase::Pack)?;
            ctx.upload_side(&[bytemuck::cast_slice(&masks.words)])?;
            Ok((n, Params { n_items: n as u32, reach_words: masks.words_per_target as u32, ..base }))
        });
        self.scratch = scratch;
        self.reach_masks = masks;
        if run.is_err() {
            // Nothing half-written.
            out.clear();
        }
        run
    }

    /// The utility of every candidate (and, through [`GpuContext::best`], its argmax).
    pub fn utilities(&mut self, scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Result<Vec<f32>> {
        Ok(self.utility_run(scene, cands, task, true)?.0)
    }

    /// The candidate with the largest utility (ties: the lowest index); only the winner of each
    /// chunk comes back from the device.
    pub fn best(&mut self, scene: &PackedScene, cands: &[Viewpoint], task: Task) -> Result<Best> {
        self.utility_run(scene, cands, task, false)?
            .1
            .ok_or_else(|| PermapError::InvalidRequest("no candidates to choose from".into()))
    }

    fn utility_run(
        &mut self,
        scene: &PackedScene,
        cands: &[Viewpoint],
        task: Task,
        write_all: bool,
    ) -> Result<(Vec<f32>, Option<Best>)> {
        scene.check_task(task)?;
        let total = cands.len() as u64;
        if total == 0 {
            return Ok((Vec::new(), None));
        }
        self.clock_start();
        self.upload_scene(scene)?;
        let chunk = self.candidate_chunk(total, if write_all { 1 } else { 0 })?;
        // Partials: one per workgroup of a chunk, then one result slot per chunk.
        let n_chunks = total.div_ceil(chunk);
        let groups = chunk.div_ceil(UTILITY_ITEMS_PER_WORKGROUP as u64);
        let partial_bytes = (groups + n_chunks) * size_of::<ArgmaxPartial>() as u64;
        self.check_binding("the argmax partials (one per workgroup and chunk)", partial_bytes)?;
        self.ensure(Slot::Partials, partial_bytes)?;
        self.ensure(Slot::Output, if write_all { chunk * 4 } else { 4 })?;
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
        let mut start = 0;
        let mut chunk_index = 0;
        while start < total {
            let n = chunk.min(total - start);
            let (s, e) = (start as usize, (start + n) as usize);
            // The side input: the chunk's pitches (3D), then its workgroups' reach masks.
            let chunk_pitches: &[u8] = if pitches.is_empty() { &[] } else { &pitches[s * 4..e * 4] };
            if direct {
                masks.fill_balls(scene, balls.len(), |g| balls[g], None);
                self.clock_mark(Phase::Pack)?;
                self.upload_side(&[chunk_pitches, bytemuck::cast_slice(&masks.words)])?;
            } else {
                masks.fill(scene, n as usize, |i| packed[s + i].relative_position(), group);
                self.clock_mark(Phase::Pack)?;
                self.upload_candidates(&packed[s..e], &[chunk_pitches, bytemuck::cast_slice(&masks.words)])?;
            }
            self.clock_mark(Phase::Upload)?;
            let params = Params {
                n_items: n as u32,
                item_offset: start as u32,
                partial_offset: (groups + chunk_index) as u32,
                reach_words: masks.words_per_target as u32,
                mask_offset: (chunk_pitches.len() / 4) as u32,
                ..base
            };
            let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            self.dispatch(&mut encoder, Kernel::Utility, params, n);
            if write_all {
                encoder.copy_buffer_to_buffer(self.buffer(Slot::Output), 0, self.buffer(Slot::Readback), start * 4, n * 4);
            }
            self.queue.submit([encoder.finish()]);
            self.clock_mark(Phase::Kernels)?;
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
        let mut utilities = crate::bigvec::zeroed_f32(if write_all { total as usize } else { 0 });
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
            let better = |b: Best| fast::argmax_better(r.value, r.index as usize, b.utility as f32, b.index);
            if r.index != u32::MAX && best.is_none_or(better) {
                best = Some(Best { index: r.index as usize, utility: v });
            }
        }
        self.scratch = scratch;
        self.reach_masks = masks;
        self.output_rows = rows;
        Ok((utilities, best))
    }
}

/// The bind group layout: binding 0 the params, 1-3 the scene arrays (uniform or storage), 4-6
/// read-only storage, 7-8 read-write storage.
fn bind_group_layout(device: &wgpu::Device, uniform_scene: bool) -> wgpu::BindGroupLayout {
    let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: if binding == 0 { wgpu::BufferSize::new(size_of::<Params>() as u64) } else { None },
        },
        count: None,
    };
    use wgpu::BufferBindingType as B;
    let entries: Vec<_> = (0..=8)
        .map(|b| match b {
            0 => entry(b, B::Uniform),
            1..=3 if uniform_scene => entry(b, B::Uniform),
            1..=6 => entry(b, B::Storage { read_only: true }),
            _ => entry(b, B::Storage { read_only: false }),
        })
        .collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("permap"), entries: &entries })
}

/// What every kernel of one pipeline set is compiled for: the scene arrays' binding, the
/// parabolas' profiles, and wgpu's run-time checks or not.
struct KernelBuilder<'a> {
    device: &'a wgpu::Device,
    layout: &'a wgpu::PipelineLayout,
    arrays: SceneArrays,
    profiles: Profiles,
    checked: bool,
}

impl KernelBuilder<'_> {
    /// Compiles `source` (named `label` in errors).
    fn module(&self, label: &str, source: String) -> wgpu::ShaderModule {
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
    fn pipeline(&self, module: &wgpu::ShaderModule, entry: &str) -> wgpu::ComputePipeline {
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
    fn pipelines(&self) -> Pipelines {
        Pipelines {
            psi_grid: Default::default(),
            psi_candidates: [Some(self.psi_candidates_pipeline(2)), None],
            utility: Default::default(),
        }
    }

    /// The `psi_candidates` kernel for `dims` dimensions.
    fn psi_candidates_pipeline(&self, dims: u32) -> wgpu::ComputePipeline {
        let m = Module::PsiCandidates;
        let module = self.module(m.file_name(), m.source_with(self.arrays, self.profiles, dims));
        self.pipeline(&module, "psi_candidates")
    }

    /// The `psi_grid` kernel for one selection and reduction code and `dims` dimensions.
    fn grid_pipeline(&self, selection: u32, reduction: u32, dims: u32) -> wgpu::ComputePipeline {
        let module = self.module("psi_grid.wgsl", shaders::grid_source(self.arrays, self.profiles, selection, reduction, dims));
        self.pipeline(&module, "psi_grid")
    }

    /// The `utility` and `argmax_reduce` kernels for one task code and dimension.
    fn utility_pipelines(&self, task: u32, dims: u32) -> (wgpu::ComputePipeline, wgpu::ComputePipeline) {
        let module = self.module("utility.wgsl", shaders::utility_source(self.arrays, self.profiles, task, dims));
        (self.pipeline(&module, "utility"), self.pipeline(&module, "argmax_reduce"))
    }
}

/// Which compute pipeline a dispatch runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    PsiGrid,
    PsiCandidates,
    Utility,
}

const _: () = assert!(REDUCE_SIZE.is_power_of_two() && WORKGROUP_SIZE.is_power_of_two());
// The kernels hold their points in vec4s.
const _: () = assert!(PSI_POINTS_PER_INVOCATION == 8 && UTILITY_POINTS_PER_INVOCATION == 8);

impl Kernel {
    /// Items one invocation evaluates.
    fn points_per_invocation(self) -> u32 {
        match self {
            Kernel::PsiGrid | Kernel::PsiCandidates => PSI_POINTS_PER_INVOCATION,
            Kernel::Utility => UTILITY_POINTS_PER_INVOCATION,
        }
    }
}
