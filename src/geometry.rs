//! Geometry shared by every path: angle wrapping, axis-aligned boxes and the balls around them, and
//! the planar rectangles of the floor plans.

use nalgebra::Vector3;

/// `x` wrapped to `(−π, π]`.
pub fn wrap_angle(x: f64) -> f64 {
    use std::f64::consts::PI;
    let two_pi = 2.0 * PI;
    let mut y = x % two_pi; // in (−2π, 2π)
    if y > PI {
        y -= two_pi;
    } else if y <= -PI {
        y += two_pi;
    }
    y
}

/// `yaw` wrapped to `[0, 2π)` in `f64` (before the rounding to `f32`).
#[inline(always)]
pub fn wrap_yaw(yaw: f64) -> f64 {
    use std::f64::consts::TAU;
    if (0.0..TAU).contains(&yaw) {
        return yaw;
    }
    let w = yaw - TAU * (yaw / TAU).floor();
    if w >= TAU { 0.0 } else { w }
}

/// A ball: its centre and radius (the region a group of points covers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    pub centre: [f64; 3],
    pub radius: f64,
}

impl Ball {
    /// The ball around the box `lo..=hi`.
    pub fn around_box(lo: [f64; 3], hi: [f64; 3]) -> Ball {
        let centre = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
        let radius = (0..3).map(|i| (0.5 * (hi[i] - lo[i])).powi(2)).sum::<f64>().sqrt();
        Ball { centre, radius }
    }
}

/// The ball around some points (that of their bounding box).
pub fn ball_around_points(points: impl Iterator<Item = [f64; 3]>) -> Ball {
    let (mut lo, mut hi) = EMPTY_BOX;
    for p in points {
        widen(&mut lo, &mut hi, p);
    }
    Ball::around_box(lo, hi)
}

/// The box that holds nothing (`+inf..-inf`): widening it by a point gives that point's box.
pub const EMPTY_BOX: ([f64; 3], [f64; 3]) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);

/// The smallest box holding the boxes `a` and `b` (either may be [`EMPTY_BOX`]).
pub fn merge_boxes(a: ([f64; 3], [f64; 3]), b: ([f64; 3], [f64; 3])) -> ([f64; 3], [f64; 3]) {
    (std::array::from_fn(|j| a.0[j].min(b.0[j])), std::array::from_fn(|j| a.1[j].max(b.1[j])))
}

/// Widens the box `lo..=hi` to hold `p`, by compare and select (vectorises, unlike `f64::min`).
#[inline(always)]
pub fn widen(lo: &mut [f64; 3], hi: &mut [f64; 3], p: [f64; 3]) {
    for j in 0..3 {
        lo[j] = if p[j] < lo[j] { p[j] } else { lo[j] };
        hi[j] = if p[j] > hi[j] { p[j] } else { hi[j] };
    }
}

/// The Euclidean distance of `a` and `b`.
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_wraps_into_one_turn() {
        for y in [-1e4, -7.0, -0.0, 0.0, 3.0, std::f64::consts::TAU, 1e4] {
            let w = wrap_yaw(y);
            assert!((0.0..std::f64::consts::TAU).contains(&w), "{y} -> {w}");
            assert!(((w - y) / std::f64::consts::TAU - ((w - y) / std::f64::consts::TAU).round()).abs() < 1e-9);
        }
    }

    #[test]
    fn wrap_is_half_open() {
        use std::f64::consts::PI;
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }
}

/// An axis-aligned rectangle `[min, max]` (a wall, a block of furniture, a door gap, a room).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Rect {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Rect {
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
        Rect { min: [x0, y0], max: [x1, y1] }
    }

    /// Whether `p` lies in the closed rectangle.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..2).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }

    /// The distance from `p` to the rectangle (0 inside).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        let d = |a: usize| (self.min[a] - p[a]).max(p[a] - self.max[a]).max(0.0);
        d(0).hypot(d(1))
    }

    /// The rectangle grown by `margin` on every side.
    pub fn grown(&self, margin: f64) -> Rect {
        Rect::new(self.min[0] - margin, self.min[1] - margin, self.max[0] + margin, self.max[1] + margin)
    }

    pub fn centre(&self) -> Vector3<f64> {
        Vector3::new(0.5 * (self.min[0] + self.max[0]), 0.5 * (self.min[1] + self.max[1]), 0.0)
    }

    pub fn corners(&self) -> [Vector3<f64>; 4] {
        let (a, b) = (self.min, self.max);
        [
            Vector3::new(a[0], a[1], 0.0),
            Vector3::new(b[0], a[1], 0.0),
            Vector3::new(b[0], b[1], 0.0),
            Vector3::new(a[0], b[1], 0.0),
        ]
    }

    /// The smallest `s` in `[0, s_max]` at which `q + s·d` lies in the closed rectangle (slab method),
    /// or `None` when it never does.
    pub fn entry(&self, q: &Vector3<f64>, d: &Vector3<f64>, s_max: f64) -> Option<f64> {
        let (mut lo, mut hi) = (0.0f64, s_max);
        for a in 0..2 {
            if d[a].abs() < 1e-300 {
                if q[a] < self.min[a] || q[a] > self.max[a] {
                    return None;
                }
                continue;
            }
            let (t1, t2) = ((self.min[a] - q[a]) / d[a], (self.max[a] - q[a]) / d[a]);
            lo = lo.max(t1.min(t2));
            hi = hi.min(t1.max(t2));
            if lo > hi {
                return None;
            }
        }
        Some(lo)
    }
}
