//! The JSON of a fit: the factor block in the scene's format (SCENE.md) and the whole output of
//! `permap calibrate`, and the factor block read back from such an output or a scene file.

use super::fit::Fit;
use crate::error::{PermapError, Result};
use crate::scene::{FactorConfig, Profile};
use crate::vocab::Task;
impl Fit {
    /// The scene's `factors` block (SCENE.md) with the fitted values.
    pub fn factors_json(&self) -> serde_json::Value {
        factors_block(&self.factors)
    }

    /// The whole output: `task`, the `factors` block, and `fit` (values, intervals, likelihoods,
    /// held-out consistency).
    pub fn to_json(&self) -> serde_json::Value {
        let params: serde_json::Map<String, serde_json::Value> = self
            .parameters
            .iter()
            .map(|f| {
                (
                    f.name.to_string(),
                    serde_json::json!({ "value": f.value, "interval": [f.interval.0, f.interval.1], "interval_at_bound": [f.at_bound.0, f.at_bound.1] }),
                )
            })
            .collect();
        let mut fit = serde_json::json!({
            "objective": self.objective.describe(),
            "level": self.level,
            "parameters": params,
            "psi_power": self.factors.psi_power,
            "log_likelihood_by_psi_power": { "1": finite_or_null(self.log_likelihood_by_power[0]), "2": finite_or_null(self.log_likelihood_by_power[1]) },
            "measurements": { "train": self.train, "held_out": self.held_out },
            "log_likelihood": { "before": self.log_likelihood.0, "after": self.log_likelihood.1 },
            "held_out": { "log_likelihood_before": self.held_out_log_likelihood.0, "log_likelihood_after": self.held_out_log_likelihood.1 },
        });
        if let Some(kind) = self.estimator {
            fit["estimator"] = kind.name().into();
        }
        if let Some((b, a, (lo, hi))) = self.held_out_nis {
            fit["held_out"]["average_nis_before"] = b.into();
            fit["held_out"]["average_nis_after"] = a.into();
            fit["held_out"]["average_nis_interval"] = serde_json::json!([lo, hi]);
        }
        if let Some(check) = &self.evaluator {
            fit["evaluator"] = serde_json::to_value(check).expect("plain numbers and strings");
        }
        serde_json::json!({ "task": self.task.name(), "factors": self.factors_json(), "fit": fit })
    }
}

fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() { x.into() } else { serde_json::Value::Null }
}

/// A factor block in the scene's format (SCENE.md), every field written.
pub fn factors_block(f: &FactorConfig) -> serde_json::Value {
    let mut v = serde_json::json!({
        "occlusion": { "enabled": f.occlusion.enabled, "delta": f.occlusion.delta, "width": f.occlusion.width },
        "light": { "enabled": f.light.enabled, "delta": f.light.delta, "width": f.light.width },
        "redundancy": { "enabled": f.redundancy.enabled, "delta": f.redundancy.delta, "sigma": f.redundancy.sigma },
        "profile": match f.profile { Profile::Paper => "paper", Profile::Smooth => "smooth" },
        "psi_power": f.psi_power,
    });
    if f.visibility.enabled {
        v["visibility"] = serde_json::json!({ "enabled": true, "delta": f.visibility.delta, "rays": f.visibility.rays });
    }
    v
}

/// The factor block of a `permap calibrate` output (its `factors` member) or of a scene file,
/// checked as a scene checks it: `source_name` names the file in errors.
pub fn parse_factors(text: &str, source_name: &str) -> Result<(Option<Task>, FactorConfig)> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| PermapError::scene(source_name, "(file)", format!("is not JSON: {e}")))?;
    let Some(block) = v.get("factors") else {
        return Err(PermapError::scene(
            source_name,
            "factors",
            "is missing; expected a permap calibrate output or a scene with a factors block",
        ));
    };
    let task = match v.get("task").and_then(|t| t.as_str()) {
        Some(t) => Some(
            t.parse::<Task>()
                .map_err(|_| PermapError::scene(source_name, "task", format!("is {t:?}; expected \"metric\" or \"semantic\"")))?,
        ),
        None => None,
    };
    // The block is checked by the scene reader, in a scene of one target.
    let scene = serde_json::json!({ "dims": 2, "targets": [{ "position": [0.0, 0.0], "radius": 0.25 }], "factors": block });
    let scene = crate::scene::Scene::from_json_str(&scene.to_string(), source_name)?;
    Ok((task, scene.factors))
}
