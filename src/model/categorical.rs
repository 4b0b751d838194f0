//! The categorical fusion of the semantic task: a class belief tempered by `α = 1/Ψ`, and entropy.

use crate::error::{PermapError, Result};

/// The fused belief `x_i ∝ x_i · z_i^α` (MODEL.md with `ᾱ = 1`), computed in log space so that it
/// does not underflow. A class with `x_i = 0` or `z_i = 0` (and `α > 0`) gets 0.
///
/// Errors (`Numerical`): lengths differ, an empty belief, a negative or non-finite entry or `α`,
/// or a posterior with no mass left (every class has `x_i z_i = 0`).
pub fn fuse(belief: &[f64], z: &[f64], alpha: f64) -> Result<Vec<f64>> {
    if belief.len() != z.len() || belief.is_empty() {
        return Err(PermapError::Numerical(format!(
            "categorical fusion of a belief with {} classes and a measurement with {}",
            belief.len(),
            z.len()
        )));
    }
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(PermapError::Numerical(format!("fusion weight alpha = {alpha} is not finite and >= 0")));
    }
    if let Some(i) = belief.iter().chain(z).position(|v| !(v.is_finite() && *v >= 0.0)) {
        let (name, idx) = if i < belief.len() { ("belief", i) } else { ("measurement", i - belief.len()) };
        let v = if i < belief.len() { belief[idx] } else { z[idx] };
        return Err(PermapError::Numerical(format!("{name}[{idx}] = {v} is not a finite probability >= 0")));
    }
    let logs: Vec<f64> = belief
        .iter()
        .zip(z)
        .map(|(&x, &zi)| {
            let lz = if alpha == 0.0 { 0.0 } else { alpha * zi.ln() };
            x.ln() + lz
        })
        .collect();
    let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY || !max.is_finite() {
        return Err(PermapError::Numerical("categorical fusion left no probability mass (every class has x_i·z_i = 0)".into()));
    }
    let weights: Vec<f64> = logs.iter().map(|l| (l - max).exp()).collect();
    let total: f64 = weights.iter().sum();
    if !(total.is_finite() && total >= 1.0) {
        return Err(PermapError::Numerical(format!("categorical fusion normaliser {total} is not finite")));
    }
    Ok(weights.into_iter().map(|w| w / total).collect())
}

/// The Shannon entropy `−Σ p_i ln p_i` in nats, with `0·ln 0 = 0`.
pub fn entropy(p: &[f64]) -> f64 {
    -p.iter().filter(|&&v| v > 0.0).map(|&v| v * v.ln()).sum::<f64>()
}

/// `S = Σ p_i ln p_i` (`0·ln 0 = 0`), the quantity the closed-form semantic gain reuses.
pub fn sum_p_ln_p(p: &[f64]) -> f64 {
    -entropy(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_of_uniform_and_point_mass() {
        assert!((entropy(&[0.25; 4]) - 4f64.ln()).abs() < 1e-15);
        assert_eq!(entropy(&[1.0, 0.0, 0.0]), 0.0);
    }

    #[test]
    fn does_not_underflow() {
        // Products of these would underflow to 0 in linear space (1e-200 · 1e-200).
        let x = [1e-200, 1e-200 * 3.0];
        let z = [1e-200, 1e-200];
        let y = fuse(&x, &z, 1.0).unwrap();
        assert!((y[0] - 0.25).abs() < 1e-12 && (y[1] - 0.75).abs() < 1e-12);
    }

    #[test]
    fn errors_instead_of_nan() {
        assert!(fuse(&[1.0, 0.0], &[0.0, 1.0], 1.0).is_err());
        assert!(fuse(&[0.5, f64::NAN], &[0.5, 0.5], 1.0).is_err());
        assert!(fuse(&[0.5, 0.5], &[0.5, 0.5], f64::INFINITY).is_err());
        assert!(fuse(&[0.5, 0.5], &[0.5], 1.0).is_err());
        assert!(fuse(&[], &[], 1.0).is_err());
    }
}
