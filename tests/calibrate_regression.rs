//! The fit against a regression fixture: estimates, profile intervals and likelihoods that the
//! previous optimiser (Nelder–Mead over every parameter, profiles one after the other) produced on
//! fixed logs, stored in `tests/data/calibration/` (its README says how they were made). These are
//! the old code's outputs, not values chosen for the test. The fit must reach at least the stored
//! maximum, from which Nelder–Mead cannot climb; where the maxima are equal, reproduce the
//! estimates and intervals to 1e-3 (an end that differs is shown wrong by a search of its own);
//! and give the same result whatever the thread count.

use std::path::PathBuf;

use permap::Task;
use permap::calibrate::{BOUNDS, Fit, FitOptions, MeasurementLog, Objective, PARAMETERS, fit_log};
use permap::testkit::calibrate::{flat_log_likelihood, nelder_mead_maximum, reduce, split};
use serde_json::Value;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/calibration").join(name)
}

/// `permap calibrate`'s defaults: 95% intervals, 20% of the groups held out by seed 0, both powers.
fn fit(log: &str, task: Task, truth: bool) -> Fit {
    let mut log = MeasurementLog::load(data(log)).unwrap();
    if !truth {
        log.measurements.iter_mut().for_each(|m| m.truth = None);
    }
    fit_log(&log, task, &FitOptions::default()).unwrap()
}

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-3 * want.abs().max(1.0)
}

/// Every difference between `fit` and the stored output `want`, one line each. A parameter that
/// neither fit identifies (both intervals the whole box) has no value to compare: any value is
/// inside its interval, and the optimisers stop at different points of its flat ridge.
fn differences(fit: &Fit, want: &Value) -> Vec<String> {
    let mut out = Vec::new();
    let w = &want["fit"];
    let number = |out: &mut Vec<String>, name: &str, got: f64, want: &Value| {
        let want = want.as_f64().unwrap_or_else(|| panic!("{name} in the fixture"));
        if !close(got, want) {
            out.push(format!("{name}: {got} against {want}"));
        }
    };
    number(&mut out, "log_likelihood.after", fit.log_likelihood.1, &w["log_likelihood"]["after"]);
    number(&mut out, "log_likelihood.before", fit.log_likelihood.0, &w["log_likelihood"]["before"]);
    for (p, key) in [(0, "1"), (1, "2")] {
        number(
            &mut out,
            &format!("log_likelihood_by_psi_power.{key}"),
            fit.log_likelihood_by_power[p],
            &w["log_likelihood_by_psi_power"][key],
        );
    }
    number(&mut out, "held_out.log_likelihood_after", fit.held_out_log_likelihood.1, &w["held_out"]["log_likelihood_after"]);
    for (i, f) in fit.parameters.iter().enumerate() {
        let o = &w["parameters"][PARAMETERS[i]];
        let at = (o["interval_at_bound"][0].as_bool().unwrap(), o["interval_at_bound"][1].as_bool().unwrap());
        let unidentified = at == (true, true) && f.at_bound == (true, true);
        if !unidentified {
            number(&mut out, &format!("{}.value", f.name), f.value, &o["value"]);
        }
        number(&mut out, &format!("{}.interval[0]", f.name), f.interval.0, &o["interval"][0]);
        number(&mut out, &format!("{}.interval[1]", f.name), f.interval.1, &o["interval"][1]);
        if f.at_bound != at {
            out.push(format!("{}.interval_at_bound: {:?} against {at:?}", f.name, f.at_bound));
        }
    }
    if Some(fit.factors.psi_power as u64) != w["psi_power"].as_u64() {
        out.push(format!("psi_power: {} against {}", fit.factors.psi_power, w["psi_power"]));
    }
    if (fit.train as u64, fit.held_out as u64)
        != (w["measurements"]["train"].as_u64().unwrap(), w["measurements"]["held_out"].as_u64().unwrap())
    {
        out.push(format!("measurements: {} + {} against {}", fit.train, fit.held_out, w["measurements"]));
    }
    out
}

fn reference(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(data(name)).unwrap()).unwrap()
}

/// The fixtures: the log, the task, whether ground truth is used, the stored output and its
/// objective.
const CASES: [(&str, Task, bool, &str, Objective); 4] = [
    ("simulated.jsonl", Task::Metric, true, "simulated.metric.json", Objective::MetricErrors),
    ("simulated.jsonl", Task::Metric, false, "simulated.metric_no_truth.json", Objective::MetricInnovations),
    ("simulated.jsonl", Task::Semantic, true, "simulated.semantic.json", Objective::SemanticTruth),
    ("basic_complete.jsonl", Task::Metric, true, "basic_complete.metric.json", Objective::MetricErrors),
];

/// The stored estimate θ, its power and its maximum.
fn previous(want: &Value) -> ([f64; 5], u32, f64) {
    let w = &want["fit"];
    let theta = std::array::from_fn(|i| w["parameters"][PARAMETERS[i]]["value"].as_f64().unwrap());
    (theta, w["psi_power"].as_u64().unwrap() as u32, w["log_likelihood"]["after"].as_f64().unwrap())
}

