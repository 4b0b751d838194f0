//! The beliefs a branch of the horizon planner's tree expects: the scene after a view, with every
//! target the view measures updated as its estimator would update it on the measurement the
//! belief predicts, and the view added to the previous poses (MODEL.md "The horizon planner").
//!
//! - Metric: the EKF update ([`Ekf::update`]) with `R·Ψ` on the measurement predicted at the mean
//!   (innovation 0): the mean stays, the covariance becomes `P′ = (P⁻¹ + Hᵀ (RΨ)⁻¹ H)⁻¹`, which
//!   is the covariance after any measurement from that view (it does not depend on `z`).
//! - Semantic: the expected posterior `Σ_c x_c · fuse(x, m^(c)(d), 1/Ψ)` over the class the belief
//!   predicts (`m^(c)` the sensor's predicted confidences when the true class is `c`).
//!
//! `Ψ` is the `f64` reference's ([`factors::psi`]) in the scene before the view, whose previous
//! poses hold the branch's earlier views; which targets are measured is the gain's own rule
//! ([`gain::sees`]), so a target that adds no gain is left as it is.

use crate::model::categorical::fuse;
use crate::model::ekf::Ekf;
use crate::model::sensor::predicted_confidences;
use crate::model::{factors, gain};
use crate::scene::{Scene, Viewpoint};
use crate::vocab::Task;

/// `scene` after measuring from `view` for `task` (see the module doc). A target whose update
/// fails numerically (the view on its estimate, a singular innovation) keeps its belief.
pub fn after_view(scene: &Scene, view: &Viewpoint, task: Task) -> Scene {
    let mut next = scene.clone();
    for k in 0..scene.targets.len() {
        if !gain::sees(scene, view, k) {
            continue;
        }
        let psi = factors::psi(scene, k, &view.position);
        let target = &mut next.targets[k];
        match task {
            Task::Metric => {
                if let Ok(mut ekf) = Ekf::new(scene.dims, target.position, target.covariance) {
                    let z = ekf.predict_measurement(view);
                    if ekf.update(view, &z, &scene.sensor, psi).is_ok() {
                        target.covariance = ekf.covariance;
                    }
                }
            }
            Task::Semantic => {
                let position = target.position;
                if let Some(posterior) =
                    target.class_probs.as_ref().and_then(|x| expected_posterior(scene, view, x, &position, psi))
                {
                    target.class_probs = Some(posterior);
                }
            }
        }
    }
    next.previous_poses.push(*view);
    next
}

/// `Σ_c x_c · fuse(x, m^(c), 1/Ψ)` for the belief `x` (normalised here) of a target at `position`
/// seen from `view`, or `None` if a fusion fails.
fn expected_posterior(scene: &Scene, view: &Viewpoint, x: &[f64], position: &crate::scene::Vec3, psi: f64) -> Option<Vec<f64>> {
    let total: f64 = x.iter().sum();
    if !(total.is_finite() && total > 0.0) {
        return None;
    }
    let x: Vec<f64> = x.iter().map(|v| v / total).collect();
    let d = position - view.position;
    let distance = if scene.dims == 2 { (d.x * d.x + d.y * d.y).sqrt() } else { d.norm() };
    let mut mean = vec![0.0; x.len()];
    for (c, &xc) in x.iter().enumerate() {
        if xc == 0.0 {
            continue;
        }
        let m = predicted_confidences(&scene.sensor, distance, c, x.len());
        let post = fuse(&x, &m, 1.0 / psi).ok()?;
        for (acc, p) in mean.iter_mut().zip(post) {
            *acc += xc * p;
        }
    }
    Some(mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene::from_json_str(
            r#"{"dims": 2, "bounds": {"min": [-10, -10], "max": [10, 10]},
                "targets": [{"position": [2.0, 0.0], "covariance": [[0.5, 0.1], [0.1, 0.4]], "class_probs": [0.6, 0.3, 0.1]},
                            {"position": [-3.0, 0.0], "class_probs": [0.2, 0.5, 0.3]}],
                "factors": {"redundancy": {"enabled": true, "delta": 3.0, "sigma": 0.5}}}"#,
            "<t>",
        )
        .unwrap()
    }

    #[test]
    fn a_measured_target_loses_exactly_its_gain_and_an_unseen_one_is_kept() {
        let s = scene();
        let view = Viewpoint::planar(0.0, 0.0, 0.0);
        let gains = gain::target_gains(&s, &view, Task::Metric);
        assert!(gains[0] > 0.0 && gains[1] == 0.0);
        let next = after_view(&s, &view, Task::Metric);
        let det = |m: &nalgebra::Matrix3<f64>| m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
        let drop = 0.5 * (det(&s.targets[0].covariance) / det(&next.targets[0].covariance)).ln();
        assert!((drop - gains[0]).abs() < 1e-9, "{drop} vs {}", gains[0]);
        assert_eq!(next.targets[0].position, s.targets[0].position);
        assert_eq!(next.targets[1], s.targets[1]);
        assert_eq!(next.previous_poses.last(), Some(&view));
        // The second look from the same place: the redundancy factor and the smaller covariance
        // both lower the gain.
        assert!(gain::utility(&next, &view, Task::Metric) < 0.5 * gains[0]);
    }

    #[test]
    fn the_semantic_belief_becomes_the_expected_posterior() {
        let s = scene();
        let view = Viewpoint::planar(0.0, 0.0, 0.0);
        let next = after_view(&s, &view, Task::Semantic);
        let x = next.targets[0].class_probs.clone().unwrap();
        assert!((x.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_ne!(x, s.targets[0].class_probs.clone().unwrap());
        assert_eq!(next.targets[1].class_probs, s.targets[1].class_probs);
    }
}
