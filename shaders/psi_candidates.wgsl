// psi_candidates.wgsl: ln Psi_k(q) for every (candidate, target) pair, eight candidates per
// invocation, each value written at its candidate's place in the request, candidate-major
// (output[(index - item_offset) * n_targets + k]). CPU twin: fast::psi_candidates.
//
// Culling on the host: each chunk's candidates arrive sorted into tiles of about one workgroup's
// worth of nearby points (PackedScene::candidates_tiled), and for each workgroup's candidates the host has marked the
// factors that can reach their ball (reach::ReachMasks, the CPU path's conservative test). The
// kernel visits only the marked factors: the masks are the same for a whole workgroup, so the
// scene loads stay uniform (one scalar load on lavapipe), and the visits are loops over set bits,
// which lavapipe leaves as soon as no lane has an iteration left (it would run an `if`'s body).
// The loops over words and targets test at their end (`break if`): tested first, each of them ran
// one more pass with every lane masked off, inner loops included (12% more instructions in the
// kernel under callgrind).

// The workgroups' reach masks (binding 6, the side input): per workgroup, reach_words words per
// target, then pose_words() words of previous poses.
@group(0) @binding(6) var<storage, read> reach_masks: array<u32>;

// Words of previous poses per workgroup (at least one, as reach_words is at least one: the host
// pads with empty words so that every word loop below may test at its end).
fn pose_words() -> u32 {
    return max(1u, (params.n_poses + 31u) / 32u);
}

// Candidates c .. c + 3 of this dispatch (past the last: repeats it): their points and request
// indices.
struct IndexedPoints {
    q: Points,
    index: vec4<u32>,
}

fn candidate_points(c: u32) -> IndexedPoints {
    let last = params.n_items - 1u;
    let a = candidates[c];
    let b = candidates[min(c + 1u, last)];
    let d = candidates[min(c + 2u, last)];
    let e = candidates[min(c + 3u, last)];
    let q = Points(
        vec4<f32>(a.position.x, b.position.x, d.position.x, e.position.x),
        vec4<f32>(a.position.y, b.position.y, d.position.y, e.position.y),
        vec4<f32>(a.position.z, b.position.z, d.position.z, e.position.z),
        vec4<f32>(a.position_lo.x, b.position_lo.x, d.position_lo.x, e.position_lo.x),
        vec4<f32>(a.position_lo.y, b.position_lo.y, d.position_lo.y, e.position_lo.y),
        vec4<f32>(a.position_lo.z, b.position_lo.z, d.position_lo.z, e.position_lo.z),
    );
    return IndexedPoints(q, vec4<u32>(a.index, b.index, d.index, e.index));
}

// The redundancy term of eight points: the marked previous poses (from word `at` of the masks).
// The same visit as marked_target_log_psi8's over another array: one function for both would pick
// the array behind a branch, and lavapipe runs both sides of every branch.
fn marked_redundancy_log_psi8(qa: Points, qb: Points, at: u32) -> Halves {
    var acc_a = log_acc_new();
    var acc_b = log_acc_new();
    var w = 0u;
    loop {
        var mask = reach_masks[at + w];
        loop {
            if (mask == 0u) {
                break;
            }
            let pose = poses[w * 32u + firstTrailingBit(mask)].position;
            mask = mask & (mask - 1u);
            log_acc_mul(&acc_a, pose_factor(qa, pose));
            log_acc_mul(&acc_b, pose_factor(qb, pose));
        }
        continuing {
            w = w + 1u;
            break if w >= pose_words();
        }
    }
    return Halves(log_acc_value(acc_a), log_acc_value(acc_b));
}

// ln Psi_k at eight points: the marked parabolas of target k (from word `at` of the masks), in
// ascending order as the CPU twin multiplies them, plus the redundancy term.
fn marked_target_log_psi8(qa: Points, qb: Points, k: u32, at: u32, redundancy_log: Halves) -> Halves {
    let first = targets[k].first_parabola;
    var acc_a = log_acc_new();
    var acc_b = log_acc_new();
    var w = 0u;
    loop {
        var mask = reach_masks[at + w];
        loop {
            if (mask == 0u) {
                break;
            }
            let p = parabolas[first + w * 32u + firstTrailingBit(mask)];
            mask = mask & (mask - 1u);
            log_acc_mul(&acc_a, parabola_factor(qa, p));
            log_acc_mul(&acc_b, parabola_factor(qb, p));
        }
        continuing {
            w = w + 1u;
            break if w >= params.reach_words;
        }
    }
    return Halves(log_acc_value(acc_a) + redundancy_log.a, log_acc_value(acc_b) + redundancy_log.b);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn psi_candidates(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let c = first_item(wg, local, PSI_POINTS_PER_INVOCATION);
    if (c >= params.n_items) {
        return;
    }
    let c4 = min(c + 4u, params.n_items - 1u);
    let ca = candidate_points(c);
    let cb = candidate_points(c4);
    let qa = ca.q;
    let qb = cb.q;
    // Each value at its candidate's place in the request, within this chunk.
    let ia = ca.index - vec4<u32>(params.item_offset);
    let ib = cb.index - vec4<u32>(params.item_offset);
    let group = wg.y * params.groups_x + wg.x;
    let target_words = params.n_targets * params.reach_words;
    let at = group * (target_words + pose_words());
    let redundancy_log = marked_redundancy_log_psi8(qa, qb, at + target_words);
    var k = 0u;
    loop {
        let v = marked_target_log_psi8(qa, qb, k, at + k * params.reach_words, redundancy_log);
        store_rows(c, ia, params.n_targets, k, v.a);
        store_rows(c + 4u, ib, params.n_targets, k, v.b);
        continuing {
            k = k + 1u;
            break if k >= params.n_targets;
        }
    }
}
