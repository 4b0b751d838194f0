// psi_candidates.wgsl: ln Psi_k(q) for every (candidate, target) pair, eight candidates per
// invocation, candidate-major, each candidate's row at its place in the chunk's tiled order
// (output[c * n_targets + k] for the chunk's candidate c); the host puts every row back at its
// candidate's place in the request as it reads them
// (BENCHMARKS.md#tiled-candidate-order-and-side-by-side-rows). CPU twin: src/eval/cpu/psi_candidates.rs.
//
// Culling on the host: each chunk's candidates arrive sorted into tiles of about one workgroup's
// worth of nearby points (PackedScene::candidates_tiled), and for each workgroup's candidates the
// host has marked the factors that can reach their ball (masks.wgsl). The loop over targets tests
// at its end (`break if`), as the word loops of masks.wgsl do.
//
// With a map, the visibility factor is a second dispatch, `visibility_pairs`, over the pairs
// within the sensor's range that the host listed: one invocation per pair, the pairs of a target
// next to each other in the tiled order, so that the lanes of a SIMD group (or warp) cast rays of
// similar length through nearby cells instead of idling while one lane's rays run.

// The points of candidates c .. c + 3 of this dispatch (past the last: repeats it).
fn candidate_points(c: u32) -> Points {
    let last = params.n_items - 1u;
    let a = candidates[c];
    let b = candidates[min(c + 1u, last)];
    let d = candidates[min(c + 2u, last)];
    let e = candidates[min(c + 3u, last)];
    return candidates_points(a, b, d, e);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn psi_candidates(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let c = first_item(wg, local, PSI_POINTS_PER_INVOCATION);
    if (c >= params.n_items) {
        return;
    }
    let c4 = min(c + 4u, params.n_items - 1u);
    let qa = candidate_points(c);
    let qb = candidate_points(c4);
    let at = group_masks(workgroup_index(wg));
    let redundancy_log = marked_redundancy_log_psi8(qa, qb, at);
    var k = 0u;
    loop {
        // ln Psi^p: the scene's psi_power scales each target's ln Psi (MODEL.md).
        let v = marked_target_log_psi8(qa, qb, k, at, redundancy_log);
        // Rows c .. c + 7 of the chunk's output.
        store_points(c, params.n_targets, k, v.a * params.psi_power);
        store_points(c + 4u, params.n_targets, k, v.b * params.psi_power);
        continuing {
            k = k + 1u;
            break if k >= params.n_targets;
        }
    }
}

// The visibility factor of every listed pair: word params.mask_offset + i of the side input is
// pair i's place in the output (row * n_targets + target), params.n_items the pairs. p ln f_v is
// added to the ln Psi^p output (params.vis_offset = 0), or h written from params.vis_offset on (the
// utility's, in a region cleared before).
@compute @workgroup_size(WORKGROUP_SIZE)
fn visibility_pairs(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = workgroup_index(wg) * WORKGROUP_SIZE + local;
    if (i >= params.n_items) {
        return;
    }
    let at = side[params.mask_offset + i];
    let c = candidates[at / params.n_targets];
    let h = hidden_fraction(c.position, c.position_lo, at % params.n_targets);
    if (params.vis_offset != 0u) {
        output[params.vis_offset + at] = h;
    } else if (h > 0.0) {
        output[at] = output[at] + params.psi_power * log(1.0 + map_params.delta * h);
    }
}
