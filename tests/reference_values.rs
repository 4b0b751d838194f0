//! The f64 reference against values computed by hand from MODEL.md.
//!
//! Set-up used throughout: target at the origin with radius 0.2, occluder at (1, 0) with radius 0.3,
//! so the occlusion parabola has vertex (1, 0), axis +x and width w = 2·(0.2 + 0.3) = 1 (w² = 1).
//! A point at distance `a` along the axis and `c` off it is inside when c² < a (since w² = 1).

use approx::assert_relative_eq;
use permap::model::factors::{log_psi, parabola_factor, psi};
use permap::scene::{Profile, Scene, Vec3};

fn scene(json: &str) -> Scene {
    Scene::from_json_str(json, "test.json").expect("a valid test scene")
}

/// Only the occlusion family on, one target, one occluder.
fn occlusion_scene(profile: &str) -> Scene {
    scene(&format!(
        r#"{{"dims": 2, "targets": [{{"position": [0, 0], "radius": 0.2}}],
            "occluders": [{{"position": [1, 0], "radius": 0.3}}],
            "factors": {{"light": {{"enabled": false}}, "redundancy": {{"enabled": false}}, "profile": "{profile}"}}}}"#
    ))
}

fn at(x: f64, y: f64) -> Vec3 {
    Vec3::new(x, y, 0.0)
}

#[test]
fn occlusion_on_the_axis_is_one_plus_delta() {
    let s = occlusion_scene("paper");
    assert_eq!(psi(&s, 0, &at(3.0, 0.0)), 4.0);
    assert_eq!(psi(&s, 0, &at(1.5, 0.0)), 4.0);
}

#[test]
fn occlusion_at_the_vertex_and_outside_is_exactly_one() {
    let s = occlusion_scene("paper");
    // The vertex itself (a = 0: outside, no division by zero).
    assert_eq!(psi(&s, 0, &at(1.0, 0.0)), 1.0);
    // Between the target and the occluder (a < 0).
    assert_eq!(psi(&s, 0, &at(0.5, 0.0)), 1.0);
    // Off to the side: a = 2, c² = 4 > a·w² = 2.
    assert_eq!(psi(&s, 0, &at(3.0, 2.0)), 1.0);
    // The target's own position.
    assert_eq!(psi(&s, 0, &at(0.0, 0.0)), 1.0);
}

#[test]
fn occlusion_inside_off_axis() {
    let s = occlusion_scene("paper");
    // a = 2, c = 0.5: f = 1 + 3·exp(-0.25 / 2) = 1 + 3·exp(-0.125).
    assert_relative_eq!(psi(&s, 0, &at(3.0, 0.5)), 3.6474907077537866, max_relative = 1e-14);
    // The parabola is symmetric about its axis.
    assert_relative_eq!(psi(&s, 0, &at(3.0, -0.5)), 3.6474907077537866, max_relative = 1e-14);
}

#[test]
fn occlusion_both_sides_of_the_boundary() {
    let s = occlusion_scene("paper");
    // a = 2: the boundary is at c = √2 ≈ 1.41421.
    // Just inside, c = 1.414: f = 1 + 3·exp(-1.414² / 2).
    assert_relative_eq!(psi(&s, 0, &at(3.0, 1.414)), 2.10397167262121, max_relative = 1e-13);
    // Just outside, c = 1.415: exactly 1 (the paper's profile jumps there).
    assert_eq!(psi(&s, 0, &at(3.0, 1.415)), 1.0);
}

#[test]
fn smooth_profile_is_continuous_and_keeps_the_axis_value() {
    let s = occlusion_scene("smooth");
    // On the axis: (1 - e^{-w²}) / (1 - e^{-w²}) = 1, so still 1 + δ.
    assert_relative_eq!(psi(&s, 0, &at(3.0, 0.0)), 4.0, max_relative = 1e-14);
    // a = 2, c = 0.5: 1 + 3·(e^{-0.125} - e^{-1}) / (1 - e^{-1}).
    assert_relative_eq!(psi(&s, 0, &at(3.0, 0.5)), 3.442338510711498, max_relative = 1e-14);
    // Both sides of the boundary are close to 1 (no jump).
    let inside = psi(&s, 0, &at(3.0, 2f64.sqrt() - 4e-6));
    let outside = psi(&s, 0, &at(3.0, 2f64.sqrt() + 6e-6));
    assert!(inside >= 1.0 && inside - 1.0 < 1e-4, "inside the boundary: {inside}");
    assert_eq!(outside, 1.0);
    // Outside and at the vertex: exactly 1.
    assert_eq!(psi(&s, 0, &at(1.0, 0.0)), 1.0);
    assert_eq!(psi(&s, 0, &at(3.0, 2.0)), 1.0);
}

