// masks.wgsl: the reach masks the host computed per workgroup (reach::ReachMasks, the CPU path's
// conservative f64 culling test), and the visits of the factors they mark. Appended to common.wgsl
// by every kernel: the factors are culled on the host, per workgroup.
//
// The masks are the same for a whole workgroup, so the scene loads stay uniform (one scalar load
// on lavapipe), and the visits are loops over set bits, which lavapipe leaves as soon as no lane
// has an iteration left (it would run an `if`'s body). The loops over words test at their end
// (`break if`): BENCHMARKS.md#bottom-tested-loops-in-kernels-break-if.

// Binding 6, the side input: the workgroups' reach masks from word params.mask_offset (the
// utility's pitches, as f32 bits, before them in 3D). Per workgroup, reach_words words per target,
// then pose_words() words of previous poses.
@group(0) @binding(6) var<storage, read> side: array<u32>;

// Words of previous poses per workgroup (at least one, as reach_words is at least one: the host
// pads with empty words so that every word loop below may test at its end).
fn pose_words() -> u32 {
    return max(1u, (params.n_poses + 31u) / 32u);
}

// The first word of workgroup `group`'s masks.
fn group_masks(group: u32) -> u32 {
    return params.mask_offset + group * (params.n_targets * params.reach_words + pose_words());
}

// The redundancy term of eight points: the previous poses marked in the workgroup's masks (from
// word `group_at`, after the targets' words). The same visit as marked_target_log_psi8's over
// another array: one function for both would pick the array behind a branch, and lavapipe runs
// both sides of every branch.
fn marked_redundancy_log_psi8(qa: Points, qb: Points, group_at: u32) -> Halves {
    let at = group_at + params.n_targets * params.reach_words;
    var acc_a = log_acc_new();
    var acc_b = log_acc_new();
    // The logs of the small factors, summed with Kahan's compensation.
    var small_a = vec4<f32>(0.0);
    var small_b = vec4<f32>(0.0);
    var comp_a = vec4<f32>(0.0);
    var comp_b = vec4<f32>(0.0);
    var w = 0u;
    loop {
        var mask = side[at + w];
        loop {
            if (mask == 0u) {
                break;
            }
            let pose = poses[w * 32u + firstTrailingBit(mask)].position;
            mask = mask & (mask - 1u);
            let ta = pose_terms(qa, pose);
            let tb = pose_terms(qb, pose);
            log_acc_mul(&acc_a, ta.factor);
            log_acc_mul(&acc_b, tb.factor);
            let term_a = ta.small_log - comp_a;
            let term_b = tb.small_log - comp_b;
            let sum_a = small_a + term_a;
            let sum_b = small_b + term_b;
            comp_a = (sum_a - small_a) - term_a;
            comp_b = (sum_b - small_b) - term_b;
            small_a = sum_a;
            small_b = sum_b;
        }
        continuing {
            w = w + 1u;
            break if w >= pose_words();
        }
    }
    return Halves(log_acc_value(acc_a) + small_a, log_acc_value(acc_b) + small_b);
}

// ln Psi_k at eight points: the parabolas of target k marked in the workgroup's masks (from word
// `group_at`), in ascending order as the CPU twin multiplies them, plus the redundancy term.
fn marked_target_log_psi8(qa: Points, qb: Points, k: u32, group_at: u32, redundancy_log: Halves) -> Halves {
    let at = group_at + k * params.reach_words;
    let first = targets[k].first_parabola;
    var acc_a = log_acc_new();
    var acc_b = log_acc_new();
    var w = 0u;
    loop {
        var mask = side[at + w];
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
