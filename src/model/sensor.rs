//! The planner's sensor model (`f64`): which targets a viewpoint sees, how close that decision is
//! to flipping, and the detector confidences the semantic task predicts.
//!
//! Visibility (MODEL.md: between the minimum range and the range, and inside the field of view),
//! exactly: `r = |t − q|` with `1e-9 < r`, `min_range ≤ r ≤ range`; in 2D
//! `|wrap(atan2(δy, δx) − yaw)| ≤ fov/2`; in 3D, in the camera frame `f = direction(yaw, pitch)`,
//! `l = (−sin yaw, cos yaw, 0)`, `u = f × l`, the target is visible iff `δ·f > 0`,
//! `|atan2(δ·l, δ·f)| ≤ hfov/2` and `|atan2(δ·u, δ·f)| ≤ vfov/2`.

use crate::geometry::wrap_angle;
use crate::scene::{Scene, SensorConfig, Vec3, Viewpoint};

/// Distance under which a target counts as being at the sensor (not visible, whatever the
/// sensor's `min_range`).
pub const MIN_RANGE: f64 = 1e-9;

/// The camera frame of a 3D viewpoint: forward `f`, left `l` and up `u = f × l`.
pub fn camera_frame(view: &Viewpoint) -> (Vec3, Vec3, Vec3) {
    let f = view.direction();
    let (sy, cy) = view.yaw.sin_cos();
    let l = Vec3::new(-sy, cy, 0.0);
    let u = f.cross(&l);
    (f, l, u)
}

/// The signed, relative margins of each visibility condition (positive: satisfied); the target is
/// visible iff every margin is `≥ 0` (with the strict ones `> 0`), so `min` of them is the
/// distance to the visibility boundary.
fn margins(scene: &Scene, view: &Viewpoint, target: &Vec3) -> (bool, f64) {
    let s = &scene.sensor;
    let delta = target - view.position;
    let delta = if scene.dims == 2 { Vec3::new(delta.x, delta.y, 0.0) } else { delta };
    let r = delta.norm();
    let mut visible = r > MIN_RANGE && r >= s.min_range && r <= s.range;
    let mut margin = ((s.range - r) / s.range).min((r - MIN_RANGE.max(s.min_range)) / s.range);
    let half_h = 0.5 * s.fov_deg.to_radians();
    if scene.dims == 2 {
        let bearing = wrap_angle(delta.y.atan2(delta.x) - view.yaw);
        if half_h < std::f64::consts::PI {
            visible &= bearing.abs() <= half_h;
            margin = margin.min((half_h - bearing.abs()) / half_h);
        }
    } else {
        let (f, l, u) = camera_frame(view);
        let (xf, yl, zu) = (delta.dot(&f), delta.dot(&l), delta.dot(&u));
        let half_v = 0.5 * s.vfov_deg.to_radians();
        let horizontal = yl.atan2(xf);
        let vertical = zu.atan2(xf);
        visible &= xf > 0.0 && horizontal.abs() <= half_h && vertical.abs() <= half_v;
        let forward = if r > 0.0 { xf / r } else { 0.0 };
        margin = margin.min(forward).min((half_h - horizontal.abs()) / half_h).min((half_v - vertical.abs()) / half_v);
    }
    (visible, margin)
}

/// Whether `target` is within range and inside the field of view of `view` (the rule of this module's documentation).
pub fn is_visible(scene: &Scene, view: &Viewpoint, target: &Vec3) -> bool {
    margins(scene, view, target).0
}

/// The relative distance of `target` to the visibility boundary (0 on it): the smallest of
/// `(range − r)/range`, `(r − min_range)/range`, `(fov/2 − |angle|)/(fov/2)` for each field-of-view angle and, in 3D,
/// `δ·f / r`. Positive inside, negative outside; a point whose `|margin|` is tiny may be judged
/// differently by an `f32` path, so equivalence tests exclude it.
pub fn visibility_margin(scene: &Scene, view: &Viewpoint, target: &Vec3) -> f64 {
    margins(scene, view, target).1
}

/// The predicted confidence of the true class at `distance`:
/// `p(d) = near + (far − near)·min(d / range, 1)`.
pub fn true_class_confidence(sensor: &SensorConfig, distance: f64) -> f64 {
    let t = (distance / sensor.range).clamp(0.0, 1.0);
    sensor.confidence_near + (sensor.confidence_far - sensor.confidence_near) * t
}