/// The training part of a fixture, as the fit splits it (seed 0, 20% held out).
fn training(log: &str, task: Task, truth: bool, objective: Objective) -> Vec<permap::testkit::calibrate::Reduced> {
    let mut log = MeasurementLog::load(data(log)).unwrap();
    if !truth {
        log.measurements.iter_mut().for_each(|m| m.truth = None);
    }
    split(reduce(&log, task, objective).unwrap(), 0.2, 0).0
}

#[test]
fn the_likelihood_at_the_previous_estimates_is_the_previous_maximum() {
    // The objective has not changed: the stored θ scores what the previous code reported.
    for (log, task, truth, want, objective) in CASES {
        let (theta, p, l) = previous(&reference(want));
        let got = flat_log_likelihood(&training(log, task, truth, objective), &theta, p);
        assert!((got - l).abs() <= 1e-9 * l.abs().max(1.0), "{want}: {got} against {l}");
    }
}

#[test]
fn the_fit_reaches_at_least_the_previous_maximum_and_nelder_mead_cannot_climb_from_it() {
    // Nelder–Mead stopped below the maximum on three of the four fixtures (on the redundancy
    // factor's ridge, which took the correlated parameters with it); where the maxima agree (the
    // semantic fixture) the estimates and intervals must agree to 1e-3 too, but for the one end
    // that `the_previous_semantic_light_width_interval_ended_too_early` shows was wrong.
    let explained = [
        ("simulated.semantic.json", "light.width.interval[1]: 20 against 1.2162650939668485"),
        ("simulated.semantic.json", "light.width.interval_at_bound: (false, true) against (false, false)"),
    ];
    let mut failures = Vec::new();
    for (log, task, truth, want_name, objective) in CASES {
        let want = reference(want_name);
        let f = fit(log, task, truth);
        for (k, key) in ["1", "2"].iter().enumerate() {
            let old = want["fit"]["log_likelihood_by_psi_power"][key].as_f64().unwrap();
            if f.log_likelihood_by_power[k] < old - 1e-9 * old.abs().max(1.0) {
                failures.push(format!("{want_name}: the maximum at p = {key}, {} against {old}", f.log_likelihood_by_power[k]));
            }
        }
        let theta: [f64; 5] = std::array::from_fn(|i| f.parameters[i].value);
        let (_, climbed) = nelder_mead_maximum(&training(log, task, truth, objective), f.factors.psi_power, theta);
        if climbed > f.log_likelihood.1 + 1e-6 {
            failures.push(format!("{want_name}: Nelder–Mead climbs from the fit's {} to {climbed}", f.log_likelihood.1));
        }
        if close(f.log_likelihood.1, previous(&want).2) {
            for d in differences(&f, &want) {
                if !explained.iter().any(|&(name, e)| name == want_name && d == e) {
                    failures.push(format!("{want_name}: {d}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn the_previous_semantic_light_width_interval_ended_too_early() {
    // A grid over light.delta and occlusion.delta at light.width = 20 (the redundancy parameters
    // at the stored estimate, which the likelihood hardly depends on) finds a point within the
    // 95% threshold of the maximum, so the profile interval reaches the bound, as the fit says,
    // and not 1.216 as the stored output says.
    let want = reference("simulated.semantic.json");
    let (theta, p, l_max) = previous(&want);
    let train = training("simulated.jsonl", Task::Semantic, true, Objective::SemanticTruth);
    let mut best = f64::NEG_INFINITY;
    for i in 0..=200 {
        for j in 0..=20 {
            let t = [50.0 * (j as f64 / 20.0).powi(2), 50.0 * (i as f64 / 200.0).powi(2), 20.0, theta[3], theta[4]];
            best = best.max(flat_log_likelihood(&train, &t, p));
        }
    }
    let threshold = 0.5 * permap::testkit::calibrate::chi2_quantile(1.0, 0.95);
    assert!(l_max - best < threshold, "the best at w = 20 is {} below the maximum", l_max - best);
    let f = fit("simulated.jsonl", Task::Semantic, true);
    assert_eq!((f.parameters[2].interval.1, f.parameters[2].at_bound.1), (BOUNDS[2].1, true));
}

#[test]
fn the_comparison_can_fail() {
    // The same check against the stored semantic output with one interval end moved by 1e-2 and
    // one value by 2e-3 (relative) reports both (beside the explained light.width end).
    let f = fit("simulated.jsonl", Task::Semantic, true);
    let mut want = reference("simulated.semantic.json");
    let p = &mut want["fit"]["parameters"][PARAMETERS[2]];
    p["interval"][0] = (p["interval"][0].as_f64().unwrap() * (1.0 + 1e-2)).into();
    p["value"] = (p["value"].as_f64().unwrap() * (1.0 + 2e-3)).into();
    let d = differences(&f, &want);
    assert_eq!(d.len(), 4, "{d:?}");
}

#[test]
fn the_fit_is_the_same_whatever_the_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| fit("basic_complete.jsonl", Task::Metric, true))
    };
    let one = run(1);
    assert_eq!(one, run(3));
    assert_eq!(one, run(2));
}
