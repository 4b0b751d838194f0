//! The maximisation of the likelihood over some of θ's parameters: Newton's method on the
//! measurements' flat layout ([`Terms`], exact gradient and Hessian) where the objective scores
//! each measurement by its own `ln Ψ`, Nelder–Mead in the unbounded space for the replayed filter;
//! and an exact scan of light.width where the likelihood is a step function of it.

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;

use super::likelihood::{Reduced, log_likelihood, terms};
use super::newton;
use super::parameters::{BOUNDS, LIGHT_WIDTH, from_unit, to_unit};
use super::terms::Terms;
use crate::error::{PermapError, Result};

/// A fit's training measurements, with their flat layout where the objective has one.
pub(crate) struct Training<'a> {
    pub data: &'a [Reduced],
    /// `None` for the replayed filter (scored by sequence, not per measurement).
    pub terms: Option<Terms>,
}

impl<'a> Training<'a> {
    pub(crate) fn new(data: &'a [Reduced]) -> Training<'a> {
        Training { data, terms: terms(data) }
    }

    /// The log-likelihood at θ and power `p`.
    pub(crate) fn log_likelihood(&self, theta: &[f64; 5], p: u32) -> f64 {
        match &self.terms {
            Some(t) => t.evaluate(theta, p, false).l,
            None => log_likelihood(self.data, theta, p),
        }
    }

    /// Whether light.width is searched exactly ([`Terms::best_light_width`]): with the paper's
    /// profile the factor inside a parabola does not depend on `w`, which only moves measurements
    /// in and out, so the likelihood is a step function of `w` (flat between steps, which neither
    /// Nelder–Mead nor a gradient can climb). Each measurement's term must be its own.
    fn exact_width(&self) -> Option<&Terms> {
        self.terms.as_ref().filter(|t| t.len() > 0 && t.all_paper())
    }
}

/// The log-likelihood of `data` through its flat layout ([`Training::log_likelihood`]).
#[cfg(any(test, feature = "testkit"))]
pub fn flat_log_likelihood(data: &[Reduced], theta: &[f64; 5], p: u32) -> f64 {
    Training::new(data).log_likelihood(theta, p)
}

/// Nelder–Mead over every parameter from `start` (restarted while it improves): an optimiser
/// independent of Newton's method, to check that a fit's maximum is one.
#[cfg(any(test, feature = "testkit"))]
pub fn nelder_mead_maximum(data: &[Reduced], p: u32, start: [f64; 5]) -> ([f64; 5], f64) {
    nelder_mead(&Training::new(data), p, start, &[0, 1, 2, 3, 4], 3000).expect("Nelder–Mead runs")
}

/// Whether `data`'s light.width is searched exactly (see [`Training`]).
pub fn exact_width(data: &[Reduced]) -> bool {
    Training::new(data).exact_width().is_some()
}

/// The best light.width for the rest of `theta` and its likelihood ([`Terms::best_light_width`]);
/// `data` must be searched exactly ([`exact_width`]).
pub fn best_light_width(data: &[Reduced], theta: &[f64; 5], p: u32) -> (f64, f64) {
    Training::new(data).exact_width().expect("the paper's profile, each measurement scored alone").best_light_width(theta, p)
}

/// Maximises the likelihood over the `free` parameters from `start`; returns θ and the maximum.
/// Where light.width is searched exactly, by coordinate ascent: the other free parameters, then
/// the best width for them, until a round gains less than 1e-6. `iters` caps Nelder–Mead's
/// iterations (Newton's method has its own cap).
pub(crate) fn maximise(training: &Training, p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    let Some(terms) = training.exact_width().filter(|_| free.contains(&LIGHT_WIDTH)) else {
        return climb(training, p, start, free, iters);
    };
    let others: Vec<usize> = free.iter().copied().filter(|&i| i != LIGHT_WIDTH).collect();
    let mut theta = start;
    theta[LIGHT_WIDTH] = terms.best_light_width(&theta, p).0;
    let mut best = f64::NEG_INFINITY;
    for _ in 0..8 {
        let (mut t, l) = climb(training, p, theta, &others, iters)?;
        let (w, lw) = terms.best_light_width(&t, p);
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

/// The redundancy factor's starts beside the fit's own: `(δ_p, σ_p)` over the box. Its
/// likelihood has a ridge (a larger `δ_p` with a narrower `σ_p` explains the same revisits), and
/// where `δ_p` reaches its lower bound `σ_p` has no gradient, so a local search from one start can
/// stop on that face below a maximum inside (seen on small logs). Each start is searched from the
/// first search's optimum with these two values replaced.
const REDUNDANCY_STARTS: [(f64, f64); 15] = [
    (0.3, 0.015),
    (0.3, 0.05),
    (0.3, 0.15),
    (0.3, 0.5),
    (0.3, 1.5),
    (3.0, 0.015),
    (3.0, 0.05),
    (3.0, 0.15),
    (3.0, 0.5),
    (3.0, 1.5),
    (30.0, 0.015),
    (30.0, 0.05),
    (30.0, 0.15),
    (30.0, 0.5),
    (30.0, 1.5),
];

/// The maximum over every parameter: [`maximise`] from `start` and, where the measurements have
/// their flat layout, again from each of [`REDUNDANCY_STARTS`] (in parallel); the most likely, the
/// earliest on a tie, so the result does not depend on the thread count.
pub(crate) fn maximise_all(training: &Training, p: u32, start: [f64; 5], iters: u64) -> Result<([f64; 5], f64)> {
    use rayon::prelude::*;
    let all: Vec<usize> = (0..5).collect();
    let first = maximise(training, p, start, &all, iters)?;
    if training.terms.is_none() {
        return Ok(first);
    }
    let others = REDUNDANCY_STARTS
        .par_iter()
        .map(|&(delta, sigma)| {
            let mut s = first.0;
            (s[3], s[4]) = (delta, sigma);
            maximise(training, p, s, &all, iters)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut best = first;
    for found in others {
        if found.1 > best.1 {
            best = found;
        }
    }
    Ok(best)
}

/// The maximum over `free` from `start`: Newton's method where the measurements have their flat
/// layout and the likelihood at `start` is finite, else Nelder–Mead.
fn climb(training: &Training, p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    if free.is_empty() {
        return Ok((start, training.log_likelihood(&start, p)));
    }
    if let Some(found) = training.terms.as_ref().and_then(|t| newton::maximise(t, p, start, free)) {
        return Ok(found);
    }
    nelder_mead(training, p, start, free, iters)
}

/// The negative log-likelihood over the free parameters (in the unbounded space), the others fixed.
struct Cost<'a> {
    training: &'a Training<'a>,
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
        let l = self.training.log_likelihood(&self.theta(y), self.p);
        Ok(if l.is_finite() { -l } else { f64::MAX / 4.0 })
    }
}

/// Nelder–Mead over the `free` parameters from `start`, restarted while it improves.
fn nelder_mead(training: &Training, p: u32, start: [f64; 5], free: &[usize], iters: u64) -> Result<([f64; 5], f64)> {
    let cost = Cost { training, p, base: start, free: free.to_vec() };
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
        let res = Executor::new(Cost { training, p, base: start, free: free.to_vec() }, solver)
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
