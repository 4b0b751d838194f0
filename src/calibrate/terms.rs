//! The likelihood of a log laid out for the optimiser: each measurement's factor terms flat in
//! arrays, what does not depend on θ computed once (the parabolas' membership and `exp(−c²/a)` of
//! the occlusion ones, whose width is not fitted; the light ones' `c²/a`; the distances to the
//! previous poses, sorted), and one pass giving the log-likelihood with its gradient and Hessian
//! in θ (MODEL.md "Calibrated factors").
//!
//! Every objective but the replayed filter scores measurement `i` by a function `g_i(L_i)` of
//! `L_i = p·ln Ψ_i(θ)` alone, so `∇ℓ = Σ g_i' ∇L_i` and `∇²ℓ = Σ g_i'' ∇L_i ∇L_iᵀ + g_i' ∇²L_i`,
//! where `∇²L_i` has three blocks (occlusion δ; light δ and w; redundancy δ and σ).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::parameters::{BOUNDS, LIGHT_WIDTH};

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// A redundancy term `ln(1 + δ·exp(−x))` with `x = d²/(2σ²)` beyond this is below `50·e^−50`
/// (1e-20) and left out, with its derivatives (the distances are sorted, so the rest are too).
const REDUNDANCY_CUTOFF: f64 = 50.0;

/// Measurements per chunk of a pass: chunks are summed in parallel and their sums added in
/// order, so a pass gives the same bits whatever the thread count.
const CHUNK: usize = 2048;

/// How a measurement is scored, as a function of `L = p·ln Ψ`.
#[derive(Clone, Debug)]
pub(crate) enum Score {
    /// `u = eᵀR⁻¹e` over `dims` components and the constant `−½(d ln 2π + ln det R)`.
    Errors { u: f64, dims: f64, constant: f64 },
    /// The innovation, `H P Hᵀ` (padded to 3 with 1) and the variances of `R`.
    Innovation { nu: Vector3<f64>, hph: Matrix3<f64>, var: [f64; 3], dims: usize },
    /// `ln x_c`, `ln z_c` and the class scored.
    Classes { log_x: Box<[f64]>, log_z: Box<[f64]>, label: usize },
}

impl Score {
    /// `g(L)` and, with `DERIVS`, `g'(L)` and `g''(L)` (0 otherwise, and where `g` is not finite).
    #[inline]
    fn eval<const DERIVS: bool>(&self, l: f64) -> (f64, f64, f64) {
        match self {
            Score::Errors { u, dims, constant } => {
                let ue = u * (-l).exp();
                (constant - 0.5 * (dims * l + ue), -0.5 * (dims - ue), -0.5 * ue)
            }
            Score::Innovation { nu, hph, var, dims } => {
                let s = l.exp();
                let mut m = *hph;
                for i in 0..*dims {
                    m[(i, i)] += var[i] * s;
                }
                let Some(c) = m.cholesky() else { return (f64::NEG_INFINITY, 0.0, 0.0) };
                let a = c.solve(nu);
                let log_det = 2.0 * c.l().diagonal().iter().map(|x| x.ln()).sum::<f64>();
                let g = -0.5 * (*dims as f64 * LN_2PI + log_det + nu.dot(&a));
                if !DERIVS {
                    return (g, 0.0, 0.0);
                }
                // With R = diag(var): dℓ/ds = −½(tr S⁻¹R − aᵀRa), d²ℓ/ds² = −½(−tr(S⁻¹R)² + 2(Ra)ᵀS⁻¹(Ra)).
                let inv = c.inverse();
                let r = Vector3::from_fn(|i, _| if i < *dims { var[i] } else { 0.0 });
                let ra = r.component_mul(&a);
                let tr = (0..3).map(|i| inv[(i, i)] * r[i]).sum::<f64>();
                let tr2 =
                    (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| inv[(i, j)].powi(2) * r[i] * r[j]).sum::<f64>();
                let ls = -0.5 * (tr - a.dot(&ra));
                let lss = -0.5 * (-tr2 + 2.0 * ra.dot(&(inv * ra)));
                (g, s * ls, s * ls + s * s * lss)
            }
            Score::Classes { log_x, log_z, label } => {
                let alpha = (-l).exp();
                let lc = |c: usize| log_x[c] + alpha * log_z[c];
                let top = (0..log_x.len()).map(lc).fold(f64::NEG_INFINITY, f64::max);
                let own = lc(*label);
                if !own.is_finite() || !top.is_finite() {
                    return (f64::NEG_INFINITY, 0.0, 0.0);
                }
                let (mut sum, mut mean, mut square) = (0.0, 0.0, 0.0);
                for c in 0..log_x.len() {
                    let v = lc(c);
                    if v == f64::NEG_INFINITY {
                        continue;
                    }
                    let w = (v - top).exp();
                    sum += w;
                    if DERIVS {
                        mean += w * log_z[c];
                        square += w * log_z[c] * log_z[c];
                    }
                }
                let g = own - (top + sum.ln());
                if !DERIVS {
                    return (g, 0.0, 0.0);
                }
                let (mean, square) = (mean / sum, square / sum);
                // dg/dα = ln z_c* − E[ln z], d²g/dα² = −Var[ln z] under the fused belief; dα/dL = −α.
                let ga = log_z[*label] - mean;
                let gaa = -(square - mean * mean).max(0.0);
                (g, -alpha * ga, alpha * ga + alpha * alpha * gaa)
            }
        }
    }
}