#[test]
fn point_light_backlighting() {
    // Light at (-2, 0) shining on the target at the origin: axis +x from the target, w = 3.
    let s = scene(
        r#"{"dims": 2, "targets": [{"position": [0, 0]}], "lights": [{"position": [-2, 0]}],
            "factors": {"occlusion": {"enabled": false}, "redundancy": {"enabled": false}}}"#,
    );
    assert_relative_eq!(psi(&s, 0, &at(2.0, 0.0)), 3.0, max_relative = 1e-15);
    // a = 2, c² = 1: 1 + 2·exp(-1/2).
    assert_relative_eq!(psi(&s, 0, &at(2.0, 1.0)), 2.213061319425267, max_relative = 1e-14);
    // On the light's side of the target: 1.
    assert_eq!(psi(&s, 0, &at(-1.0, 0.0)), 1.0);
    // Vertex (the target itself): 1.
    assert_eq!(psi(&s, 0, &at(0.0, 0.0)), 1.0);
}

#[test]
fn directional_light_backlighting() {
    // Light travelling along -y: the camera is behind the target (below it) looking into the light.
    let s = scene(
        r#"{"dims": 2, "targets": [{"position": [0, 0]}], "lights": [{"direction": [0, -5]}],
            "factors": {"occlusion": {"enabled": false}, "redundancy": {"enabled": false}}}"#,
    );
    assert_relative_eq!(psi(&s, 0, &at(0.0, -2.0)), 3.0, max_relative = 1e-15);
    assert_eq!(psi(&s, 0, &at(0.0, 2.0)), 1.0);
}

#[test]
fn redundancy_of_previous_poses() {
    let s = scene(
        r#"{"dims": 2, "targets": [{"position": [0, 0]}], "previous_poses": [{"position": [1, 1], "heading": 2.0}],
            "factors": {"occlusion": {"enabled": false}, "light": {"enabled": false}}}"#,
    );
    assert_eq!(psi(&s, 0, &at(1.0, 1.0)), 4.0);
    // |q - p|² = 0.01, 2σ² = 0.02: 1 + 3·exp(-1/2).
    assert_relative_eq!(psi(&s, 0, &at(1.1, 1.0)), 2.8195919791379005, max_relative = 1e-14);
    // Far away: exactly 1 (the exponential underflows to 0).
    assert_eq!(psi(&s, 0, &at(9.0, 9.0)), 1.0);
}

#[test]
fn psi_is_the_product_of_the_factors_and_families_switch_off() {
    let json = |occ: bool, light: bool, red: bool| {
        format!(
            r#"{{"dims": 2, "targets": [{{"position": [0, 0], "radius": 0.2}}],
                "occluders": [{{"position": [1, 0], "radius": 0.3}}],
                "lights": [{{"position": [-2, 0]}}],
                "previous_poses": [{{"position": [3.1, 0.5]}}],
                "factors": {{"occlusion": {{"enabled": {occ}}}, "light": {{"enabled": {light}}}, "redundancy": {{"enabled": {red}}}}}}}"#
        )
    };
    let q = at(3.0, 0.5);
    let occ = 3.6474907077537866; // as in occlusion_inside_off_axis
    let light = 1.0 + 2.0 * (-0.25f64 / 3.0).exp(); // a = 3, c² = 0.25, w = 3 (inside: 0.25/9 < 3)
    let red = 1.0 + 3.0 * (-0.01f64 / 0.02).exp(); // |q - p|² = 0.01
    let complete = scene(&json(true, true, true));
    assert_relative_eq!(psi(&complete, 0, &q), occ * light * red, max_relative = 1e-13);
    assert_relative_eq!(log_psi(&complete, 0, &q), occ.ln() + light.ln() + red.ln(), max_relative = 1e-13);
    assert_relative_eq!(psi(&scene(&json(true, false, false)), 0, &q), occ, max_relative = 1e-14);
    assert_relative_eq!(psi(&scene(&json(false, true, false)), 0, &q), light, max_relative = 1e-14);
    assert_relative_eq!(psi(&scene(&json(false, false, true)), 0, &q), red, max_relative = 1e-14);
    // Basic: every family off, Ψ ≡ 1.
    let basic = scene(&json(false, false, false));
    for p in [q, at(1.5, 0.0), at(-5.0, 3.0)] {
        assert_eq!(psi(&basic, 0, &p), 1.0);
    }
}

