// common.wgsl: the structs, bindings and factor functions shared by every kernel.
//
// Prepended at build time by the constants of `src/eval/layout.rs` (WORKGROUP_SIZE, FOLD_THRESHOLD, ...)
// and appended with one kernel file. Every struct here has a Rust twin of the same name in
// `src/eval/layout.rs` (layout checked by tests/layout.rs); every function has a CPU twin of the same
// name in `src/eval/cpu/`.

// Rust twin: layout::Parabola. Inside: 1 + scale * exp(-c2 / a) (paper), or
// 1 + scale * expm1(w2 - c2 / a) (smooth); outside: 1.
struct Parabola {
    vertex: vec3<f32>, // + vertex_lo: a double-f32 position
    inv_w2: f32,
    axis: vec3<f32>,
    scale: f32,
    vertex_lo: vec3<f32>,
    w2: f32,
    is_smooth: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Rust twin: layout::Pose.
struct Pose {
    position: vec3<f32>,
    _pad: f32,
}

// Rust twin: layout::Target.
struct Target {
    position: vec3<f32>,
    first_parabola: u32,
    parabola_count: u32,
    first_class: u32,
    _pad0: u32,
    _pad1: u32,
    cov_a: vec4<f32>, // p00, p01, p02, p11
    cov_b: vec4<f32>, // p12, p22, det P, entropy of the class belief
}

// Rust twin: layout::ClassBelief.
struct ClassBelief {
    x: f32,
    x_ln_x: f32,
}

// Rust twin: layout::Candidate.
struct Candidate {
    position: vec3<f32>, // + position_lo: a double-f32 position
    yaw: f32,
    position_lo: vec3<f32>,
    index: u32, // in the request (the utility kernel sees the candidates reordered)
}

// Rust twin: layout::ArgmaxPartial.
struct ArgmaxPartial {
    value: f32,
    index: u32,
}

// Rust twin: layout::Params.
struct Params {
    n_targets: u32,
    n_poses: u32,
    n_items: u32,
    item_offset: u32,
    dims: u32,
    selection: u32,
    reduction: u32,
    task: u32,
    redundancy_scale: f32,
    redundancy_inv_two_sigma2: f32,
    n_classes: u32,
    write_all: u32,
    grid_origin: vec3<f32>,
    nx: u32,
    grid_spacing: vec3<f32>,
    ny: u32,
    grid_origin_lo: vec3<f32>,
    vis_offset: u32,
    grid_spacing_lo: vec3<f32>,
    reach_words: u32,
    nz: u32,
    groups_x: u32,
    partial_offset: u32,
    redundancy_cutoff: f32,
    range: f32,
    cos_half_fov: f32,
    tan_half_hfov: f32,
    tan_half_vfov: f32,
    inv_var_range: f32,
    inv_var_bearing: f32,
    confidence_near: f32,
    confidence_far: f32,
    block_cells: vec3<u32>,
    n_blocks: u32,
    block_first: vec3<u32>,
    mask_offset: u32,
    block_counts: vec3<u32>,
    psi_power: f32,
    min_range: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
// Bindings 1-3 (`targets`, `parabolas`, `poses`) are declared by `src/eval/gpu/shaders.rs`: as uniform
// arrays of a fixed capacity when the scene fits them (a load at a uniform address is then one
// scalar load on lavapipe, even inside loops), else as storage arrays.
@group(0) @binding(4) var<storage, read> classes: array<ClassBelief>;
@group(0) @binding(5) var<storage, read> candidates: array<Candidate>;
// Binding 6 is each kernel's side input: the reach masks (and before them the utility's pitches),
// declared by masks.wgsl.
@group(0) @binding(7) var<storage, read_write> output: array<f32>;
@group(0) @binding(8) var<storage, read_write> partials: array<ArgmaxPartial>;

// Every invocation evaluates several items (cells or candidates): PSI_POINTS_PER_INVOCATION = 8
// and UTILITY_POINTS_PER_INVOCATION = 8 (two groups of four), held as the components of vec4s: each scene element (parabola, pose) is loaded once for
// all of them. On lavapipe a load whose index comes from a loop is a gather across the SIMD lanes;
// K points per invocation divide those loads, and the fixed cost of an invocation, by K.

// This workgroup's index within the dispatch: 2D dispatches are linear.
fn workgroup_index(wg: vec3<u32>) -> u32 {
    return wg.y * params.groups_x + wg.x;
}

// The first item of this invocation within the dispatch (`points` items per invocation).
fn first_item(wg: vec3<u32>, local: u32, points: u32) -> u32 {
    return (workgroup_index(wg) * WORKGROUP_SIZE + local) * points;
}

// Eight values: points 0-3 and 4-7 of an invocation.
struct Halves {
    a: vec4<f32>,
    b: vec4<f32>,
}

// Four points as double-f32 coordinates (hi + lo), one vec4 component per point.
struct Points {
    x: vec4<f32>,
    y: vec4<f32>,
    z: vec4<f32>,
    x_lo: vec4<f32>,
    y_lo: vec4<f32>,
    z_lo: vec4<f32>,
}

// The points of four candidates, one vec4 component each.
fn candidates_points(a: Candidate, b: Candidate, d: Candidate, e: Candidate) -> Points {
    return Points(
        vec4<f32>(a.position.x, b.position.x, d.position.x, e.position.x),
        vec4<f32>(a.position.y, b.position.y, d.position.y, e.position.y),
        vec4<f32>(a.position.z, b.position.z, d.position.z, e.position.z),
        vec4<f32>(a.position_lo.x, b.position_lo.x, d.position_lo.x, e.position_lo.x),
        vec4<f32>(a.position_lo.y, b.position_lo.y, d.position_lo.y, e.position_lo.y),
        vec4<f32>(a.position_lo.z, b.position_lo.z, d.position_lo.z, e.position_lo.z),
    );
}

// Products of factors never overflow: they are multiplied in f32 and, whenever the running
// product exceeds FOLD_THRESHOLD = 2^60 (every factor is at most 1 + delta <= 2^67), its binary
// exponent is moved into an integer sum (exact: the product becomes its mantissa in [1, 2)).
// The logarithm is then exponent * ln 2 + ln(product). CPU twin: eval::cpu::factors::LogAcc.
struct LogAcc {
    product: vec4<f32>,
    exponent: vec4<i32>,
}

const LN_2: f32 = 0.6931471805599453;

fn log_acc_new() -> LogAcc {
    return LogAcc(vec4<f32>(1.0), vec4<i32>(0));
}

fn log_acc_mul(acc: ptr<function, LogAcc>, factor: vec4<f32>) {
    let product = (*acc).product * factor;
    let big = product > vec4<f32>(FOLD_THRESHOLD);
    let bits = bitcast<vec4<u32>>(product);
    let exponent = vec4<i32>(bits >> vec4<u32>(23u)) - vec4<i32>(127);
    let mantissa = bitcast<vec4<f32>>((bits & vec4<u32>(0x007fffffu)) | vec4<u32>(0x3f800000u));
    (*acc).exponent = (*acc).exponent + select(vec4<i32>(0), exponent, big);
    (*acc).product = select(product, mantissa, big);
}

fn log_acc_value(acc: LogAcc) -> vec4<f32> {
    return vec4<f32>(acc.exponent) * LN_2 + log(acc.product);
}

// One occlusion or back-lighting factor at the four points (MODEL.md's parabola); exactly 1
// outside. The points are double-f32: next to the vertex, where the factor is ill-conditioned,
// q - vertex is exact and the low parts carry the rest. Branch-free (one exp, selects): lavapipe
// runs both sides of any branch anyway.
fn parabola_factor(q: Points, p: Parabola) -> vec4<f32> {
    let dx = (q.x - p.vertex.x) + (q.x_lo - p.vertex_lo.x);
    let dy = (q.y - p.vertex.y) + (q.y_lo - p.vertex_lo.y);
    // the off-axis part d x axis: in the plane (PLANAR, a constant of the pipeline) its z
    // component alone, and no z terms (the CPU twin's D3 = false)
    let cz = dx * p.axis.y - dy * p.axis.x;
    var a = dx * p.axis.x + dy * p.axis.y;
    var c2 = cz * cz;
    if (!PLANAR) {
        let dz = (q.z - p.vertex.z) + (q.z_lo - p.vertex_lo.z);
        a = a + dz * p.axis.z;
        let cx = dy * p.axis.z - dz * p.axis.y;
        let cy = dz * p.axis.x - dx * p.axis.z;
        c2 = cx * cx + cy * cy + cz * cz;
    }
    let inside = c2 * p.inv_w2 < a;
    let arg = c2 / a;
    if (!SMOOTH_PROFILES) {
        // A constant of the pipeline (src/eval/gpu/shaders.rs): only paper-profile parabolas.
        return select(vec4<f32>(1.0), 1.0 + p.scale * exp(-arg), inside);
    }
    let is_smooth = p.is_smooth != 0u;
    // paper: scale * exp(-arg); smooth: scale * max(expm1(w2 - arg), 0)
    let x = select(-arg, p.w2 - arg, is_smooth);
    let e = exp(x);
    let em1 = select(e - 1.0, expm1_taylor(x), abs(x) < vec4<f32>(0.5));
    let g = select(e, max(em1, vec4<f32>(0.0)), is_smooth);
    return select(vec4<f32>(1.0), 1.0 + p.scale * g, inside);
}

// exp(x) - 1 for |x| < 0.5 (a Taylor polynomial, no cancellation).
fn expm1_taylor(x: vec4<f32>) -> vec4<f32> {
    var p = vec4<f32>(1.0 / 40320.0);
    p = p * x + 1.0 / 5040.0;
    p = p * x + 1.0 / 720.0;
    p = p * x + 1.0 / 120.0;
    p = p * x + 1.0 / 24.0;
    p = p * x + 1.0 / 6.0;
    p = p * x + 0.5;
    p = p * x + 1.0;
    return p * x;
}

// One previous pose's redundancy factor at four points (shared by all targets): exponents above
// params.redundancy_cutoff (<= REDUNDANCY_CUTOFF) give a factor of 1, and factors below
// 1 + SMALL_REDUNDANCY come back as a logarithm to sum instead (a factor of 1).
struct PoseTerms {
    factor: vec4<f32>,
    small_log: vec4<f32>,
}

fn pose_terms(q: Points, pose: vec3<f32>) -> PoseTerms {
    let dx = (q.x + q.x_lo) - pose.x;
    let dy = (q.y + q.y_lo) - pose.y;
    var d2 = dx * dx + dy * dy;
    if (!PLANAR) {
        let dz = (q.z + q.z_lo) - pose.z;
        d2 = d2 + dz * dz;
    }
    let e = d2 * params.redundancy_inv_two_sigma2;
    let keep = e <= vec4<f32>(params.redundancy_cutoff);
    let y = select(vec4<f32>(0.0), params.redundancy_scale * exp(-e), keep);
    let is_small = y < vec4<f32>(SMALL_REDUNDANCY);
    return PoseTerms(select(1.0 + y, vec4<f32>(1.0), is_small), select(vec4<f32>(0.0), y - 0.5 * y * y, is_small));
}

// Writes v[j] to output[(first + j) * stride + offset] for the points that exist (first + j < n_items).
fn store_points(first: u32, stride: u32, offset: u32, v: vec4<f32>) {
    let n = params.n_items;
    let at = first * stride + offset;
    if (first < n) {
        output[at] = v.x;
    }
    if (first + 1u < n) {
        output[at + stride] = v.y;
    }
    if (first + 2u < n) {
        output[at + 2u * stride] = v.z;
    }
    if (first + 3u < n) {
        output[at + 3u * stride] = v.w;
    }
}

// ln(1 + x) for x >= 0 without losing small x.
fn log1p_f32(x: f32) -> f32 {
    let u = 1.0 + x;
    if (u == 1.0) {
        return x;
    }
    return log(u) * (x / (u - 1.0));
}
