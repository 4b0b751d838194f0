//! The environment variables permap reads, in one place. Each sets a default that an explicit
//! option overrides.

/// `1` or `true`: [`crate::GpuOptions::from_env`] takes the fallback (software) adapter.
pub const FORCE_FALLBACK: &str = "PERMAP_FORCE_FALLBACK";
/// `1` or `true`: [`crate::GpuOptions::from_env`] compiles the kernels with wgpu's run-time checks.
pub const GPU_CHECKED: &str = "PERMAP_GPU_CHECKED";
/// `1` or `true`: [`crate::GpuOptions::from_env`] keeps the map's clearance field in a storage
/// buffer even where it fits a texture (to compare the two).
pub const MAP_IN_BUFFER: &str = "PERMAP_MAP_IN_BUFFER";
/// `baseline`, `avx2` or `avx512`: caps the instruction set of the fast CPU path.
pub const CPU_ISA: &str = "PERMAP_CPU_ISA";

/// Whether the variable `name` is set to `1` or `true`.
pub fn flag(name: &str) -> bool {
    std::env::var(name).is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

/// The variable `name`, if it is set (and valid Unicode).
pub fn value(name: &str) -> Option<String> {
    std::env::var(name).ok()
}
