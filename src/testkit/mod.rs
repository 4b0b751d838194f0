//! The test kit (feature `testkit`): what the tests, the benchmarks and the `verify` and `bench`
//! subcommands need beyond the public API. Seeded workloads, the equivalence checks against the
//! reference, and the GPU path's counters, phase timing and test-only limits (methods of
//! [`crate::GpuOptions`] and [`crate::Evaluator::gpu`]).

pub mod octree_worlds;
pub mod verify;
pub mod workloads;

pub use crate::eval::cpu::isa::{Isa, detected_isa};
pub use crate::eval::culling::ReachMasks;
pub use crate::eval::gpu::shaders;
pub use crate::eval::gpu::{GpuContext, Phases};
pub use crate::eval::layout;

/// The experiments' internals that the integration tests check directly, with the seed of an
/// environment and the NEES interval.
pub mod sim {
    pub use crate::seeds::world_seed;
    pub use crate::sim::internals::*;
    pub use crate::stats::nees_interval;
}

/// The calibration's internals that the integration tests check directly.
pub mod calibrate {
    pub use crate::calibrate::internals::*;
}
