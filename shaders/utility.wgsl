// utility.wgsl: the fused utility kernel and the argmax. For each candidate and each target:
// visibility (a target that none of an invocation's eight candidates sees costs no factor
// evaluation; with the candidates in a coherent order, none of a SIMD batch's), ln Psi, the gain
// of the task, summed into U(q); then a per-workgroup (max, index) partial, and a second pass
// (argmax_reduce) that reduces a chunk's partials to one. Ties go to the lowest request index.
// CPU twins: eval::cpu::utility, eval::cpu::argmax_reduce.

// The task and the scene's dimension are constants of each utility pipeline (UTILITY_TASK, and
// PLANAR as for every kernel, prepended by src/eval/gpu/shaders.rs): lavapipe runs both sides of every
// branch, so a branch on a uniform parameter would cost the metric gain, the semantic gain and the
// 2D and 3D variants of both on every (candidate, target) pair.

// The lowest value an argmax slot holds (empty lanes; NaN utilities are mapped to it).
const NO_UTILITY: f32 = -3.0e38;
const NO_INDEX: u32 = 0xffffffffu;

// A candidate's camera frame: forward, left and up (2D: forward only, left = forward rotated).
struct View {
    position: vec3<f32>,
    position_lo: vec3<f32>,
    forward: vec3<f32>,
    left: vec3<f32>,
    up: vec3<f32>,
    index: u32, // the candidate's index in the request
}

// The view of candidate `cand`, number c of this dispatch.
fn candidate_view(cand: Candidate, c: u32) -> View {
    let cy = cos(cand.yaw);
    let sy = sin(cand.yaw);
    var pitch = 0.0;
    if (!PLANAR) {
        pitch = bitcast<f32>(side[c]); // the pitches come first in the side input (masks.wgsl)
    }
    let cp = cos(pitch);
    let sp = sin(pitch);
    let forward = vec3<f32>(cp * cy, cp * sy, sp);
    let left = vec3<f32>(-sy, cy, 0.0);
    return View(cand.position, cand.position_lo, forward, left, cross(forward, left), cand.index);
}

// The visibility rule of src/model/sensor.rs (between the minimum range and the range, in the field of
// view); `delta` = target - viewpoint, `r` = |delta|. Branch-free: lavapipe runs every branch anyway,
// and early returns cost it extra masks.
fn target_visible(view: View, delta: vec3<f32>, r: f32) -> bool {
    let in_range = r > 1e-9 && r >= params.min_range && r <= params.range;
    let xf = dot(delta, view.forward);
    // 2D: |wrap(atan2(dy, dx) - yaw)| <= fov/2  <=>  cos(angle) >= cos(fov/2)
    let in_fov_2d = xf >= r * params.cos_half_fov;
    let yl = dot(delta, view.left);
    let zu = dot(delta, view.up);
    let in_fov_3d = xf > 0.0 && abs(yl) <= xf * params.tan_half_hfov && abs(zu) <= xf * params.tan_half_vfov;
    return in_range && select(in_fov_3d, in_fov_2d, PLANAR);
}

// P e for the target's covariance P (symmetric: p00, p01, p02, p11, p12, p22).
fn cov_mul(t: Target, e: vec3<f32>) -> vec3<f32> {
    let p00 = t.cov_a.x;
    let p01 = t.cov_a.y;
    let p02 = t.cov_a.z;
    let p11 = t.cov_a.w;
    let p12 = t.cov_b.x;
    let p22 = t.cov_b.y;
    return vec3<f32>(
        p00 * e.x + p01 * e.y + p02 * e.z,
        p01 * e.x + p11 * e.y + p12 * e.z,
        p02 * e.x + p12 * e.y + p22 * e.z,
    );
}

