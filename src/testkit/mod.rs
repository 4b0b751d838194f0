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
