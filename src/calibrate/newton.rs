//! Newton's method on the log-likelihood inside θ's box, with the exact gradient and Hessian of
//! [`Terms::evaluate`]: a projected, Levenberg–Marquardt damped step over the free parameters that
//! no bound holds (a parameter on a bound whose gradient points out of the box stays there), each
//! step accepted only where the likelihood rises, until a step gains less than [`GAIN_TOLERANCE`] per measurement.
//!
//! Written here rather than taken from `argmin`: its trust-region solver has no convergence test
//! (it runs to its iteration cap), knows no bounds, and asks for the cost, the gradient and the
//! Hessian in three passes over the log where one pass gives all three.

use nalgebra::{DMatrix, DVector};

use super::parameters::BOUNDS;
use super::terms::{Terms, Value};

/// A step that raises the log-likelihood by less than this, per measurement, ends the search: a
/// sum over more measurements is known to fewer digits, and its maximiser moves less for the same
/// gain, so a fixed tolerance would spend its last passes on rounding in a large log.
pub(crate) const GAIN_TOLERANCE: f64 = 1e-9;

/// Steps at most (each one pass over the log, plus one per rejected trial).
const MAX_STEPS: usize = 100;

/// Maximises the likelihood over the `free` parameters from `start` (the others held); returns θ
/// and the maximum, or `None` where the likelihood at `start` is not finite (no gradient to
/// follow).
pub(crate) fn maximise(terms: &Terms, p: u32, start: [f64; 5], free: &[usize]) -> Option<([f64; 5], f64)> {
    let mut x = start;
    for &j in free {
        x[j] = x[j].clamp(BOUNDS[j].0, BOUNDS[j].1);
    }
    let mut cur = terms.evaluate(&x, p, true);
    if !cur.l.is_finite() {
        return None;
    }
    let tolerance = GAIN_TOLERANCE * terms.len().max(1) as f64;
    let mut lambda = 0.0;
    'steps: for _ in 0..MAX_STEPS {
        // The free parameters that no bound holds.
        let act: Vec<usize> = free
            .iter()
            .copied()
            .filter(|&j| !(x[j] <= BOUNDS[j].0 && cur.grad[j] <= 0.0) && !(x[j] >= BOUNDS[j].1 && cur.grad[j] >= 0.0))
            .collect();
        if act.is_empty() {
            break;
        }
        let n = act.len();
        let neg_h = DMatrix::from_fn(n, n, |r, c| -cur.hess[act[r]][act[c]]);
        let g = DVector::from_fn(n, |r, _| cur.grad[act[r]]);
        let top = (0..n).map(|r| neg_h[(r, r)].abs()).fold(0.0, f64::max);
        let scale: Vec<f64> = (0..n).map(|r| neg_h[(r, r)].abs().max(1e-9 * top).max(f64::MIN_POSITIVE)).collect();
        loop {
            let mut m = neg_h.clone();
            for r in 0..n {
                m[(r, r)] += lambda * scale[r];
            }
            let Some(ch) = m.cholesky() else {
                lambda = damp_more(lambda);
                if lambda > 1e12 {
                    break 'steps;
                }
                continue;
            };
            let step = ch.solve(&g);
            let mut y = x;
            for (r, &j) in act.iter().enumerate() {
                y[j] = (x[j] + step[r]).clamp(BOUNDS[j].0, BOUNDS[j].1);
            }
            // The gain the quadratic model predicts for the (clamped) step: below the tolerance,
            // no step of this damping or more can gain more.
            let d = DVector::from_fn(n, |r, _| y[act[r]] - x[act[r]]);
            let predicted = g.dot(&d) - 0.5 * d.dot(&(&neg_h * &d));
            if !(predicted >= tolerance) {
                break 'steps;
            }
            let trial: Value = terms.evaluate(&y, p, true);
            if trial.l.is_finite() && trial.l > cur.l {
                let gain = trial.l - cur.l;
                (x, cur) = (y, trial);
                lambda = if lambda < 1e-6 { 0.0 } else { lambda * 0.25 };
                if gain < tolerance {
                    break 'steps;
                }
                break;
            }
            lambda = damp_more(lambda);
        }
    }
    Some((x, cur.l))
}

fn damp_more(lambda: f64) -> f64 {
    if lambda == 0.0 { 1e-4 } else { lambda * 8.0 }
}