// Metric gain: 1/2 ln det(I + P J / Psi) in closed form, with J = sum_i w_i e_i e_i^T over an
// orthonormal basis e_i (range, bearing[, elevation]) and M = E^T P E.
fn metric_gain(t: Target, delta: vec3<f32>, r: f32, inv_psi: f32) -> f32 {
    let det_p = t.cov_b.z;
    let w0 = params.inv_var_range;
    if (PLANAR) {
        let e0 = delta / r;
        let e1 = vec3<f32>(-e0.y, e0.x, 0.0);
        let w1 = params.inv_var_bearing / (r * r);
        let m00 = dot(e0, cov_mul(t, e0));
        let m11 = dot(e1, cov_mul(t, e1));
        let trace = (w0 * m00 + w1 * m11) * inv_psi;
        let det = det_p * w0 * w1 * inv_psi * inv_psi;
        return 0.5 * log1p_f32(max(trace + det, 0.0));
    }
    let rho = length(delta.xy);
    if (!(rho >= 1e-9)) {
        return 0.0;
    }
    let e0 = delta / r;
    let e1 = vec3<f32>(-delta.y / rho, delta.x / rho, 0.0);
    let e2 = vec3<f32>(-delta.x * delta.z / (rho * r), -delta.y * delta.z / (rho * r), rho / r);
    let w1 = params.inv_var_bearing / (rho * rho);
    let w2 = params.inv_var_bearing / (r * r);
    let pe0 = cov_mul(t, e0);
    let pe1 = cov_mul(t, e1);
    let pe2 = cov_mul(t, e2);
    let m00 = dot(e0, pe0);
    let m11 = dot(e1, pe1);
    let m22 = dot(e2, pe2);
    let m01 = dot(e0, pe1);
    let m02 = dot(e0, pe2);
    let m12 = dot(e1, pe2);
    let i1 = (w0 * m00 + w1 * m11 + w2 * m22) * inv_psi;
    let i2 = (w0 * w1 * (m00 * m11 - m01 * m01) + w0 * w2 * (m00 * m22 - m02 * m02)
        + w1 * w2 * (m11 * m22 - m12 * m12)) * inv_psi * inv_psi;
    let i3 = det_p * w0 * w1 * w2 * inv_psi * inv_psi * inv_psi;
    return 0.5 * log1p_f32(max(i1 + i2 + i3, 0.0));
}

// Semantic gain: H(x) - sum_c x_c H(fuse(x, m^(c), alpha)) with the O(1)-per-class closed form:
// m^(c) is p on c and q elsewhere, so with a = p^alpha, b = q^alpha, Z = b + (a - b) x_c,
// H_c = ln Z - (b (S - x_c ln x_c) + b (1 - x_c) ln b + a (x_c ln x_c + x_c ln a)) / Z,  S = sum x ln x.
// The gain may be negative (the fusion is not a Bayes update over outcomes); it is not clamped.
fn semantic_gain(t: Target, r: f32, inv_psi: f32) -> f32 {
    let n = params.n_classes;
    let p = params.confidence_near + (params.confidence_far - params.confidence_near) * min(r / params.range, 1.0);
    let q = (1.0 - p) / f32(n - 1u);
    let ln_a = inv_psi * log(p);
    let ln_b = inv_psi * log(q);
    let a = exp(ln_a);
    let b = exp(ln_b);
    let entropy = t.cov_b.w;
    let s = -entropy;
    var expected = 0.0;
    for (var c = 0u; c < n; c = c + 1u) {
        let belief = classes[t.first_class + c];
        let x = belief.x;
        let z = b + (a - b) * x;
        let h = log(z) - (b * (s - belief.x_ln_x) + b * (1.0 - x) * ln_b + a * (belief.x_ln_x + x * ln_a)) / z;
        expected = expected + x * h;
    }
    return entropy - expected;
}

// The gain of the task for one candidate and target (meaningless where the target is not visible).
fn task_gain(t: Target, delta: vec3<f32>, r: f32, inv_psi: f32) -> f32 {
    if (UTILITY_TASK == TASK_METRIC) {
        return metric_gain(t, delta, r, inv_psi);
    }
    return semantic_gain(t, r, inv_psi);
}

// Four candidates of this dispatch: their views and their points.
struct Group {
    v0: View,
    v1: View,
    v2: View,
    v3: View,
    q: Points,
}

// Candidates c .. c + 3 of this dispatch (indices past the last candidate repeat it); one
// storage-buffer load each (on lavapipe each is a loop over the SIMD lanes).
fn candidate_group(c: u32) -> Group {
    let last = params.n_items - 1u;
    let i = min(vec4<u32>(c) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(last));
    let a = candidates[i.x];
    let b = candidates[i.y];
    let d = candidates[i.z];
    let e = candidates[i.w];
    let q = candidates_points(a, b, d, e);
    return Group(candidate_view(a, i.x), candidate_view(b, i.y), candidate_view(d, i.z), candidate_view(e, i.w), q);
}

// One target as four candidates see it: target - viewpoint, its length, visibility.
struct Sight {
    d0: vec3<f32>,
    d1: vec3<f32>,
    d2: vec3<f32>,
    d3: vec3<f32>,
    r: vec4<f32>,
    visible: vec4<bool>,
}

