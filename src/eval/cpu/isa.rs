//! The instruction set the fast path's hot loops run: detected once per process, capped by
//! [`crate::eval::env::CPU_ISA`].

use crate::eval::env;

/// The instruction sets the hot loops are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512 (F, VL, DQ, BW) with AVX2 and FMA.
    Avx512,
}

impl Isa {
    /// The name `PERMAP_CPU_ISA` takes.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// The best instruction set this CPU has.
pub fn detected_isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512vl") && has!("avx512dq") && has!("avx512bw") {
            return Isa::Avx512;
        }
        if avx2 {
            return Isa::Avx2;
        }
    }
    Isa::Baseline
}

/// The instruction set the fast path runs: the detected one, capped by the environment variable
/// `PERMAP_CPU_ISA` (`baseline`, `avx2` or `avx512`; the tests run every path this way). Decided
/// once per process; a value it does not know is reported on stderr and ignored.
pub fn isa() -> Isa {
    static ISA: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ISA.get_or_init(|| {
        let detected = detected_isa();
        match env::value(env::CPU_ISA) {
            None => detected,
            Some(v) => match [Isa::Baseline, Isa::Avx2, Isa::Avx512].into_iter().find(|i| i.name() == v) {
                Some(cap) => cap.min(detected),
                None => {
                    eprintln!("permap: ignoring PERMAP_CPU_ISA={v:?}: expected baseline, avx2 or avx512");
                    detected
                }
            },
        }
    })
}
