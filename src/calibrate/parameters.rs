//! The parameter vector θ = (δ_o, δ_l, w_l, δ_p, σ_p) of a fit: the names, the bounds, the map of a
//! bounded parameter to the optimiser's unbounded space, and θ read from and written into a factor
//! block.

use crate::scene::FactorConfig;

/// The fitted parameters, in this order everywhere (names as in the scene's `factors` block).
pub const PARAMETERS: [&str; 5] = ["occlusion.delta", "light.delta", "light.width", "redundancy.delta", "redundancy.sigma"];

/// Each parameter's bounds: the fit searches inside them, and an interval that reaches one says so.
pub const BOUNDS: [(f64, f64); 5] = [(0.0, 50.0), (0.0, 50.0), (0.05, 20.0), (0.0, 50.0), (0.01, 5.0)];

/// The index of light.width in θ.
pub const LIGHT_WIDTH: usize = 2;

pub(crate) fn to_unit(x: f64, (lo, hi): (f64, f64)) -> f64 {
    let t = ((x - lo) / (hi - lo)).clamp(1e-9, 1.0 - 1e-9);
    (t / (1.0 - t)).ln()
}

pub(crate) fn from_unit(y: f64, (lo, hi): (f64, f64)) -> f64 {
    lo + (hi - lo) / (1.0 + (-y).exp())
}

/// The paper's values of θ (the fit's start and its "before").
pub fn paper_theta() -> [f64; 5] {
    theta_of(&FactorConfig::default())
}

/// θ as `factors` holds it.
pub fn theta_of(f: &FactorConfig) -> [f64; 5] {
    [f.occlusion.delta, f.light.delta, f.light.width, f.redundancy.delta, f.redundancy.sigma]
}

/// The factor block with θ, power `p` and every family on (the occlusion width and the visibility
/// factor as in `like`).
pub fn factors_with(like: &FactorConfig, theta: &[f64; 5], p: u32) -> FactorConfig {
    let mut f = like.with_families(true, true, true);
    f.occlusion.delta = theta[0];
    f.light.delta = theta[1];
    f.light.width = theta[2];
    f.redundancy.delta = theta[3];
    f.redundancy.sigma = theta[4];
    f.psi_power = p;
    f
}