fn group_sight(g: Group, target_position: vec3<f32>) -> Sight {
    let d0 = target_position - (g.v0.position + g.v0.position_lo);
    let d1 = target_position - (g.v1.position + g.v1.position_lo);
    let d2 = target_position - (g.v2.position + g.v2.position_lo);
    let d3 = target_position - (g.v3.position + g.v3.position_lo);
    let r = vec4<f32>(length(d0), length(d1), length(d2), length(d3));
    let visible = vec4<bool>(
        target_visible(g.v0, d0, r.x),
        target_visible(g.v1, d1, r.y),
        target_visible(g.v2, d2, r.z),
        target_visible(g.v3, d3, r.w),
    );
    return Sight(d0, d1, d2, d3, r, visible);
}

// The gains of one target for four candidates (0 where it is not visible).
fn group_gains(t: Target, s: Sight, inv_psi: vec4<f32>) -> vec4<f32> {
    let gains = vec4<f32>(
        task_gain(t, s.d0, s.r.x, inv_psi.x),
        task_gain(t, s.d1, s.r.y, inv_psi.y),
        task_gain(t, s.d2, s.r.z, inv_psi.z),
        task_gain(t, s.d3, s.r.w, inv_psi.w),
    );
    return select(vec4<f32>(0.0), gains, s.visible);
}

// Whether some candidate of `g` sees the target at `target_position`.
fn group_sees(g: Group, target_position: vec3<f32>) -> bool {
    return any(group_sight(g, target_position).visible);
}

// h of target k from candidates first .. first + 3 (past the last: the last), as the visibility
// pairs' pass wrote it (0 for the pairs it did not list: beyond range or out of view).
fn listed_hidden4(first: u32, k: u32) -> vec4<f32> {
    let last = params.n_items - 1u;
    let i = min(vec4<u32>(first) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(last)) * params.n_targets + k + params.vis_offset;
    return vec4<f32>(output[i.x], output[i.y], output[i.z], output[i.w]);
}

// U(q) of the eight candidates of groups ga and gb, the factors culled by the workgroup's masks
// from word `at` (masks.wgsl). First the targets some of them see (a bit set per 32 targets),
// then ln Psi and the gains of those targets only. The second part is a loop over the set bits,
// not an `if` per target: lavapipe runs the body of an `if` even when no lane takes it, but
// leaves a loop as soon as no lane has an iteration left, so a target that none of a SIMD batch's
// candidates sees costs only its visibility test.
fn candidate_utilities(c: u32, ga: Group, gb: Group, at: u32) -> Halves {
    var redundancy_log = Halves(vec4<f32>(0.0), vec4<f32>(0.0));
    var have_redundancy = false;
    var ua = vec4<f32>(0.0);
    var ub = vec4<f32>(0.0);
    for (var base = 0u; base < params.n_targets; base = base + 32u) {
        let end = min(base + 32u, params.n_targets);
        var seen = 0u;
        for (var k = base; k < end; k = k + 1u) {
            // Only the position (on lavapipe every loaded member is a gather).
            let target_position = targets[k].position;
            let sees = group_sees(ga, target_position) || group_sees(gb, target_position);
            seen = seen | select(0u, 1u << (k - base), sees);
        }
        if (seen != 0u && !have_redundancy) {
            redundancy_log = marked_redundancy_log_psi8(ga.q, gb.q, at);
            have_redundancy = true;
        }
        // Ascending k, as the CPU twin sums them.
        loop {
            if (seen == 0u) {
                break;
            }
            let k = base + firstTrailingBit(seen);
            seen = seen & (seen - 1u);
            let t = targets[k];
            var sa = group_sight(ga, t.position);
            var sb = group_sight(gb, t.position);
            var l = marked_target_log_psi8(ga.q, gb.q, k, at, redundancy_log);
            if (VISIBILITY) {
                // h of the candidates that see the target (the visibility pairs' pass cast their
                // rays); a fully hidden one gains nothing.
                let ha = select(vec4<f32>(0.0), listed_hidden4(c, k), sa.visible);
                let hb = select(vec4<f32>(0.0), listed_hidden4(c + 4u, k), sb.visible);
                l = Halves(l.a + visibility_log(ha), l.b + visibility_log(hb));
                sa.visible = sa.visible & (ha < vec4<f32>(1.0));
                sb.visible = sb.visible & (hb < vec4<f32>(1.0));
            }
            // 1 / Psi^p: the scene's psi_power scales ln Psi (MODEL.md).
            ua = ua + group_gains(t, sa, exp(-l.a * params.psi_power));
            ub = ub + group_gains(t, sb, exp(-l.b * params.psi_power));
        }
    }
    return Halves(ua, ub);
}

