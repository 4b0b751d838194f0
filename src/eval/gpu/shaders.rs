//! The WGSL kernels: each one is the constants of [`crate::eval::layout`], the declarations of the scene
//! arrays ([`SceneArrays`]), then `common.wgsl`, then the kernel's own file (the files are
//! embedded at compile time with `include_str!` and concatenated when a pipeline is created).

use crate::eval::layout::wgsl_constants;

/// `shaders/common.wgsl`: structs, bindings and factor functions.
pub const COMMON: &str = include_str!("../../../shaders/common.wgsl");
/// `shaders/psi_grid.wgsl`.
pub const PSI_GRID: &str = include_str!("../../../shaders/psi_grid.wgsl");
/// `shaders/psi_candidates.wgsl`.
pub const PSI_CANDIDATES: &str = include_str!("../../../shaders/psi_candidates.wgsl");
/// `shaders/masks.wgsl`: the side input, the reach masks and the visits of the factors they mark
/// (appended to common.wgsl for every kernel).
pub const MASKS: &str = include_str!("../../../shaders/masks.wgsl");
/// `shaders/utility.wgsl` (two entry points: `utility`, `argmax_reduce`).
pub const UTILITY: &str = include_str!("../../../shaders/utility.wgsl");

/// How the kernels bind the scene's `targets`, `parabolas` and `poses` (bindings 1-3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneArrays {
    /// Runtime-sized storage arrays (any scene that fits a storage binding).
    Storage,
    /// Uniform arrays of these capacities (elements). On lavapipe a uniform-buffer load at a
    /// uniform address is one scalar load and a broadcast, even inside loops and branches, where
    /// a storage-buffer load is a loop over the SIMD lanes.
    Uniform { targets: u32, parabolas: u32, poses: u32 },
}

impl SceneArrays {
    /// The WGSL declarations of bindings 1-3.
    pub fn declarations(self) -> String {
        match self {
            SceneArrays::Storage => "@group(0) @binding(1) var<storage, read> targets: array<Target>;\n\
                 @group(0) @binding(2) var<storage, read> parabolas: array<Parabola>;\n\
                 @group(0) @binding(3) var<storage, read> poses: array<Pose>;\n"
                .to_string(),
            SceneArrays::Uniform { targets, parabolas, poses } => format!(
                "@group(0) @binding(1) var<uniform> targets: array<Target, {targets}>;\n\
                 @group(0) @binding(2) var<uniform> parabolas: array<Parabola, {parabolas}>;\n\
                 @group(0) @binding(3) var<uniform> poses: array<Pose, {poses}>;\n"
            ),
        }
    }
}

/// Which parabola profiles the kernels evaluate (the constant `SMOOTH_PROFILES`): a scene of
/// paper-profile parabolas only gets kernels without the smooth profile's `expm1` (lavapipe
/// evaluates both sides of every select, 13% of the ln Ψ kernel's instructions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profiles {
    /// Every parabola has the paper's profile.
    Paper = 0,
    /// Some have the smooth one.
    Smooth = 1,
}

impl Profiles {
    /// The profiles of `scene`'s parabolas.
    pub fn of(scene: &crate::eval::packing::PackedScene) -> Profiles {
        if scene.parabolas.iter().any(|p| p.is_smooth != 0) { Profiles::Smooth } else { Profiles::Paper }
    }

    fn constant(self) -> String {
        format!("const SMOOTH_PROFILES: bool = {};\n", self == Profiles::Smooth)
    }
}

/// One shader module of the crate (the tests compile and reflect each).
#[cfg(any(test, feature = "testkit"))]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Module {
    PsiGrid,
    PsiCandidates,
    Utility,
}

#[cfg(any(test, feature = "testkit"))]
impl Module {
    /// Every module.
    pub const ALL: [Module; 3] = [Module::PsiGrid, Module::PsiCandidates, Module::Utility];

