//! The `f64` reference of the perceptual map, written straight from MODEL.md.
//!
//! It shares no code with the shaders or the fast CPU path, so that their agreement with it means
//! something. Clarity before speed: one factor at a time, in the scene's own coordinates.

use crate::scene::Grid;
use crate::scene::{Light, Profile, Scene, Vec3, Viewpoint};
use crate::vocab::{Reduction, TargetSelection};

/// One parabola factor (occlusion or back-lighting) at `q`: vertex `v`, unit axis `u`, width `w`,
/// strength `delta`.
pub fn parabola_factor(q: &Vec3, v: &Vec3, u: &Vec3, w: f64, delta: f64, profile: Profile) -> f64 {
    let d = q - v;
    let a = d.dot(u);
    let c2 = (d.norm_squared() - a * a).max(0.0);
    // `c2 / w² < a` implies `a > 0`; at the vertex (a = 0) the point is outside.
    if c2 / (w * w) < a {
        match profile {
            Profile::Paper => 1.0 + delta * (-c2 / a).exp(),
            Profile::Smooth => {
                // (e^{-c²/a} - e^{-w²}) / (1 - e^{-w²}), with expm1 so that a narrow parabola
                // (w² ≪ 1) does not cancel.
                let edge = (-(w * w)).exp_m1();
                1.0 + delta * (((-c2 / a).exp_m1() - edge) / -edge).max(0.0)
            }
        }
    } else {
        1.0
    }
}

/// The signed distance of `q` to a parabola's boundary, `c²/w² - a`, and the boundary tolerance
/// `1e-5·(1 + |d|²)` of MODEL.md's equivalence rule.
pub fn parabola_margin(q: &Vec3, v: &Vec3, u: &Vec3, w: f64) -> (f64, f64) {
    let d = q - v;
    let a = d.dot(u);
    let c2 = (d.norm_squared() - a * a).max(0.0);
    (c2 / (w * w) - a, 1e-5 * (1.0 + d.norm_squared()))
}

/// The vertex and axis of the occlusion of `target` by `occluder` (MODEL.md's sign convention).
pub fn occlusion_axis(target: &Vec3, occluder: &Vec3) -> (Vec3, Vec3) {
    (*occluder, (occluder - target).normalize())
}

/// The vertex and axis of the back-lighting of `target` by `light`.
pub fn light_axis(target: &Vec3, light: &Light) -> (Vec3, Vec3) {
    let u = match light {
        Light::Point { position } => (target - position).normalize(),
        Light::Directional { direction } => direction.normalize(),
    };
    (*target, u)
}

/// The redundancy factor of a previous pose at `p` seen from `q`.
pub fn redundancy_factor(q: &Vec3, p: &Vec3, delta: f64, sigma: f64) -> f64 {
    1.0 + delta * (-(q - p).norm_squared() / (2.0 * sigma * sigma)).exp()
}

/// The parabolas (vertex, axis, width, delta) that act on target `k`, in the scene's order:
/// occluders first, then lights, each family only if enabled.
pub fn parabolas_of(scene: &Scene, k: usize) -> Vec<(Vec3, Vec3, f64, f64)> {
    let t = &scene.targets[k].position;
    let f = &scene.factors;
    let mut out = Vec::new();
    if f.occlusion.enabled {
        for (j, o) in scene.occluders.iter().enumerate() {
            let (v, u) = occlusion_axis(t, &o.position);
            out.push((v, u, scene.occlusion_width(k, j), f.occlusion.delta));
        }
    }
    if f.light.enabled {
        for light in &scene.lights {
            let (v, u) = light_axis(t, light);
            out.push((v, u, f.light.width, f.light.delta));
        }
    }
    out
}

