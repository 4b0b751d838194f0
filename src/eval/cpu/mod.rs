//! The fast CPU path: the CPU twin of every WGSL kernel, in `f32` on all cores.
//!
//! Each kernel has the name of its shader twin (`shaders/*.wgsl`) and reads like it, but works on
//! `LANES` items at once (struct-of-arrays blocks, branch-free inside-tests, `exp` only when some
//! lane is inside a parabola), so that the compiler vectorises the factor loops. The hot loops are
//! compiled three times, for the baseline x86-64, AVX2 + FMA and AVX-512 (chosen at run time:
//! [`isa`]), and once per dimension (the 2D kernels carry no z terms).

/// Runs `body` compiled for [`isa`]: AVX-512, AVX2 + FMA, or the baseline.
macro_rules! with_best_isa {
    ($body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
            unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            match $crate::eval::cpu::isa::isa() {
                // SAFETY: `isa` is at most what the CPU supports (`detected_isa`).
                $crate::eval::cpu::isa::Isa::Avx512 => unsafe {
                    avx512(
                        #[inline(always)]
                        || $body,
                    )
                },
                // SAFETY: as above.
                $crate::eval::cpu::isa::Isa::Avx2 => unsafe {
                    avx2(
                        #[inline(always)]
                        || $body,
                    )
                },
                $crate::eval::cpu::isa::Isa::Baseline => $body,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $body
        }
    }};
}

/// Runs `body` with the const `$d3` set to whether the scene is 3D (the 2D kernels drop every z term).
macro_rules! with_dims {
    ($scene:expr, $d3:ident, $body:expr) => {{
        if $scene.dims == 3 {
            const $d3: bool = true;
            $body
        } else {
            const $d3: bool = false;
            $body
        }
    }};
}

mod factors;
pub mod isa;
mod lanes;
pub mod maths;
mod psi_candidates;
mod psi_grid;
mod utility;
mod visibility;

pub use isa::isa;
pub use psi_candidates::psi_candidates_into;
pub use psi_grid::psi_grid_into;
pub use utility::{best, utility, utility_many};
