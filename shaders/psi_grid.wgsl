// psi_grid.wgsl: ln Psi at the centre of every cell of a dense 2D or 3D grid (x fastest), for one
// target or reduced over the targets (min, max, or mean of Psi as ln(mean Psi) by log-sum-exp).
// CPU twin: eval::cpu::psi_grid.
//
// Each workgroup covers one block of cells (params.block_cells along x, y and z, as close to a
// cube as the grid allows: eval::blocks::grid_block_cells), each invocation eight consecutive cells of
// one of its rows, and visits only the factors the host marked as reaching the block's ball
// (masks.wgsl): BENCHMARKS.md#host-reach-masks-instead-of-in-kernel-culling.
//
// Whether the kernel reduces over the targets, and how, are constants of each pipeline
// (GRID_REDUCE, GRID_REDUCTION, prepended by src/eval/gpu/shaders.rs; params.selection and
// params.reduction carry the same choice): lavapipe runs both sides of every branch.

// One step of the reduction over the targets, for four points: (best, sum) with the next target's
// value l (sum: of exp(l - best), for the mean).
fn reduce_step(best: vec4<f32>, sum: vec4<f32>, l: vec4<f32>) -> array<vec4<f32>, 2> {
    if (GRID_REDUCTION == REDUCE_MIN) {
        return array<vec4<f32>, 2>(min(best, l), sum);
    }
    if (GRID_REDUCTION == REDUCE_MAX) {
        return array<vec4<f32>, 2>(max(best, l), sum);
    }
    let above = l > best;
    return array<vec4<f32>, 2>(
        select(best, l, above),
        select(sum + exp(l - best), sum * exp(best - l) + 1.0, above),
    );
}

fn reduce_end(best: vec4<f32>, sum: vec4<f32>) -> vec4<f32> {
    if (GRID_REDUCTION == REDUCE_MEAN) {
        return best + log(sum / f32(params.n_targets));
    }
    return best;
}

// ln Psi^p of target k at eight points: the scene's psi_power scales each target's ln Psi before
// any reduction (the mean is of Psi^p).
fn powered_log_psi8(qa: Points, qb: Points, k: u32, at: u32, redundancy_log: Halves) -> Halves {
    let v = target_log_psi8(qa, qb, k, at, redundancy_log);
    return Halves(v.a * params.psi_power, v.b * params.psi_power);
}

// The value at eight points, from the masks at word `at` (reduced over the targets or not).
fn reduced_log_psi(qa: Points, qb: Points, redundancy_log: Halves, at: u32) -> Halves {
    if (!GRID_REDUCE) {
        return powered_log_psi8(qa, qb, params.selection, at, redundancy_log);
    }
    let first = powered_log_psi8(qa, qb, 0u, at, redundancy_log);
    var best_a = first.a;
    var best_b = first.b;
    var sum_a = vec4<f32>(1.0);
    var sum_b = vec4<f32>(1.0);
    for (var k = 1u; k < params.n_targets; k = k + 1u) {
        let l = powered_log_psi8(qa, qb, k, at, redundancy_log);
        let ra = reduce_step(best_a, sum_a, l.a);
        let rb = reduce_step(best_b, sum_b, l.b);
        best_a = ra[0];
        sum_a = ra[1];
        best_b = rb[0];
        sum_b = rb[1];
    }
    return Halves(reduce_end(best_a, sum_a), reduce_end(best_b, sum_b));
}

// One coordinate of four cell centres, origin + i * spacing, as a double-f32 (i * spacing is
// exact: the spacing has 11 significant bits; the sum's rounding error is recovered by Knuth's
// two-sum).
fn grid_coordinate(i: vec4<f32>, origin: f32, spacing: f32, origin_lo: f32, spacing_lo: f32) -> array<vec4<f32>, 2> {
    let b = i * spacing;
    let s = origin + b;
    let bb = s - origin;
    let err = (origin - (s - bb)) + (b - bb);
    return array<vec4<f32>, 2>(s, err + origin_lo + i * spacing_lo);
}

// The centres of the four cells from (c.x + offset, c.y, c.z) along x.
fn row_points(c: vec3<u32>, offset: u32) -> Points {
    let ix = vec4<f32>(vec4<u32>(c.x + offset) + vec4<u32>(0u, 1u, 2u, 3u));
    let x = grid_coordinate(ix, params.grid_origin.x, params.grid_spacing.x, params.grid_origin_lo.x, params.grid_spacing_lo.x);
    let y = grid_coordinate(vec4<f32>(f32(c.y)), params.grid_origin.y, params.grid_spacing.y, params.grid_origin_lo.y, params.grid_spacing_lo.y);
    let z = grid_coordinate(vec4<f32>(f32(c.z)), params.grid_origin.z, params.grid_spacing.z, params.grid_origin_lo.z, params.grid_spacing_lo.z);
    return Points(x[0], y[0], z[0], x[1], y[1], z[1]);
}

// Writes v[j] at cell (c.x + offset + j, c.y, c.z) for the cells of the grid within this chunk.
fn store_row(c: vec3<u32>, offset: u32, v: vec4<f32>) {
    let n = vec3<u32>(params.nx, params.ny, params.nz);
    let x = vec4<u32>(c.x + offset) + vec4<u32>(0u, 1u, 2u, 3u);
    let cell = vec4<u32>((c.z * n.y + c.y) * n.x) + x;
    let i = cell - vec4<u32>(params.item_offset);
    let ok = vec4<bool>((c.y < n.y) & (c.z < n.z)) & (x < vec4<u32>(n.x)) & (cell >= vec4<u32>(params.item_offset))
        & (i < vec4<u32>(params.n_items));
    if (ok.x) {
        output[i.x] = v.x;
    }
    if (ok.y) {
        output[i.y] = v.y;
    }
    if (ok.z) {
        output[i.z] = v.z;
    }
    if (ok.w) {
        output[i.w] = v.w;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn psi_grid(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let group = workgroup_index(wg);
    if (group >= params.n_blocks) {
        return;
    }
    // This workgroup's block (its first cell), this invocation's row of eight in it; cells past
    // the grid or the chunk are evaluated but not stored.
    let counts = params.block_counts;
    let block = params.block_first + vec3<u32>(group % counts.x, (group / counts.x) % counts.y, group / (counts.x * counts.y));
    let size = params.block_cells;
    let runs = size.x / 8u;
    let c = block * size + vec3<u32>((local % runs) * 8u, (local / runs) % size.y, local / (runs * size.y));
    let qa = row_points(c, 0u);
    let qb = row_points(c, 4u);
    let at = group_masks(group);
    let v = reduced_log_psi(qa, qb, marked_redundancy_log_psi8(qa, qb, at), at);
    store_row(c, 0u, v.a);
    store_row(c, 4u, v.b);
}