/// `ln Ψ_k(q)`: the sum of the logarithms of every enabled factor (never overflows), times the
/// scene's `psi_power` (1 unless calibrated).
pub fn log_psi(scene: &Scene, k: usize, q: &Vec3) -> f64 {
    let f = &scene.factors;
    let mut sum = 0.0;
    for (v, u, w, delta) in parabolas_of(scene, k) {
        sum += parabola_factor(q, &v, &u, w, delta, f.profile).ln();
    }
    if f.redundancy.enabled {
        for pose in &scene.previous_poses {
            sum += redundancy_factor(q, &pose.position, f.redundancy.delta, f.redundancy.sigma).ln();
        }
    }
    f.psi_power as f64 * (sum + super::visibility::visibility_factor(scene, k, q).ln())
}

/// `Ψ_k(q)`.
pub fn psi(scene: &Scene, k: usize, q: &Vec3) -> f64 {
    log_psi(scene, k, q).exp()
}

/// Whether `q` is within MODEL.md's boundary tolerance of some parabola of target `k` (such points
/// are excluded from equivalence checks, since `f32` may fall on the other side).
pub fn near_boundary(scene: &Scene, k: usize, q: &Vec3) -> bool {
    parabolas_of(scene, k).iter().any(|(v, u, w, _)| {
        let (m, tol) = parabola_margin(q, v, u, *w);
        m.abs() <= tol
    })
}

/// `ln Ψ` at every cell centre of `grid`, for one target or reduced over targets (x fastest, then
/// y, then z). The mean is `ln(mean Ψ)`.
pub fn log_psi_grid(scene: &Scene, grid: &Grid, selection: TargetSelection) -> Vec<f64> {
    (0..grid.cell_count()).map(|i| log_psi_selected(scene, &grid.cell_centre(i), selection)).collect()
}

/// `ln Ψ` at `q` for a target selection.
pub fn log_psi_selected(scene: &Scene, q: &Vec3, selection: TargetSelection) -> f64 {
    match selection {
        TargetSelection::Target(k) => log_psi(scene, k, q),
        TargetSelection::Reduce(r) => {
            let values: Vec<f64> = (0..scene.targets.len()).map(|k| log_psi(scene, k, q)).collect();
            match r {
                Reduction::Min => values.iter().copied().fold(f64::INFINITY, f64::min),
                Reduction::Max => values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                Reduction::Mean => {
                    let m = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let s: f64 = values.iter().map(|v| (v - m).exp()).sum();
                    m + (s / values.len() as f64).ln()
                }
            }
        }
    }
}

/// Whether any target touched by `selection` is near a boundary at `q`.
pub fn near_boundary_selected(scene: &Scene, q: &Vec3, selection: TargetSelection) -> bool {
    match selection {
        TargetSelection::Target(k) => near_boundary(scene, k, q),
        TargetSelection::Reduce(_) => (0..scene.targets.len()).any(|k| near_boundary(scene, k, q)),
    }
}

/// `ln Ψ_k(q)` for every (candidate, target) pair, candidate-major (`[c * targets + k]`).
pub fn log_psi_candidates(scene: &Scene, candidates: &[Viewpoint]) -> Vec<f64> {
    let n = scene.targets.len();
    let mut out = Vec::with_capacity(candidates.len() * n);
    for c in candidates {
        for k in 0..n {
            out.push(log_psi(scene, k, &c.position));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabola_on_axis_vertex_and_outside() {
        let v = Vec3::zeros();
        let u = Vec3::new(1.0, 0.0, 0.0);
        // On the axis: c = 0, f = 1 + δ.
        assert_eq!(parabola_factor(&Vec3::new(2.0, 0.0, 0.0), &v, &u, 1.0, 3.0, Profile::Paper), 4.0);
        // At the vertex: exactly 1.
        assert_eq!(parabola_factor(&v, &v, &u, 1.0, 3.0, Profile::Paper), 1.0);
        // Behind the vertex: 1.
        assert_eq!(parabola_factor(&Vec3::new(-2.0, 0.0, 0.0), &v, &u, 1.0, 3.0, Profile::Paper), 1.0);
    }
}
