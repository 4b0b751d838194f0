//! Random views and noisy range-bearing measurements for the estimator tests.

use permap::model::ekf::{RangeBearing, measure};
use permap::scene::{Vec3, Viewpoint};

/// The view at `(x, y, z)` with `(yaw, pitch)`; in 2D the `z` coordinate and the pitch are 0.
pub fn view_at(three_d: bool, (x, y, z): (f64, f64, f64), (yaw, pitch): (f64, f64)) -> Viewpoint {
    Viewpoint { position: Vec3::new(x, y, if three_d { z } else { 0.0 }), yaw, pitch: if three_d { pitch } else { 0.0 } }
}

/// `truth` measured from `view` in `dims` dimensions, the range offset by `0.3·n0` m and the
/// azimuth (and in 3D the elevation) by `0.1·n1` (`0.1·n2`) rad: with `n` in [−1, 1], noise of up
/// to one standard deviation of the default sensor.
pub fn noisy_measurement(view: &Viewpoint, truth: &Vec3, dims: usize, (n0, n1, n2): (f64, f64, f64)) -> RangeBearing {
    let clean = measure(view, truth, dims);
    RangeBearing {
        range: clean.range + 0.3 * n0,
        azimuth: clean.azimuth + 0.1 * n1,
        elevation: if dims == 3 { clean.elevation + 0.1 * n2 } else { 0.0 },
    }
}