#[test]
fn many_factors_do_not_overflow() {
    // 400 previous poses on top of each other: Ψ = 4^400 ≈ 1e241, still finite in f64, and ln Ψ exact.
    let poses: Vec<String> = (0..400).map(|_| r#"{"position": [1, 1]}"#.to_string()).collect();
    let s = scene(&format!(r#"{{"dims": 2, "targets": [{{"position": [0, 0]}}], "previous_poses": [{}]}}"#, poses.join(",")));
    let l = log_psi(&s, 0, &at(1.0, 1.0));
    assert_relative_eq!(l, 400.0 * 4f64.ln(), max_relative = 1e-13);
    assert!(psi(&s, 0, &at(1.0, 1.0)).is_finite());
}

#[test]
fn planar_3d_scene_equals_its_2d_twin() {
    let two = scene(
        r#"{"dims": 2, "targets": [{"position": [2, 3], "radius": 0.2}, {"position": [6, 6], "radius": 0.4}],
            "occluders": [{"position": [4, 4], "radius": 0.4}, {"position": [5, 7], "radius": 0.2}],
            "lights": [{"position": [9, 1]}, {"direction": [0, -1]}],
            "previous_poses": [{"position": [1, 1], "heading": 0.5}, {"position": [4.5, 5], "heading": 1.0}],
            "factors": {"redundancy": {"sigma": 0.8}}}"#,
    );
    let three = scene(
        r#"{"dims": 3, "targets": [{"position": [2, 3, 0], "radius": 0.2}, {"position": [6, 6, 0], "radius": 0.4}],
            "occluders": [{"position": [4, 4, 0], "radius": 0.4}, {"position": [5, 7, 0], "radius": 0.2}],
            "lights": [{"position": [9, 1, 0]}, {"direction": [0, -1, 0]}],
            "previous_poses": [{"position": [1, 1, 0], "yaw": 0.5, "pitch": 0}, {"position": [4.5, 5, 0], "yaw": 1.0, "pitch": 0}],
            "factors": {"redundancy": {"sigma": 0.8}}}"#,
    );
    let mut nontrivial = 0;
    for i in 0..60 {
        for j in 0..60 {
            let q = at(i as f64 / 6.0, j as f64 / 6.0);
            for k in 0..2 {
                let a = log_psi(&two, k, &q);
                let b = log_psi(&three, k, &q);
                assert_eq!(a, b, "target {k} at {q:?}");
                if a > 0.0 {
                    nontrivial += 1;
                }
            }
        }
    }
    assert!(nontrivial > 500, "the comparison must cover points where factors act ({nontrivial})");
}

#[test]
fn parabola_is_rotationally_symmetric_in_3d() {
    let s = scene(
        r#"{"dims": 3, "targets": [{"position": [0, 0, 0], "radius": 0.2}],
            "occluders": [{"position": [1, 0, 0], "radius": 0.3}],
            "factors": {"light": {"enabled": false}, "redundancy": {"enabled": false}}}"#,
    );
    let a = psi(&s, 0, &Vec3::new(3.0, 0.5, 0.0));
    let b = psi(&s, 0, &Vec3::new(3.0, 0.0, 0.5));
    let c = psi(&s, 0, &Vec3::new(3.0, 0.3, 0.4));
    assert_relative_eq!(a, 3.6474907077537866, max_relative = 1e-14);
    assert_relative_eq!(b, a, max_relative = 1e-14);
    assert_relative_eq!(c, a, max_relative = 1e-14);
}

#[test]
fn parabola_factor_never_divides_by_zero() {
    let v = Vec3::zeros();
    let u = Vec3::new(0.0, 1.0, 0.0);
    for q in [Vec3::zeros(), Vec3::new(1e-300, 0.0, 0.0), Vec3::new(0.0, -1e-300, 0.0)] {
        let f = parabola_factor(&q, &v, &u, 1.0, 3.0, Profile::Paper);
        assert!(f.is_finite() && f >= 1.0, "{f} at {q:?}");
    }
}