/// A light parabola that can hold the view: `a > 0`, and `e` = `exp(−c²/a)` (paper profile) or
/// `exp(−c²/a) − 1` (smooth).
#[derive(Clone, Copy, Debug, Default)]
struct Light {
    a: f64,
    c2: f64,
    e: f64,
}

/// `Σ ln(1 + x_k)` over `x_k ≥ 0` as the logarithm of the running product `Π (1 + x_k)`: one `ln`
/// a measurement instead of one a term (the logarithms were most of a fit's time). A factor is at
/// most `1 + 50` (BOUNDS), so the product is folded into the sum long before it could overflow;
/// the absolute error of a term is that of `ln` near 1, about 1e-16.
#[derive(Clone, Copy)]
struct LogOfProduct {
    sum: f64,
    product: f64,
}

impl Default for LogOfProduct {
    fn default() -> Self {
        LogOfProduct { sum: 0.0, product: 1.0 }
    }
}

impl LogOfProduct {
    #[inline]
    fn add(&mut self, x: f64) {
        self.product *= 1.0 + x;
        if self.product > 1e250 {
            self.sum += self.product.ln();
            self.product = 1.0;
        }
    }

    #[inline]
    fn ln(self) -> f64 {
        self.sum + self.product.ln()
    }
}

/// Per-measurement ranges into flat arrays.
#[derive(Clone, Debug, Default)]
struct Flat<T> {
    start: Vec<u32>,
    items: Vec<T>,
}

impl<T> Flat<T> {
    fn push(&mut self, items: impl IntoIterator<Item = T>) {
        if self.start.is_empty() {
            self.start.push(0);
        }
        self.items.extend(items);
        self.start.push(u32::try_from(self.items.len()).expect("under 2³² factor terms"));
    }

    #[inline]
    fn of(&self, i: usize) -> &[T] {
        &self.items[self.start[i] as usize..self.start[i + 1] as usize]
    }
}

/// One measurement's factor geometry and score, as [`Terms::new`] takes it.
pub(crate) struct TermsOf<'a> {
    pub occlusion: &'a [(f64, f64, f64)],
    pub light: &'a [(f64, f64)],
    pub redundancy: &'a [f64],
    pub fixed_log: f64,
    pub smooth: bool,
    pub score: Score,
}

/// A log's measurements laid out for [`Terms::evaluate`].
#[derive(Clone, Debug)]
pub(crate) struct Terms {
    fixed: Vec<f64>,
    smooth: Vec<bool>,
    /// The θ-free part of each occlusion parabola that holds the view (`exp(−c²/a)`, or the smooth
    /// profile's `(exp(−c²/a) − e^{−w²})/(1 − e^{−w²})`).
    occlusion: Flat<f64>,
    light: Flat<Light>,
    /// `|q − p|²`, ascending.
    redundancy: Flat<f64>,
    scores: Vec<Score>,
    /// Paper-profile light parabolas `(√(c²/a), measurement, exp(−c²/a))` by their width `√(c²/a)`:
    /// those below light.width's lower bound, and the rest below its upper one, ascending.
    width_below: Vec<(usize, f64)>,
    width_steps: Vec<(f64, usize, f64)>,
}

/// The log-likelihood at θ and, from [`Terms::evaluate`] with derivatives, its gradient and
/// Hessian in θ.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Value {
    pub l: f64,
    pub grad: [f64; 5],
    pub hess: [[f64; 5]; 5],
}

impl Value {
    const ZERO: Value = Value { l: 0.0, grad: [0.0; 5], hess: [[0.0; 5]; 5] };

    fn add(&mut self, o: &Value) {
        self.l += o.l;
        for i in 0..5 {
            self.grad[i] += o.grad[i];
            for j in 0..5 {
                self.hess[i][j] += o.hess[i][j];
            }
        }
    }
}

