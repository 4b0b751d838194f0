//! `permap.calibrate`: the fit of `permap calibrate` (the perceptual factors' parameters fitted to
//! a measurement log, a robot's or one simulated from training environments), by the library calls
//! the CLI makes, with the GIL released.

use std::path::PathBuf;

use permap::calibrate::{FitOptions, Objective, fit_log};
use permap::model::EstimatorKind;
use permap::sim::{ExperimentConfig, WorldKind};
use permap::{BackendChoice, Evaluator, Task};
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::errors::{detached, to_py, value_error};
use crate::evaluator::parse;
use crate::log::LogSource;

/// The objective `objective` names (`None`: the library's choice from the log's ground truth).
fn objective(name: &str) -> PyResult<Option<Objective>> {
    Ok(Some(match name {
        "auto" => return Ok(None),
        "errors" => Objective::MetricErrors,
        "innovations" => Objective::MetricInnovations,
        "filter" => Objective::MetricFilter,
        "truth" => Objective::SemanticTruth,
        "next" => Objective::SemanticNext,
        other => {
            return Err(value_error(format!(
                "objective: unknown objective {other:?}; expected auto, errors, innovations, filter (metric), truth or next (semantic)"
            )));
        }
    }))
}

/// The powers of Ψ the fit may choose, from `psi_power` (`"auto"`, 1 or 2).
fn powers(obj: &Bound<'_, PyAny>) -> PyResult<[bool; 2]> {
    if obj.is_instance_of::<PyString>() {
        return match obj.extract::<String>()?.as_str() {
            "auto" => Ok([true, true]),
            "1" => Ok([true, false]),
            "2" => Ok([false, true]),
            other => Err(value_error(format!("psi_power: {other:?}; expected \"auto\", 1 or 2"))),
        };
    }
    match obj.extract::<i64>() {
        Ok(1) => Ok([true, false]),
        Ok(2) => Ok([false, true]),
        _ => Err(value_error(format!("psi_power: {}; expected \"auto\", 1 or 2", obj.repr()?))),
    }
}

/// The evaluator that checks the fit's ln Ψ (`None` or `"none"`: no check).
fn check_backend(name: Option<&str>) -> PyResult<Option<BackendChoice>> {
    match name {
        None | Some("none") => Ok(None),
        Some(b) => parse(b, "backend").map(Some),
    }
}

/// Fits the perceptual factors' parameters (MODEL.md "Calibrated factors") to a measurement log,
/// as ``permap calibrate`` does, and returns its output: ``task``, the ``factors`` block (SCENE.md:
/// the fitted values, ready for a scene or ``permap experiment --factors``) and ``fit`` (each
/// parameter's value and profile-likelihood interval at ``level``, the chosen ``psi_power``, the
/// log-likelihoods before and after, the held-out check and, unless ``backend`` is ``None``, the
/// fit's ln Ψ checked through that evaluator).
///
/// The log is the file ``log``, or ``log_text`` (its content; errors name it ``<log>``, map files of
/// its scenes are read from the working directory), or else one simulated as the CLI does: Complete's
/// runs in ``envs`` training environments (``world``: ``"circles"`` or ``"maps"``) of ``steps``
/// planning steps, drawn from ``seed``. ``seed`` also draws the hold-out split (``held_out``: the
/// share of (run, target) groups held out). ``no_truth`` fits without the log's ground truth;
/// ``objective`` is ``"auto"`` (errors or truth with ground truth, else innovations or next),
/// ``"errors"``, ``"innovations"``, ``"filter"`` (metric) or ``"truth"``, ``"next"`` (semantic);
/// ``psi_power`` is ``"auto"`` (the more likely of 1 and 2), 1 or 2. ``estimator`` is the metric
/// update the simulated runs fuse with and ``"filter"`` replays: ``"iekf"`` (the default, the
/// experiment's), ``"ekf"`` (the paper's filter) or ``"ukf"``.
///
/// A bad log raises ``permap.LogError`` naming the file (or ``<log>``), the line and the field.
#[pyfunction]
#[pyo3(signature = (task, log = None, *, log_text = None, envs = None, steps = None, world = None, seed = 0, no_truth = false, objective = "auto", psi_power = None, level = 0.95, held_out = 0.2, backend = Some("auto"), estimator = "iekf"))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate<'py>(
    py: Python<'py>,
    task: &str,
    log: Option<PathBuf>,
    log_text: Option<&str>,
    envs: Option<usize>,
    steps: Option<usize>,
    world: Option<&str>,
    seed: u64,
    no_truth: bool,
    objective: &str,
    psi_power: Option<&Bound<'py, PyAny>>,
    level: f64,
    held_out: f64,
    backend: Option<&str>,
    estimator: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let task: Task = parse(task, "task")?;
    let estimator: EstimatorKind = estimator.parse().map_err(|e| value_error(format!("estimator: {e}")))?;
    let objective = self::objective(objective)?;
    let powers = psi_power.map(powers).transpose()?.unwrap_or([true, true]);
    let check = check_backend(backend)?;
    if !(held_out >= 0.0 && held_out < 1.0) {
        return Err(value_error(format!("held_out: {held_out} is not in [0, 1)")));
    }
    let source = match (&log, log_text) {
        (Some(_), Some(_)) => return Err(value_error("log and log_text: give one of them, not both")),
        (Some(path), None) => Some(LogSource::File(path)),
        (None, Some(text)) => Some(LogSource::Text { text, source: "<log>" }),
        (None, None) => None,
    };
    let simulated = match source {
        Some(_) => {
            if let Some(name) = [("envs", envs.is_some()), ("steps", steps.is_some()), ("world", world.is_some())]
                .iter()
                .find_map(|(name, given)| given.then_some(name))
            {
                return Err(value_error(format!("{name}: describes the simulated log; a log is given (log or log_text)")));
            }
            None
        }
        None => {
            let world_kind: WorldKind = parse(world.unwrap_or("circles"), "world")?;
            let config = ExperimentConfig {
                steps: steps.unwrap_or(50),
                world_kind,
                plots: false,
                estimator,
                ..ExperimentConfig::default()
            };
            config.check().map_err(|e| match e {
                permap::PermapError::InvalidRequest(m) => value_error(m),
                other => to_py(other),
            })?;
            let envs = envs.unwrap_or(20);
            if envs == 0 {
                return Err(value_error("envs: must be at least 1"));
            }
            Some((config, envs))
        }
    };
    let options = FitOptions { level, held_out, seed, intervals: true, powers, estimator };
    let json = detached(py, || {
        let mut log = match (&source, &simulated) {
            (Some(source), _) => source.read()?,
            (None, Some((config, envs))) => permap::sim::training_log(config, task, *envs, seed).map_err(to_py)?,
            (None, None) => unreachable!("a log or a simulated one"),
        };
        if no_truth {
            log.measurements.iter_mut().for_each(|m| m.truth = None);
        }
        let mut fit = match objective {
            None => fit_log(&log, task, &options),
            Some(o) => permap::calibrate::fit_log_with(&log, task, o, &options),
        }
        .map_err(to_py)?;
        if let Some(choice) = check {
            let mut ev = Evaluator::new(choice).map_err(to_py)?;
            fit.evaluator = Some(permap::calibrate::check_with_evaluator(&log, &fit, &mut ev).map_err(to_py)?);
        }
        Ok(fit.to_json().to_string())
    })?;
    py.import("json")?.call_method1("loads", (json,))
}
