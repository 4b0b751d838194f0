//! Branch-free `f32` polynomials for `exp`, `expm1`, `ln`, `log1p` and `sin`/`cos`: the fast path's
//! maths, written so that LLVM vectorises the lane loops that call them.

// The polynomial coefficients are written as published (Cephes); max/min keep NaN handling explicit.
#![allow(clippy::excessive_precision, clippy::needless_range_loop, clippy::manual_clamp)]

use super::lanes::{F, LANES};

/// `exp(x)` in `f32`, branch-free (vectorisable); about 2 ulp; 0 below -87.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let under = x < -87.0;
    let y = exp_clamped(x.max(-87.0).min(88.0));
    if under { 0.0 } else { y }
}

/// `exp(x)` for `x` in [-87, 88] (Cephes' reduction and polynomial).
#[inline(always)]
fn exp_clamped(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_375;
    const C2: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    // t holds round(x·log2 e) in its low mantissa bits (no float-to-int cast: it vectorises).
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let n_int = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let r = x - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5.000_000_1e-1;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits((n_int.wrapping_add(127) as u32) << 23)
}

/// [`exp_f32`] on every lane of a block, bit for bit (a unit test checks it), with a
/// compare-and-select clamp and a bit mask: LLVM vectorises this loop, but not a loop of
/// [`exp_f32`] calls, nor [`exp_f32`] itself written this way
/// (BENCHMARKS.md#polynomial-expln-on-the-fast-cpu-path-built-ins-on-the-gpu).
#[inline(always)]
pub fn exp_lanes(x: &F) -> F {
    let mut out = [0.0f32; LANES];
    for l in 0..LANES {
        let xc = if x[l] < -87.0 {
            -87.0
        } else if x[l] > 88.0 {
            88.0
        } else {
            x[l]
        };
        let v = exp_clamped(xc);
        out[l] = f32::from_bits(v.to_bits() & (((x[l] >= -87.0) as u32).wrapping_neg()));
    }
    out
}

/// `exp(x) - 1` without cancellation for small `|x|` (twin of `expm1_taylor` in common.wgsl below 0.5, of its `exp(x) - 1` branch above).
#[inline(always)]
pub fn expm1_f32(x: f32) -> f32 {
    let mut p = 1.0 / 40320.0;
    p = p * x + 1.0 / 5040.0;
    p = p * x + 1.0 / 720.0;
    p = p * x + 1.0 / 120.0;
    p = p * x + 1.0 / 24.0;
    p = p * x + 1.0 / 6.0;
    p = p * x + 0.5;
    p = p * x + 1.0;
    if x.abs() < 0.5 { p * x } else { exp_f32(x) - 1.0 }
}

/// `ln(x)` in `f32` for positive finite `x`, branch-free (vectorisable); about 1 ulp.
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let bits = x.to_bits();
    let mut e = (((bits >> 23) & 0xff) as i32).wrapping_sub(126);
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000); // in [0.5, 1)
    let small = m < SQRT_HALF;
    e = e.wrapping_sub(small as i32);
    let f = if small { m + m - 1.0 } else { m - 1.0 };
    let z = f * f;
    let mut p = 7.037_683_6e-2;
    p = p * f - 1.151_461e-1;
    p = p * f + 1.167_699_9e-1;
    p = p * f - 1.242_014_1e-1;
    p = p * f + 1.424_932_3e-1;
    p = p * f - 1.666_805_8e-1;
    p = p * f + 2.000_071_4e-1;
    p = p * f - 2.499_999_4e-1;
    p = p * f + 3.333_333e-1;
    let ef = e as f32;
    let y = p * f * z + ef * -2.121_944_4e-4 - 0.5 * z;
    f + y + ef * 0.693_359_375
}

/// `ln(1 + x)` for `x ≥ 0` without losing small `x` (twin of `log1p_f32` in common.wgsl).
#[inline(always)]
pub fn log1p_f32(x: f32) -> f32 {
    let u = 1.0 + x;
    if u == 1.0 { x } else { ln_f32(u) * (x / (u - 1.0)) }
}

/// `sin(x)` and `cos(x)` in `f32`, branch-free (vectorisable), for `|x|` up to about 1e4.
#[inline(always)]
pub fn sin_cos_f32(x: f32) -> (f32, f32) {
    const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
    const DP1: f32 = 1.570_312_5;
    const DP2: f32 = 4.837_513e-4;
    const DP3: f32 = 7.549_79e-8;
    const ROUND: f32 = 12_582_912.0;
    let t = x * TWO_OVER_PI + ROUND;
    let q = t - ROUND;
    let quadrant = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32) & 3;
    let r = x - q * DP1 - q * DP2 - q * DP3; // in [-π/4, π/4]
    let r2 = r * r;
    let sin_r = r + r * r2 * (-1.666_665_5e-1 + r2 * (8.332_161e-3 + r2 * -1.951_529_6e-4));
    let cos_r = 1.0 - 0.5 * r2 + r2 * r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5));
    let (s, c) = if quadrant & 1 == 0 { (sin_r, cos_r) } else { (cos_r, -sin_r) };
    if quadrant & 2 == 0 { (s, c) } else { (-s, -c) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f32, b: f64) -> f64 {
        (a as f64 - b).abs() / b.abs().max(1e-30)
    }

    #[test]
    fn polynomial_exp_ln_sincos_are_accurate() {
        let mut worst = [0.0f64; 5];
        for i in 0..200_000 {
            let x = -87.0 + 175.0 * i as f64 / 200_000.0;
            let xf = x as f32;
            worst[0] = worst[0].max(rel(exp_f32(xf), (xf as f64).exp()));
            let y = (1e-30f64).max(10f64.powf(-30.0 + 60.0 * i as f64 / 200_000.0)) as f32;
            worst[1] = worst[1].max((ln_f32(y) as f64 - (y as f64).ln()).abs() / (y as f64).ln().abs().max(1.0));
            let a = (std::f64::consts::TAU * i as f64 / 200_000.0) as f32;
            let (s, c) = sin_cos_f32(a);
            worst[2] = worst[2].max((s as f64 - (a as f64).sin()).abs().max((c as f64 - (a as f64).cos()).abs()));
            let m = (-3.0 + 6.0 * i as f64 / 200_000.0) as f32;
            worst[3] = worst[3].max(rel(expm1_f32(m), (m as f64).exp_m1()));
            let p = (i as f64 * 1e-4) as f32;
            if p > 0.0 {
                worst[4] = worst[4].max(rel(log1p_f32(p), (p as f64).ln_1p()));
            }
        }
        assert!(worst[0] < 5e-7, "exp: worst relative error {:e}", worst[0]);
        assert!(worst[1] < 5e-7, "ln: worst error {:e}", worst[1]);
        assert!(worst[2] < 5e-7, "sin/cos: worst absolute error {:e}", worst[2]);
        assert!(worst[3] < 1e-6, "expm1: worst relative error {:e}", worst[3]);
        assert!(worst[4] < 1e-6, "log1p: worst relative error {:e}", worst[4]);
        for i in 0..20_000 {
            let x: F = std::array::from_fn(|l| -100.0 + 190.0 * (i * LANES + l) as f32 / (20_000 * LANES) as f32);
            let lanes = exp_lanes(&x);
            for l in 0..LANES {
                assert_eq!(lanes[l].to_bits(), exp_f32(x[l]).to_bits(), "exp_lanes({}) differs from exp_f32", x[l]);
            }
        }
        assert_eq!(exp_f32(-100.0), 0.0);
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(log1p_f32(1e-12), 1e-12);
    }
}