impl Terms {
    pub(crate) fn new<'a>(measurements: impl IntoIterator<Item = TermsOf<'a>>) -> Terms {
        let mut t = Terms {
            fixed: Vec::new(),
            smooth: Vec::new(),
            occlusion: Flat::default(),
            light: Flat::default(),
            redundancy: Flat::default(),
            scores: Vec::new(),
            width_below: Vec::new(),
            width_steps: Vec::new(),
        };
        let (lo, hi) = BOUNDS[LIGHT_WIDTH];
        for (i, m) in measurements.into_iter().enumerate() {
            t.fixed.push(m.fixed_log);
            t.smooth.push(m.smooth);
            t.occlusion.push(m.occlusion.iter().filter(|&&(a, c2, w)| c2 / (w * w) < a).map(|&(a, c2, w)| {
                if m.smooth {
                    let edge = (-(w * w)).exp_m1();
                    (((-c2 / a).exp_m1() - edge) / -edge).max(0.0)
                } else {
                    (-c2 / a).exp()
                }
            }));
            let lights: Vec<Light> = m
                .light
                .iter()
                .filter(|(a, _)| *a > 0.0)
                .map(|&(a, c2)| Light { a, c2, e: if m.smooth { (-c2 / a).exp_m1() } else { (-c2 / a).exp() } })
                .collect();
            if !m.smooth {
                for l in &lights {
                    let at = (l.c2 / l.a).sqrt();
                    if at < lo {
                        t.width_below.push((i, l.e));
                    } else if at < hi {
                        t.width_steps.push((at, i, l.e));
                    }
                }
            }
            t.light.push(lights);
            let mut d2 = m.redundancy.to_vec();
            d2.sort_by(f64::total_cmp);
            t.redundancy.push(d2);
            t.scores.push(m.score);
        }
        t.width_steps.sort_by(|x, y| x.0.total_cmp(&y.0));
        t
    }

    pub(crate) fn len(&self) -> usize {
        self.scores.len()
    }

    /// Whether every measurement has the paper's profile.
    pub(crate) fn all_paper(&self) -> bool {
        !self.smooth.iter().any(|&s| s)
    }

    /// `ln Ψ_i(θ)` (before the power) and, with `DERIVS`, its gradient and the upper triangle of
    /// its Hessian's blocks `[∂²/∂δ_o², ∂²/∂δ_l², ∂²/∂δ_l∂w_l, ∂²/∂w_l², ∂²/∂δ_p², ∂²/∂δ_p∂σ_p, ∂²/∂σ_p²]`.
    #[inline]
    fn log_psi<const DERIVS: bool>(&self, i: usize, theta: &[f64; 5], edge: &(f64, f64, f64)) -> (f64, [f64; 5], [f64; 7]) {
        let [d_o, d_l, w_l, d_p, s_p] = *theta;
        // Every term is `ln(1 + x)`: their product's logarithm, one `ln` a measurement.
        let mut terms = LogOfProduct::default();
        let mut g = [0.0; 5];
        let mut h = [0.0; 7];
        for &e in self.occlusion.of(i) {
            terms.add(d_o * e);
            if DERIVS {
                let v = e / (1.0 + d_o * e);
                g[0] += v;
                h[0] -= v * v;
            }
        }
        let smooth = self.smooth[i];
        for l in self.light.of(i) {
            if l.c2 / (w_l * w_l) >= l.a {
                continue;
            }
            if !smooth {
                terms.add(d_l * l.e);
                if DERIVS {
                    let v = l.e / (1.0 + d_l * l.e);
                    g[1] += v;
                    h[1] -= v * v;
                }
                continue;
            }
            // B = (e − E)/(−E) = 1 − e/E with E = exp(−w²) − 1.
            let (big_e, de, dde) = *edge;
            let b = ((l.e - big_e) / -big_e).max(0.0);
            let q = 1.0 + d_l * b;
            terms.add(d_l * b);
            if DERIVS {
                let db = l.e * de / (big_e * big_e);
                let ddb = l.e * (dde * big_e - 2.0 * de * de) / (big_e * big_e * big_e);
                g[1] += b / q;
                g[2] += d_l * db / q;
                h[1] -= (b / q) * (b / q);
                h[2] += db / (q * q);
                h[3] += d_l * ddb / q - (d_l * db / q) * (d_l * db / q);
            }
        }
        let k = 1.0 / (2.0 * s_p * s_p);
        for &d2 in self.redundancy.of(i) {
            let x = d2 * k;
            if x > REDUNDANCY_CUTOFF {
                break;
            }
            let r = (-x).exp();
            terms.add(d_p * r);
            if DERIVS {
                let q = 1.0 + d_p * r;
                // r' = dr/dσ = r·2x/σ, r'' = r·(4x² − 6x)/σ².
                let dr = r * 2.0 * x / s_p;
                let ddr = r * (4.0 * x * x - 6.0 * x) / (s_p * s_p);
                g[3] += r / q;
                g[4] += d_p * dr / q;
                h[4] -= (r / q) * (r / q);
                h[5] += dr / (q * q);
                h[6] += d_p * ddr / q - (d_p * dr / q) * (d_p * dr / q);
            }
        }
        (self.fixed[i] + terms.ln(), g, h)
    }

    /// The smooth profile's `E = exp(−w²) − 1` and its first two derivatives in `w`.
    fn edge(w: f64) -> (f64, f64, f64) {
        let ew = (-(w * w)).exp();
        ((-(w * w)).exp_m1(), -2.0 * w * ew, (4.0 * w * w - 2.0) * ew)
    }

    fn evaluate_range<const DERIVS: bool>(&self, range: std::ops::Range<usize>, theta: &[f64; 5], p: f64) -> Value {
        let edge = Terms::edge(theta[LIGHT_WIDTH]);
        let mut v = Value::ZERO;
        for i in range {
            let (lp, g, h) = self.log_psi::<DERIVS>(i, theta, &edge);
            let (s, s1, s2) = self.scores[i].eval::<DERIVS>(p * lp);
            v.l += s;
            if !DERIVS || !s.is_finite() {
                continue;
            }
            // ∇L = p·g; ∇²L = p·h (block-diagonal).
            let gl = g.map(|x| p * x);
            for a in 0..5 {
                v.grad[a] += s1 * gl[a];
                for b in a..5 {
                    v.hess[a][b] += s2 * gl[a] * gl[b];
                }
            }
            let blocks = [(0, 0, h[0]), (1, 1, h[1]), (1, 2, h[2]), (2, 2, h[3]), (3, 3, h[4]), (3, 4, h[5]), (4, 4, h[6])];
            for (a, b, x) in blocks {
                v.hess[a][b] += s1 * p * x;
            }
        }
        v
    }

    /// The log-likelihood at θ with power `p`, and with `derivs` its gradient and Hessian in θ.
    pub(crate) fn evaluate(&self, theta: &[f64; 5], p: u32, derivs: bool) -> Value {
        let n = self.len();
        let pw = p as f64;
        let chunk = |c: usize| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(n);
            if derivs { self.evaluate_range::<true>(range, theta, pw) } else { self.evaluate_range::<false>(range, theta, pw) }
        };
        let chunks = n.div_ceil(CHUNK);
        let parts: Vec<Value> =
            if chunks > 1 { (0..chunks).into_par_iter().map(chunk).collect() } else { (0..chunks).map(chunk).collect() };
        let mut v = Value::ZERO;
        for part in &parts {
            v.add(part);
        }
        for a in 0..5 {
            for b in 0..a {
                v.hess[a][b] = v.hess[b][a];
            }
        }
        v
    }

    /// The light.width that maximises the likelihood with the rest of θ fixed (every measurement
    /// with the paper's profile), and that maximum: the likelihood steps where `w = √(c²/a)` of
    /// some light parabola, so a scan over those steps in order, adding one measurement's factor
    /// at a time, finds the best; its middle is returned (the lowest such step on ties).
    pub(crate) fn best_light_width(&self, theta: &[f64; 5], p: u32) -> (f64, f64) {
        let (lo, hi) = BOUNDS[LIGHT_WIDTH];
        let pw = p as f64;
        let mut no_light = *theta;
        no_light[1] = 0.0;
        let edge = Terms::edge(no_light[LIGHT_WIDTH]);
        let mut current: Vec<f64> = (0..self.len()).map(|i| self.log_psi::<false>(i, &no_light, &edge).0).collect();
        for &(i, e) in &self.width_below {
            current[i] += (theta[1] * e).ln_1p();
        }
        // The total as (terms that are not finite, the sum of the finite ones): fewer non-finite first.
        let mut terms: Vec<f64> = current.iter().zip(&self.scores).map(|(&l, s)| s.eval::<false>(pw * l).0).collect();
        let mut bad = terms.iter().filter(|t| !t.is_finite()).count();
        let mut sum: f64 = terms.iter().filter(|t| t.is_finite()).sum();
        let steps = &self.width_steps;
        let mut best = (bad, sum, lo, steps.first().map_or(hi, |s| s.0));
        let mut k = 0;
        while k < steps.len() {
            let w = steps[k].0;
            while k < steps.len() && steps[k].0 == w {
                let (_, i, e) = steps[k];
                current[i] += (theta[1] * e).ln_1p();
                let new = self.scores[i].eval::<false>(pw * current[i]).0;
                for (t, sign) in [(terms[i], -1.0), (new, 1.0)] {
                    if t.is_finite() {
                        sum += sign * t;
                    } else if sign < 0.0 {
                        bad -= 1;
                    } else {
                        bad += 1;
                    }
                }
                terms[i] = new;
                k += 1;
            }
            if bad < best.0 || bad == best.0 && sum > best.1 {
                best = (bad, sum, w, steps.get(k).map_or(hi, |s| s.0));
            }
        }
        let mut t = *theta;
        t[LIGHT_WIDTH] = 0.5 * (best.2 + best.3);
        (t[LIGHT_WIDTH], self.evaluate(&t, p, false).l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two measurements of every score, with parabolas inside and out and revisits near and far.
    fn sample(smooth: bool) -> Terms {
        let occlusion = [(2.0, 0.3, 1.0), (1.5, 4.0, 1.0), (3.0, 0.1, 0.8)];
        let light = [(1.2, 0.5), (0.8, 0.05), (-1.0, 0.2)];
        let redundancy = [0.02, 0.3, 1.5, 40.0];
        let hph = Matrix3::new(0.02, 0.001, 0.0, 0.001, 0.003, 0.0, 0.0, 0.0, 1.0);
        let scores = [
            Score::Errors { u: 3.1, dims: 2.0, constant: -1.0 },
            Score::Errors { u: 0.4, dims: 2.0, constant: -1.0 },
            Score::Innovation { nu: Vector3::new(0.05, -0.02, 0.0), hph, var: [0.01, 0.0004, 0.0], dims: 2 },
            Score::Classes {
                log_x: vec![0.5f64.ln(), 0.3f64.ln(), 0.2f64.ln()].into(),
                log_z: vec![0.2f64.ln(), 0.7f64.ln(), 0.1f64.ln()].into(),
                label: 1,
            },
            Score::Classes {
                log_x: vec![0.6f64.ln(), 0.4f64.ln(), 0.0]
                    .into_iter()
                    .map(|x: f64| if x == 0.0 { f64::NEG_INFINITY } else { x })
                    .collect(),
                log_z: vec![0.5f64.ln(), 0.2f64.ln(), 0.3f64.ln()].into(),
                label: 0,
            },
        ];
        Terms::new(scores.into_iter().enumerate().map(|(k, score)| TermsOf {
            occlusion: &occlusion[..1 + k % 3],
            light: &light[..1 + (k + 1) % 3],
            redundancy: &redundancy[k % 2..],
            fixed_log: 0.1 * k as f64,
            smooth,
            score,
        }))
    }

    #[test]
    fn the_gradient_and_hessian_are_the_likelihoods_derivatives() {
        // Central differences of the value (and of the gradient) at θ away from any parabola's
        // edge, for both profiles and powers; w_l is differentiated with the smooth profile only.
        for smooth in [false, true] {
            let terms = sample(smooth);
            for (theta, p) in [([1.5, 2.0, 1.3, 2.5, 0.4], 1u32), ([0.3, 6.0, 2.1, 0.7, 1.1], 2)] {
                let v = terms.evaluate(&theta, p, true);
                assert!(v.l.is_finite());
                assert_eq!(v.l, terms.evaluate(&theta, p, false).l);
                for a in 0..5 {
                    if a == LIGHT_WIDTH && !smooth {
                        continue;
                    }
                    let h = 1e-5 * theta[a].abs().max(1.0);
                    let at = |d: f64| {
                        let mut t = theta;
                        t[a] += d;
                        terms.evaluate(&t, p, true)
                    };
                    let (up, down) = (at(h), at(-h));
                    let g = (up.l - down.l) / (2.0 * h);
                    assert!((g - v.grad[a]).abs() < 1e-5 * g.abs().max(1.0), "smooth {smooth}, θ{a}: {g} vs {}", v.grad[a]);
                    for b in 0..5 {
                        if b == LIGHT_WIDTH && !smooth {
                            continue;
                        }
                        let hd = (up.grad[b] - down.grad[b]) / (2.0 * h);
                        assert!(
                            (hd - v.hess[a][b]).abs() < 1e-4 * hd.abs().max(1.0),
                            "smooth {smooth}, H[{a}][{b}]: {hd} vs {}",
                            v.hess[a][b]
                        );
                    }
                }
            }
        }
    }
}
