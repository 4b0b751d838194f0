//! Every Rust struct shared with WGSL (`src/eval/layout.rs`) has the size and member offsets that naga
//! reflects for its twin in `shaders/common.wgsl`.

use std::mem::{offset_of, size_of};

use permap::testkit::layout::{ArgmaxPartial, Candidate, ClassBelief, MapParams, MapTarget, Parabola, Params, Pose, Target};
use permap::testkit::shaders::common_source;

/// (name, size, [(member, offset)]) of a Rust struct, padding members left out.
macro_rules! rust_layout {
    ($t:ident { $($field:ident),* $(,)? }) => {
        (stringify!($t), size_of::<$t>() as u32, vec![$((stringify!($field), offset_of!($t, $field) as u32)),*])
    };
}

fn wgsl_layout(module: &naga::Module, name: &str) -> Option<(u32, Vec<(String, u32)>)> {
    module.types.iter().find_map(|(_, ty)| match (&ty.name, &ty.inner) {
        (Some(n), naga::TypeInner::Struct { members, span }) if n == name => {
            Some((*span, members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect()))
        }
        _ => None,
    })
}

#[test]
fn shared_structs_match_naga_reflection() {
    let mut source = common_source();
    // ArgmaxPartial lives in common.wgsl too; nothing else to add.
    source.push('\n');
    let module = naga::front::wgsl::parse_str(&source).expect("common.wgsl parses");
    let layouts = vec![
        rust_layout!(Parabola { vertex, inv_w2, axis, scale, vertex_lo, w2, is_smooth }),
        rust_layout!(Pose { position }),
        rust_layout!(Target { position, first_parabola, parabola_count, first_class, cov_a, cov_b }),
        rust_layout!(ClassBelief { x, x_ln_x }),
        rust_layout!(Candidate { position, yaw, position_lo, index }),
        rust_layout!(ArgmaxPartial { value, index }),
        rust_layout!(MapParams {
            origin,
            inv_res,
            origin_lo,
            delta,
            size,
            rays,
            outside_blocks,
            range_cells,
            reach_extra,
            blocks
        }),
        rust_layout!(MapTarget { position, radius }),
        rust_layout!(Params {
            n_targets,
            n_poses,
            n_items,
            item_offset,
            dims,
            selection,
            reduction,
            task,
            redundancy_scale,
            redundancy_inv_two_sigma2,
            n_classes,
            write_all,
            grid_origin,
            nx,
            grid_spacing,
            ny,
            grid_origin_lo,
            vis_offset,
            grid_spacing_lo,
            reach_words,
            nz,
            groups_x,
            partial_offset,
            redundancy_cutoff,
            range,
            cos_half_fov,
            tan_half_hfov,
            tan_half_vfov,
            inv_var_range,
            inv_var_bearing,
            confidence_near,
            confidence_far,
            block_cells,
            n_blocks,
            block_first,
            mask_offset,
            block_counts,
            psi_power,
            min_range
        }),
    ];
    let mut failures = Vec::new();
    for (name, size, members) in layouts {
        let Some((span, wgsl_members)) = wgsl_layout(&module, name) else {
            failures.push(format!("{name}: no WGSL struct of that name in common.wgsl"));
            continue;
        };
        if span != size {
            failures.push(format!("{name}: Rust size {size} bytes, WGSL size {span} bytes"));
        }
        for (field, offset) in &members {
            match wgsl_members.iter().find(|(n, _)| n == field) {
                None => failures.push(format!("{name}.{field}: missing in WGSL")),
                Some((_, o)) if o != offset => failures.push(format!("{name}.{field}: Rust offset {offset}, WGSL offset {o}")),
                _ => {}
            }
        }
        for (n, _) in &wgsl_members {
            if !n.starts_with("_pad") && !members.iter().any(|(f, _)| f == n) {
                failures.push(format!("{name}.{n}: a WGSL member with no Rust twin"));
            }
        }
    }
    assert!(failures.is_empty(), "layout mismatches:\n{}", failures.join("\n"));
}