/// The predicted confidence vector `m^(c)` when the true class is `true_class`: `p(d)` on that
/// class and `(1 − p)/(C − 1)` on every other one (`[p]` when `C = 1`).
pub fn predicted_confidences(sensor: &SensorConfig, distance: f64, true_class: usize, n_classes: usize) -> Vec<f64> {
    let p = true_class_confidence(sensor, distance);
    let other = if n_classes > 1 { (1.0 - p) / (n_classes - 1) as f64 } else { 0.0 };
    (0..n_classes).map(|i| if i == true_class { p } else { other }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    /// A scene with the default sensor but no minimum range (the field-of-view tests use unit
    /// distances); `min_range_*` set one.
    fn scene(dims: usize) -> Scene {
        let text = if dims == 2 {
            r#"{"dims": 2, "targets": [{"position": [0.0, 0.0]}], "sensor": {"min_range": 0.0}}"#
        } else {
            r#"{"dims": 3, "targets": [{"position": [0.0, 0.0, 0.0]}], "sensor": {"min_range": 0.0}}"#
        };
        Scene::from_json_str(text, "<test>").unwrap()
    }

    #[test]
    fn min_range_hides_near_targets_in_2d_and_3d() {
        for dims in [2, 3] {
            let mut s = scene(dims);
            s.sensor.min_range = 1.5;
            let v = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
            assert!(!is_visible(&s, &v, &Vec3::new(1.49, 0.0, 0.0)), "{dims}D: inside the minimum range");
            assert!(is_visible(&s, &v, &Vec3::new(1.5, 0.0, 0.0)), "{dims}D: on it (closer than it is hidden)");
            assert!(is_visible(&s, &v, &Vec3::new(1.51, 0.0, 0.0)));
            assert!(visibility_margin(&s, &v, &Vec3::new(1.5, 0.0, 0.0)).abs() < 1e-12, "the margin vanishes on it");
            assert!(visibility_margin(&s, &v, &Vec3::new(1.0, 0.0, 0.0)) < 0.0);
            // With none, only the sensor's own position is hidden.
            s.sensor.min_range = 0.0;
            assert!(is_visible(&s, &v, &Vec3::new(1e-6, 0.0, 0.0)));
        }
        // The default is 1 m.
        let s = Scene::from_json_str(r#"{"dims": 2, "targets": [{"position": [0.0, 0.0]}]}"#, "<t>").unwrap();
        assert_eq!(s.sensor.min_range, 1.0);
        let v = Viewpoint::planar(0.0, 0.0, 0.0);
        assert!(!is_visible(&s, &v, &Vec3::new(0.9, 0.0, 0.0)) && is_visible(&s, &v, &Vec3::new(1.1, 0.0, 0.0)));
    }

    #[test]
    fn range_and_fov_2d() {
        let s = scene(2);
        let v = Viewpoint::planar(0.0, 0.0, 0.0);
        assert!(is_visible(&s, &v, &Vec3::new(4.9, 0.0, 0.0)));
        assert!(is_visible(&s, &v, &Vec3::new(5.0, 0.0, 0.0)));
        assert!(!is_visible(&s, &v, &Vec3::new(5.01, 0.0, 0.0)));
        assert!(!is_visible(&s, &v, &Vec3::zeros()));
        // 69° fov: 34.5° half angle.
        let a = 34.0f64.to_radians();
        assert!(is_visible(&s, &v, &Vec3::new(a.cos(), a.sin(), 0.0)));
        let a = 35.0f64.to_radians();
        assert!(!is_visible(&s, &v, &Vec3::new(a.cos(), -a.sin(), 0.0)));
        assert!(!is_visible(&s, &v, &Vec3::new(-1.0, 0.0, 0.0)));
        // Heading near ±π: the wrap matters.
        let v = Viewpoint::planar(0.0, 0.0, 3.1);
        assert!(is_visible(&s, &v, &Vec3::new(-1.0, -0.05, 0.0)));
    }

    #[test]
    fn fov_3d() {
        let s = scene(3);
        let v = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 0.0 };
        assert!(is_visible(&s, &v, &Vec3::new(2.0, 0.0, 0.0)));
        // 42° vfov: 21° half angle.
        let e = 20.0f64.to_radians();
        assert!(is_visible(&s, &v, &Vec3::new(e.cos(), 0.0, e.sin())));
        let e = 22.0f64.to_radians();
        assert!(!is_visible(&s, &v, &Vec3::new(e.cos(), 0.0, e.sin())));
        // Pitched up by 30°: the same point at 22° is now visible.
        let v = Viewpoint { position: Vec3::zeros(), yaw: 0.0, pitch: 30f64.to_radians() };
        assert!(is_visible(&s, &v, &Vec3::new(e.cos(), 0.0, e.sin())));
        assert!(!is_visible(&s, &v, &Vec3::new(-1.0, 0.0, 0.0)));
    }

    #[test]
    fn margin_vanishes_on_the_boundary() {
        let s = scene(2);
        let v = Viewpoint::planar(0.0, 0.0, 0.0);
        assert!(visibility_margin(&s, &v, &Vec3::new(5.0, 0.0, 0.0)).abs() < 1e-12);
        let a = 34.5f64.to_radians();
        assert!(visibility_margin(&s, &v, &Vec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0)).abs() < 1e-12);
        assert!(visibility_margin(&s, &v, &Vec3::new(2.0, 0.0, 0.0)) > 0.3);
        assert!(visibility_margin(&s, &v, &Vec3::new(-2.0, 0.0, 0.0)) < 0.0);
    }

    #[test]
    fn confidences() {
        let s = SensorConfig::default();
        assert_eq!(true_class_confidence(&s, 0.0), 0.9);
        assert!((true_class_confidence(&s, 2.5) - 0.7).abs() < 1e-12);
        assert_eq!(true_class_confidence(&s, 50.0), 0.5);
        let m = predicted_confidences(&s, 0.0, 1, 3);
        assert!((m[1] - 0.9).abs() < 1e-12 && (m[0] - 0.05).abs() < 1e-12 && (m[2] - 0.05).abs() < 1e-12);
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
