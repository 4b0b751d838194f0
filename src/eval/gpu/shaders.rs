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
/// `shaders/visibility.wgsl`: the map's bindings and the visibility factor (appended after
/// masks.wgsl for every kernel; `VISIBILITY` switches it on).
pub const VISIBILITY: &str = include_str!("../../../shaders/visibility.wgsl");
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

    /// The complete WGSL source with storage scene arrays, both profiles, three dimensions and
    /// the visibility factor: constants, common code, then the kernel.
    pub fn source(self) -> String {
        self.source_with(SceneArrays::Storage, Profiles::Smooth, 3)
    }

    /// The complete WGSL source with the scene arrays bound as `arrays`, for `profiles` and a
    /// scene of `dims` (2 or 3) dimensions (the utility module for the metric task, the grid
    /// module for one target; see [`utility_source`], [`grid_source`]).
    pub fn source_with(self, arrays: SceneArrays, profiles: Profiles, dims: u32) -> String {
        self.source_with_visibility(arrays, profiles, dims, true)
    }

    /// [`Module::source_with`], with the visibility factor or without.
    pub fn source_with_visibility(self, arrays: SceneArrays, profiles: Profiles, dims: u32, visibility: bool) -> String {
        let k = Kernel { arrays, profiles, dims, visibility, map_texture: visibility };
        match self {
            Module::Utility => utility_source(k, crate::eval::layout::TASK_METRIC),
            Module::PsiGrid => grid_source(k, crate::eval::layout::SELECT_REDUCE - 1, 0),
            Module::PsiCandidates => psi_candidates_source(k),
        }
    }
}

/// `const PLANAR`, which every kernel takes: a 2D scene's kernels drop the z terms of the factors
/// (as the CPU twins' `D3 = false` do; 2D positions have no z, and the evaluator refuses a 2D
/// candidate with one): BENCHMARKS.md#planar-kernels-for-2d-scenes.
fn planar_constant(dims: u32) -> String {
    format!("const PLANAR: bool = {};\n", dims == 2)
}

/// What every kernel of a pipeline is compiled for: the scene arrays' binding, the profiles, the
/// dimension (2 or 3) and whether the visibility factor runs (the constant `VISIBILITY`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernel {
    pub arrays: SceneArrays,
    pub profiles: Profiles,
    pub dims: u32,
    pub visibility: bool,
    /// The map's clearance field is read from the texture at binding 12 (the constant
    /// `MAP_TEXTURE`), not from the cells buffer.
    pub map_texture: bool,
}

/// The constants, the scene arrays, the profiles, the dimension, the visibility switch, the
/// kernel's own constants `extra`, the common code and the kernel.
fn kernel_source(k: Kernel, extra: &str, kernel: &str) -> String {
    let (constants, profiles, planar, arrays) =
        (wgsl_constants(), k.profiles.constant(), planar_constant(k.dims), k.arrays.declarations());
    let visibility = format!("const VISIBILITY: bool = {};\nconst MAP_TEXTURE: bool = {};\n", k.visibility, k.map_texture);
    format!("{constants}{profiles}{planar}{visibility}{extra}{arrays}\n{COMMON}\n{MASKS}\n{VISIBILITY}\n{kernel}")
}

/// The ln Ψ module of candidate sets.
pub fn psi_candidates_source(k: Kernel) -> String {
    kernel_source(k, "", PSI_CANDIDATES)
}

/// The utility module for one task (a [`crate::eval::layout::TASK_METRIC`]-style code), which it takes
/// as the constant `UTILITY_TASK`.
pub fn utility_source(k: Kernel, task: u32) -> String {
    let extra = format!("const UTILITY_TASK: u32 = {task}u;\n");
    kernel_source(k, &extra, UTILITY)
}

/// The grid module for one selection code (a target index, or [`crate::eval::layout::SELECT_REDUCE`])
/// and reduction code, which it takes as the constants `GRID_REDUCE` and `GRID_REDUCTION`.
pub fn grid_source(k: Kernel, selection: u32, reduction: u32) -> String {
    let reduce = selection == crate::eval::layout::SELECT_REDUCE;
    let extra = format!("const GRID_REDUCE: bool = {reduce};\nconst GRID_REDUCTION: u32 = {reduction}u;\n");
    kernel_source(k, &extra, PSI_GRID)
}

/// `common.wgsl` alone with the constants and storage scene arrays (what `tests/layout.rs`
/// reflects the shared structs from).
#[cfg(any(test, feature = "testkit"))]
pub fn common_source() -> String {
    let (constants, profiles, planar, arrays) =
        (wgsl_constants(), Profiles::Smooth.constant(), planar_constant(3), SceneArrays::Storage.declarations());
    // visibility.wgsl's structs are shared with Rust too; it needs masks.wgsl's visits.
    format!(
        "{constants}{profiles}{planar}const VISIBILITY: bool = true;\nconst MAP_TEXTURE: bool = true;\n{arrays}\n{COMMON}\n{MASKS}\n{VISIBILITY}"
    )
}
