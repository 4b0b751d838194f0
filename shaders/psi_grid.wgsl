// psi_grid.wgsl: ln Psi at the centre of every cell of a dense 2D or 3D grid (x fastest), for one
// target or reduced over the targets (min, max, or mean of Psi as ln(mean Psi) by log-sum-exp),
// eight consecutive cells per invocation. CPU twin: fast::psi_grid.
//
// Whether the kernel reduces over the targets, and how, are constants of each pipeline
// (GRID_REDUCE, GRID_REDUCTION, prepended by src/gpu/shaders.rs; params.selection and
// params.reduction carry the same choice): lavapipe runs both sides of every branch.

// The cell after (ix, iy, iz) in x-fastest order.
fn next_cell(c: vec3<u32>) -> vec3<u32> {
    var n = vec3<u32>(c.x + 1u, c.y, c.z);
    let wrap_x = n.x == params.nx;
    n = select(n, vec3<u32>(0u, n.y + 1u, n.z), wrap_x);
    let wrap_y = n.y == params.ny;
    return select(n, vec3<u32>(n.x, 0u, n.z + 1u), wrap_y);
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

// The centres of the four cells from (ix, iy, iz) on.
fn grid_points(c0: vec3<u32>) -> Points {
    let c1 = next_cell(c0);
    let c2 = next_cell(c1);
    let c3 = next_cell(c2);
    let ix = vec4<f32>(f32(c0.x), f32(c1.x), f32(c2.x), f32(c3.x));
    let iy = vec4<f32>(f32(c0.y), f32(c1.y), f32(c2.y), f32(c3.y));
    let iz = vec4<f32>(f32(c0.z), f32(c1.z), f32(c2.z), f32(c3.z));
    let x = grid_coordinate(ix, params.grid_origin.x, params.grid_spacing.x, params.grid_origin_lo.x, params.grid_spacing_lo.x);
    let y = grid_coordinate(iy, params.grid_origin.y, params.grid_spacing.y, params.grid_origin_lo.y, params.grid_spacing_lo.y);
    let z = grid_coordinate(iz, params.grid_origin.z, params.grid_spacing.z, params.grid_origin_lo.z, params.grid_spacing_lo.z);
    return Points(x[0], y[0], z[0], x[1], y[1], z[1]);
}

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

fn reduced_log_psi(qa: Points, qb: Points, redundancy_log: Halves, ball: Ball) -> Halves {
    if (!GRID_REDUCE) {
        return target_log_psi8(qa, qb, params.selection, redundancy_log, ball);
    }
    let first = target_log_psi8(qa, qb, 0u, redundancy_log, ball);
    var best_a = first.a;
    var best_b = first.b;
    var sum_a = vec4<f32>(1.0);
    var sum_b = vec4<f32>(1.0);
    for (var k = 1u; k < params.n_targets; k = k + 1u) {
        let l = target_log_psi8(qa, qb, k, redundancy_log, ball);
        let ra = reduce_step(best_a, sum_a, l.a);
        let rb = reduce_step(best_b, sum_b, l.b);
        best_a = ra[0];
        sum_a = ra[1];
        best_b = rb[0];
        sum_b = rb[1];
    }
    return Halves(reduce_end(best_a, sum_a), reduce_end(best_b, sum_b));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn psi_grid(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = first_item(wg, local, PSI_POINTS_PER_INVOCATION);
    if (i >= params.n_items) {
        return;
    }
    let cell = params.item_offset + i;
    let plane = params.nx * params.ny;
    let c0 = vec3<u32>(cell % params.nx, (cell / params.nx) % params.ny, cell / plane);
    let c4 = next_cell(next_cell(next_cell(next_cell(c0))));
    let qa = grid_points(c0);
    let qb = grid_points(c4);
    let ball = ball_around(qa, qb);
    let v = reduced_log_psi(qa, qb, redundancy_log_psi8(qa, qb, ball), ball);
    store_points(i, 1u, 0u, v.a);
    store_points(i + 4u, 1u, 0u, v.b);
}
