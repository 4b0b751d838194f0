// psi_candidates.wgsl: ln Psi_k(q) for every (candidate, target) pair, eight candidates per
// invocation, each value written at its candidate's place in the request, candidate-major
// (output[(index - item_offset) * n_targets + k]). CPU twin: fast::psi_candidates.
//
// Culling on the host: each chunk's candidates arrive sorted into tiles of about one workgroup's
// worth of nearby points (PackedScene::candidates_tiled), and for each workgroup's candidates the
// host has marked the factors that can reach their ball (masks.wgsl). The loop over targets tests
// at its end (`break if`), as the word loops of masks.wgsl do.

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
    return IndexedPoints(candidates_points(a, b, d, e), vec4<u32>(a.index, b.index, d.index, e.index));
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
    let at = group_masks(workgroup_index(wg));
    let redundancy_log = marked_redundancy_log_psi8(qa, qb, at);
    var k = 0u;
    loop {
        let v = marked_target_log_psi8(qa, qb, k, at, redundancy_log);
        store_rows(c, ia, params.n_targets, k, v.a);
        store_rows(c + 4u, ib, params.n_targets, k, v.b);
        continuing {
            k = k + 1u;
            break if k >= params.n_targets;
        }
    }
}
