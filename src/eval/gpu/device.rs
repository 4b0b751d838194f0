//! Adapter choice: the options, the adapters wgpu sees (best first), and what `permap info` says
//! about one.

use crate::eval::env;

/// How to choose the adapter and compile the kernels. The test kit (feature `testkit`) adds limits
/// below the adapter's and the transfer paths of other kinds of GPU, to exercise them on lavapipe.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuOptions {
    /// Take the fallback (software) adapter, e.g. lavapipe, even when a real GPU exists.
    pub force_fallback: bool,
    /// Compile the kernels with wgpu's run-time checks (bounds checks, loop bounding). Off by
    /// default: the kernels are trusted (BENCHMARKS.md#trusted-unchecked-shader-modules).
    pub checked_shaders: bool,
    /// The longest wait for the device before a request fails with a GPU error (a kernel that
    /// hangs); `None` waits as long as it takes.
    pub poll_timeout: Option<std::time::Duration>,
    /// Keep the map's clearance field in a storage buffer even where it fits a texture (the
    /// kernels' fetch from a texture is a vector gather on lavapipe, a load from a storage buffer a
    /// loop over the SIMD lanes).
    pub map_in_buffer: bool,
    pub(crate) limits: TestLimits,
}

/// Test-only limits and transfer paths (see the test kit's `GpuOptions` methods).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct TestLimits {
    /// A storage-buffer binding limit smaller than the adapter's.
    pub max_binding_bytes: Option<u64>,
    /// A workgroups-per-dimension limit smaller than the adapter's.
    pub max_workgroups_per_dim: Option<u32>,
    /// Staging buffers even where the adapter shares the host's memory (the discrete-GPU path).
    pub staging_only: bool,
    /// Mapped buffers written and read only in order (the integrated-GPU path).
    pub in_order_mapping: bool,
}

impl GpuOptions {
    /// The defaults, with `PERMAP_FORCE_FALLBACK` and `PERMAP_GPU_CHECKED` read from the
    /// environment (an explicit option set afterwards wins).
    pub fn from_env() -> GpuOptions {
        GpuOptions {
            force_fallback: env::flag(env::FORCE_FALLBACK),
            checked_shaders: env::flag(env::GPU_CHECKED),
            map_in_buffer: env::flag(env::MAP_IN_BUFFER),
            ..GpuOptions::default()
        }
    }
}

#[cfg(any(test, feature = "testkit"))]
impl GpuOptions {
    /// A storage-buffer binding limit smaller than the adapter's (tests of the splitting).
    pub fn max_binding_bytes(mut self, bytes: u64) -> GpuOptions {
        self.limits.max_binding_bytes = Some(bytes);
        self
    }

    /// A workgroups-per-dimension limit smaller than the adapter's (tests of 2D dispatch).
    pub fn max_workgroups_per_dim(mut self, groups: u32) -> GpuOptions {
        self.limits.max_workgroups_per_dim = Some(groups);
        self
    }

    /// Candidates and results through staging buffers even where the adapter shares the host's
    /// memory: the path of discrete GPUs.
    pub fn staging_only(mut self) -> GpuOptions {
        self.limits.staging_only = true;
        self
    }

    /// Where the buffers are mapped directly, write and read them only in order, as on an
    /// integrated GPU (whose mapped memory may be uncached or write-combined).
    pub fn in_order_mapping(mut self) -> GpuOptions {
        self.limits.in_order_mapping = true;
        self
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
    pub(super) fn of(adapter: &wgpu::Adapter) -> AdapterSummary {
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

pub(super) fn instance() -> wgpu::Instance {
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

pub(super) fn sorted_adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
    adapters.retain(|a| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS));
    adapters.sort_by_key(|a| preference(a.get_info().device_type));
    adapters
}

/// Every adapter wgpu sees (with compute shaders), best first: the one `GpuContext::new` takes
/// without `force_fallback` is the first.
pub fn list_adapters() -> Vec<AdapterSummary> {
    sorted_adapters(&instance()).iter().map(AdapterSummary::of).collect()
}