    /// The file name under `shaders/`.
    pub fn file_name(self) -> &'static str {
        match self {
            Module::PsiGrid => "psi_grid.wgsl",
            Module::PsiCandidates => "psi_candidates.wgsl",
            Module::Utility => "utility.wgsl",
        }
    }

    /// The entry points this module defines.
    pub fn entry_points(self) -> &'static [&'static str] {
        match self {
            Module::PsiGrid => &["psi_grid"],
            Module::PsiCandidates => &["psi_candidates"],
            Module::Utility => &["utility", "argmax_reduce"],
        }
    }

    /// The complete WGSL source with storage scene arrays, both profiles and three dimensions:
    /// constants, common code, then the kernel.
    pub fn source(self) -> String {
        self.source_with(SceneArrays::Storage, Profiles::Smooth, 3)
    }

    /// The complete WGSL source with the scene arrays bound as `arrays`, for `profiles` and a
    /// scene of `dims` (2 or 3) dimensions (the utility module for the metric task, the grid
    /// module for one target; see [`utility_source`], [`grid_source`]).
    pub fn source_with(self, arrays: SceneArrays, profiles: Profiles, dims: u32) -> String {
        match self {
            Module::Utility => utility_source(arrays, profiles, crate::eval::layout::TASK_METRIC, dims),
            Module::PsiGrid => grid_source(arrays, profiles, crate::eval::layout::SELECT_REDUCE - 1, 0, dims),
            Module::PsiCandidates => psi_candidates_source(arrays, profiles, dims),
        }
    }
}

/// `const PLANAR`, which every kernel takes: a 2D scene's kernels drop the z terms of the factors
/// (as the CPU twins' `D3 = false` do; 2D positions have no z, and the evaluator refuses a 2D
/// candidate with one): BENCHMARKS.md#planar-kernels-for-2d-scenes.
fn planar_constant(dims: u32) -> String {
    format!("const PLANAR: bool = {};\n", dims == 2)
}

/// The constants, the scene arrays, `profiles`, the dimension, the kernel's own constants `extra`,
/// the common code and the kernel.
fn kernel_source(arrays: SceneArrays, profiles: Profiles, dims: u32, extra: &str, kernel: &str) -> String {
    let (constants, profiles, planar, arrays) =
        (wgsl_constants(), profiles.constant(), planar_constant(dims), arrays.declarations());
    format!("{constants}{profiles}{planar}{extra}{arrays}\n{COMMON}\n{MASKS}\n{kernel}")
}

/// The ln Ψ module of candidate sets for dimension `dims` (2 or 3).
pub fn psi_candidates_source(arrays: SceneArrays, profiles: Profiles, dims: u32) -> String {
    kernel_source(arrays, profiles, dims, "", PSI_CANDIDATES)
}

/// The utility module for one task (a [`crate::eval::layout::TASK_METRIC`]-style code), which it takes
/// as the constant `UTILITY_TASK`, and dimension (2 or 3).
pub fn utility_source(arrays: SceneArrays, profiles: Profiles, task: u32, dims: u32) -> String {
    let extra = format!("const UTILITY_TASK: u32 = {task}u;\n");
    kernel_source(arrays, profiles, dims, &extra, UTILITY)
}

/// The grid module for one selection code (a target index, or [`crate::eval::layout::SELECT_REDUCE`])
/// and reduction code, which it takes as the constants `GRID_REDUCE` and `GRID_REDUCTION`, and
/// dimension (2 or 3).
pub fn grid_source(arrays: SceneArrays, profiles: Profiles, selection: u32, reduction: u32, dims: u32) -> String {
    let reduce = selection == crate::eval::layout::SELECT_REDUCE;
    let extra = format!("const GRID_REDUCE: bool = {reduce};\nconst GRID_REDUCTION: u32 = {reduction}u;\n");
    kernel_source(arrays, profiles, dims, &extra, PSI_GRID)
}

/// `common.wgsl` alone with the constants and storage scene arrays (what `tests/layout.rs`
/// reflects the shared structs from).
#[cfg(any(test, feature = "testkit"))]
pub fn common_source() -> String {
    let (constants, profiles, planar, arrays) =
        (wgsl_constants(), Profiles::Smooth.constant(), planar_constant(3), SceneArrays::Storage.declarations());
    format!("{constants}{profiles}{planar}{arrays}\n{COMMON}")
}