// The better of `best` and the candidates c .. c + 3 of `g` with utilities `us` (by argmax_better
// on the request indices; the candidates arrive in a coherent order, see
// PackedScene::coherent_order).
fn best_of_four(best: ArgmaxPartial, c: u32, g: Group, us: vec4<f32>) -> ArgmaxPartial {
    let n = params.n_items;
    var b = best;
    if (c < n && argmax_better(us.x, g.v0.index, b.value, b.index)) {
        b = ArgmaxPartial(us.x, g.v0.index);
    }
    if (c + 1u < n && argmax_better(us.y, g.v1.index, b.value, b.index)) {
        b = ArgmaxPartial(us.y, g.v1.index);
    }
    if (c + 2u < n && argmax_better(us.z, g.v2.index, b.value, b.index)) {
        b = ArgmaxPartial(us.z, g.v2.index);
    }
    if (c + 3u < n && argmax_better(us.w, g.v3.index, b.value, b.index)) {
        b = ArgmaxPartial(us.w, g.v3.index);
    }
    return b;
}

// Whether (v1, i1) beats (v2, i2): larger value, ties to the lower index.
fn argmax_better(v1: f32, i1: u32, v2: f32, i2: u32) -> bool {
    return v1 > v2 || (v1 == v2 && i1 < i2);
}

// One (value, index) slot per invocation, for both reductions (REDUCE_SIZE >= WORKGROUP_SIZE).
var<workgroup> wg_value: array<f32, REDUCE_SIZE>;
var<workgroup> wg_index: array<u32, REDUCE_SIZE>;

// The best (by argmax_better) of the `size` pairs the invocations of a workgroup hold, `local`
// holding (value, index): a tree reduction in workgroup memory. Every invocation gets the winner.
fn workgroup_argmax(local: u32, size: u32, value: f32, index: u32) -> ArgmaxPartial {
    wg_value[local] = value;
    wg_index[local] = index;
    workgroupBarrier();
    for (var s = size / 2u; s > 0u; s = s / 2u) {
        if (local < s && argmax_better(wg_value[local + s], wg_index[local + s], wg_value[local], wg_index[local])) {
            wg_value[local] = wg_value[local + s];
            wg_index[local] = wg_index[local + s];
        }
        workgroupBarrier();
    }
    return ArgmaxPartial(wg_value[0], wg_index[0]);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn utility(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let c = first_item(wg, local, UTILITY_POINTS_PER_INVOCATION);
    let group = workgroup_index(wg);
    var u = NO_UTILITY;
    var index = NO_INDEX;
    if (c < params.n_items) {
        let ga = candidate_group(c);
        let gb = candidate_group(c + 4u);
        let us = candidate_utilities(c, ga, gb, group_masks(group));
        // NaN utilities lose to everything.
        let ua = select(vec4<f32>(NO_UTILITY), us.a, us.a >= vec4<f32>(NO_UTILITY));
        let ub = select(vec4<f32>(NO_UTILITY), us.b, us.b >= vec4<f32>(NO_UTILITY));
        if (params.write_all != 0u) {
            store_points(c, 1u, 0u, ua);
            store_points(c + 4u, 1u, 0u, ub);
        }
        let best = best_of_four(best_of_four(ArgmaxPartial(NO_UTILITY, NO_INDEX), c, ga, ua), c + 4u, gb, ub);
        u = best.value;
        index = best.index;
    }
    let winner = workgroup_argmax(local, WORKGROUP_SIZE, u, index);
    // A 2D dispatch may have workgroups past the end: they must not overwrite the result slots.
    if (local == 0u && group * UTILITY_ITEMS_PER_WORKGROUP < params.n_items) {
        partials[group] = winner;
    }
}

// One workgroup: reduces the partials of a chunk (ceil(n_items / UTILITY_ITEMS_PER_WORKGROUP) of them) and
// writes the winner to partials[partial_offset].
@compute @workgroup_size(REDUCE_SIZE)
fn argmax_reduce(@builtin(local_invocation_index) local: u32) {
    let n = (params.n_items + UTILITY_ITEMS_PER_WORKGROUP - 1u) / UTILITY_ITEMS_PER_WORKGROUP;
    var v = NO_UTILITY;
    var index = NO_INDEX;
    for (var i = local; i < n; i = i + REDUCE_SIZE) {
        let p = partials[i];
        if (argmax_better(p.value, p.index, v, index)) {
            v = p.value;
            index = p.index;
        }
    }
    let winner = workgroup_argmax(local, REDUCE_SIZE, v, index);
    if (local == 0u) {
        partials[params.partial_offset] = winner;
    }
}
