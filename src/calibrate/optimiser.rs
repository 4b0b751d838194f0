//! The maximisation of the likelihood over some of θ's parameters: Nelder–Mead in the unbounded
//! space, restarted while it improves, and an exact scan of light.width where the likelihood is a
//! step function of it.

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;

use super::likelihood::{Data, Reduced, log_likelihood};
use super::parameters::{BOUNDS, LIGHT_WIDTH, from_unit, to_unit};
use crate::error::{PermapError, Result};
use crate::scene::Profile;
/// The negative log-likelihood over the free parameters (in the unbounded space), the others fixed.
struct Cost<'a> {
    data: &'a [Reduced],
    p: u32,
    base: [f64; 5],
    free: Vec<usize>,
}

impl Cost<'_> {
    fn theta(&self, y: &[f64]) -> [f64; 5] {
        let mut t = self.base;
        for (&i, &v) in self.free.iter().zip(y) {
            t[i] = from_unit(v, BOUNDS[i]);
        }
        t
    }
}

impl CostFunction for Cost<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, y: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        let l = log_likelihood(self.data, &self.theta(y), self.p);
        Ok(if l.is_finite() { -l } else { f64::MAX / 4.0 })
    }
}

/// Maximises the likelihood over the `free` parameters from `start`; returns θ and the maximum.
/// Where light.width is searched exactly ([`exact_width`]), by coordinate ascent: Nelder–Mead over
/// the other free parameters, then the best width for them, until a round no longer improves.
pub(crate) fn maximise(data: &[Reduced], p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    if !(free.contains(&LIGHT_WIDTH) && exact_width(data)) {
        return nelder_mead(data, p, start, free, iters);
    }
    let others: Vec<usize> = free.iter().copied().filter(|&i| i != LIGHT_WIDTH).collect();
    let mut theta = start;
    theta[LIGHT_WIDTH] = best_light_width(data, &theta, p).0;
    let mut best = f64::NEG_INFINITY;
    for _ in 0..8 {
        let (mut t, l) = nelder_mead(data, p, theta, &others, iters)?;
        let (w, lw) = best_light_width(data, &t, p);
        let l = if lw >= l {
            t[LIGHT_WIDTH] = w;
            lw
        } else {
            l
        };
        let improved = l > best + 1e-6;
        if l > best {
            (theta, best) = (t, l);
        }
        if !improved {
            break;
        }
    }
    Ok((theta, best))
}

/// Whether light.width is searched exactly ([`best_light_width`]) rather than by Nelder–Mead: with
/// the paper's profile the factor inside a parabola does not depend on `w`, which only moves
/// measurements in and out, so the likelihood is a step function of `w` (flat between steps, which
/// Nelder–Mead cannot climb). Each measurement's term must be its own (not a replayed filter's).
pub fn exact_width(data: &[Reduced]) -> bool {
    !data.is_empty() && data.iter().all(|r| r.profile == Profile::Paper && !matches!(r.data, Data::Replay { .. }))
}

/// The light.width that maximises the likelihood with the rest of `theta` fixed (paper profile), and
/// that maximum: the likelihood steps where `w = √(c²/a)` of some light parabola, so a scan over
/// those steps in order, adding one measurement's factor at a time, finds the best; its middle is
/// returned (the lowest such step on ties).
pub fn best_light_width(data: &[Reduced], theta: &[f64; 5], p: u32) -> (f64, f64) {
    let (lo, hi) = BOUNDS[LIGHT_WIDTH];
    let pw = p as f64;
    // Each measurement's ln Ψ with only the parabolas inside at the lower bound, and the steps
    // `(w, measurement, ln f)` where one more comes inside (c²/w² < a  <=>  w > √(c²/a)).
    let mut no_light = *theta;
    no_light[1] = 0.0;
    let mut current = Vec::with_capacity(data.len());
    let mut steps: Vec<(f64, usize, f64)> = Vec::new();
    for (i, r) in data.iter().enumerate() {
        let mut l = r.log_psi(&no_light);
        for &(a, c2) in r.light.iter().filter(|(a, _)| *a > 0.0) {
            let term = (theta[1] * (-c2 / a).exp()).ln_1p();
            let at = (c2 / a).sqrt();
            if at < lo {
                l += term;
            } else if at < hi {
                steps.push((at, i, term));
            }
        }
        current.push(l);
    }
    steps.sort_by(|x, y| x.0.total_cmp(&y.0));
    // The total as (terms that are not finite, the sum of the finite ones): fewer non-finite first.
    let mut terms: Vec<f64> = data.iter().zip(&current).map(|(r, &l)| r.log_likelihood(pw * l)).collect();
    let mut bad = terms.iter().filter(|t| !t.is_finite()).count();
    let mut sum: f64 = terms.iter().filter(|t| t.is_finite()).sum();
    let mut best = (bad, sum, lo, steps.first().map_or(hi, |s| s.0));
    let mut k = 0;
    while k < steps.len() {
        let w = steps[k].0;
        while k < steps.len() && steps[k].0 == w {
            let (_, i, term) = steps[k];
            current[i] += term;
            let new = data[i].log_likelihood(pw * current[i]);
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
    (t[LIGHT_WIDTH], log_likelihood(data, &t, p))
}

/// Nelder–Mead over the `free` parameters from `start`, restarted while it improves.
fn nelder_mead(data: &[Reduced], p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    let cost = Cost { data, p, base: start, free: free.to_vec() };
    if free.is_empty() {
        return Ok((start, log_likelihood(data, &start, p)));
    }
    let mut y: Vec<f64> = free.iter().map(|&i| to_unit(start[i], BOUNDS[i])).collect();
    let mut best = f64::INFINITY;
    // Restarted until a restart no longer improves: Nelder–Mead can stall on a ridge.
    for _ in 0..4 {
        let mut simplex = vec![y.clone()];
        for j in 0..y.len() {
            let mut v = y.clone();
            v[j] += 0.7;
            simplex.push(v);
        }
        let solver =
            NelderMead::new(simplex).with_sd_tolerance(1e-7).map_err(|e| PermapError::Numerical(format!("calibration: {e}")))?;
        let res = Executor::new(Cost { data, p, base: start, free: free.to_vec() }, solver)
            .configure(|s| s.max_iters(iters))
            .run()
            .map_err(|e| PermapError::Numerical(format!("calibration: {e}")))?;
        let c = res.state().get_best_cost();
        let improved = c < best - 1e-6;
        if c < best {
            best = c;
            y = res.state().get_best_param().cloned().unwrap_or(y);
        }
        if !improved {
            break;
        }
    }
    Ok((cost.theta(&y), -best))
}
