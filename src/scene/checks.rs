//! The checks every scene passes, read from a file or built in code: finite numbers, positive
//! sizes, symmetric positive definite covariances, beliefs on the simplex, no coincident centres.

use nalgebra::Matrix3;

use super::*;

/// Collects the context (source name) that every scene error carries.
pub(super) struct Checker<'a> {
    pub(super) source: &'a str,
    pub(super) dims: usize,
}

impl Checker<'_> {
    pub(super) fn err(&self, path: impl Into<String>, message: impl Into<String>) -> PermapError {
        PermapError::scene(self.source, path, message)
    }

    pub(super) fn finite(&self, path: &str, x: f64) -> Result<f64> {
        if x.is_finite() { Ok(x) } else { Err(self.err(path, format!("{x} is not a finite number"))) }
    }

    pub(super) fn non_negative(&self, path: &str, x: f64) -> Result<f64> {
        let x = self.finite(path, x)?;
        if x >= 0.0 { Ok(x) } else { Err(self.err(path, format!("{x} is negative; expected a value >= 0"))) }
    }

    pub(super) fn positive(&self, path: &str, x: f64) -> Result<f64> {
        let x = self.finite(path, x)?;
        if x > 0.0 { Ok(x) } else { Err(self.err(path, format!("{x} must be > 0"))) }
    }

    pub(super) fn vector(&self, path: &str, v: &[f64]) -> Result<Vec3> {
        if v.len() != self.dims {
            return Err(self.err(path, format!("has {} components; a {}D scene expects {}", v.len(), self.dims, self.dims)));
        }
        let mut out = Vec3::zeros();
        for (i, &x) in v.iter().enumerate() {
            out[i] = self.finite(&format!("{path}[{i}]"), x)?;
        }
        Ok(out)
    }
}

impl Scene {
    /// Checks every value of a scene (also one built in code): finite numbers, positive sizes,
    /// symmetric positive definite covariances, class probabilities on the simplex, no target on an
    /// occluder or point light. `source` names the scene in the error.
    pub fn validate(&self, source: &str) -> Result<()> {
        let ck = Checker { source, dims: self.dims };
        if self.dims != 2 && self.dims != 3 {
            return Err(ck.err("dims", format!("is {}; expected 2 or 3", self.dims)));
        }
        let planar = |path: &str, v: &Vec3| -> Result<()> {
            for i in 0..3 {
                ck.finite(&format!("{path}[{i}]"), v[i])?;
            }
            if self.dims == 2 && v[2] != 0.0 {
                return Err(ck.err(path, "a 2D scene has z = 0"));
            }
            Ok(())
        };
        planar("bounds.min", &self.bounds.min)?;
        planar("bounds.max", &self.bounds.max)?;
        for i in 0..self.dims {
            if self.bounds.min[i] >= self.bounds.max[i] {
                return Err(ck.err(
                    format!("bounds.max[{i}]"),
                    format!(
                        "{} is not above bounds.min[{i}] = {}; the box must have a positive size",
                        self.bounds.max[i], self.bounds.min[i]
                    ),
                ));
            }
        }
        if self.targets.is_empty() {
            return Err(ck.err("targets", "is empty; a scene needs at least one target"));
        }
        let mut n_classes: Option<(usize, usize)> = None;
        for (k, t) in self.targets.iter().enumerate() {
            let p = format!("targets[{k}]");
            planar(&format!("{p}.position"), &t.position)?;
            ck.non_negative(&format!("{p}.radius"), t.radius)?;
            check_covariance(&ck, &format!("{p}.covariance"), &t.covariance)?;
            if let Some(probs) = &t.class_probs {
                let path = format!("{p}.class_probs");
                if probs.len() < 2 {
                    return Err(ck.err(&path, format!("has {} classes; expected at least 2", probs.len())));
                }
                for (c, &x) in probs.iter().enumerate() {
                    let x = ck.finite(&format!("{path}[{c}]"), x)?;
                    if x < 0.0 {
                        return Err(ck.err(format!("{path}[{c}]"), format!("{x} is negative; probabilities are >= 0")));
                    }
                }
                let sum: f64 = probs.iter().sum();
                if (sum - 1.0).abs() > 1e-6 {
                    return Err(ck.err(&path, format!("sums to {sum}; expected 1 (within 1e-6)")));
                }
                match n_classes {
                    None => n_classes = Some((k, probs.len())),
                    Some((k0, n)) if n != probs.len() => {
                        return Err(ck.err(
                            &path,
                            format!(
                                "has {} classes but targets[{k0}].class_probs has {n}; all targets share one class set",
                                probs.len()
                            ),
                        ));
                    }
                    _ => {}
                }
            }
            for (j, o) in self.occluders.iter().enumerate() {
                if (o.position - t.position).norm() < COINCIDENT_EPS {
                    return Err(ck.err(
                        format!("occluders[{j}].position"),
                        format!("coincides with {p}.position; the occlusion axis is undefined (move them at least 1e-9 m apart)"),
                    ));
                }
            }
            for (l, light) in self.lights.iter().enumerate() {
                if let Light::Point { position } = light
                    && (position - t.position).norm() < COINCIDENT_EPS
                {
                    return Err(ck.err(
                        format!("lights[{l}].position"),
                        format!(
                            "coincides with {p}.position; the back-lighting axis is undefined (move them at least 1e-9 m apart)"
                        ),
                    ));
                }
            }
        }
        if let Some((k0, n)) = n_classes {
            if let Some(k) = self.targets.iter().position(|t| t.class_probs.is_none()) {
                return Err(ck.err(
                    format!("targets[{k}].class_probs"),
                    format!("is missing while targets[{k0}] has one; give every target a belief or none"),
                ));
            }
            // A detector at or below chance would make a measurement mislead on average.
            let chance = 1.0 / n as f64;
            for (name, v) in
                [("sensor.confidence_near", self.sensor.confidence_near), ("sensor.confidence_far", self.sensor.confidence_far)]
            {
                if v < chance {
                    return Err(ck.err(name, format!("{v} is below chance (1/{n} = {chance:.4}) for {n} classes; the true class must be predicted at least at chance")));
                }
            }
        }
        for (j, o) in self.occluders.iter().enumerate() {
            planar(&format!("occluders[{j}].position"), &o.position)?;
            ck.non_negative(&format!("occluders[{j}].radius"), o.radius)?;
        }
        for (l, light) in self.lights.iter().enumerate() {
            match light {
                Light::Point { position } => planar(&format!("lights[{l}].position"), position)?,
                Light::Directional { direction } => {
                    planar(&format!("lights[{l}].direction"), direction)?;
                    if direction.norm() < COINCIDENT_EPS {
                        return Err(
                            ck.err(format!("lights[{l}].direction"), "is a zero-length direction; expected a non-zero vector")
                        );
                    }
                }
            }
        }
        for (i, pose) in self.previous_poses.iter().enumerate() {
            planar(&format!("previous_poses[{i}].position"), &pose.position)?;
            ck.finite(&format!("previous_poses[{i}].yaw"), pose.yaw)?;
            ck.finite(&format!("previous_poses[{i}].pitch"), pose.pitch)?;
        }
        let f = &self.factors;
        if f.occlusion.enabled && f.occlusion.width.is_none() {
            for (k, t) in self.targets.iter().enumerate() {
                for (j, o) in self.occluders.iter().enumerate() {
                    if t.radius + o.radius <= 0.0 {
                        return Err(ck.err(
                            format!("occluders[{j}].radius"),
                            format!("is 0 and so is targets[{k}].radius: the occlusion width 2·(target radius + occluder radius) would be 0; give a radius or factors.occlusion.width"),
                        ));
                    }
                }
            }
        }
        ck.non_negative("factors.occlusion.delta", f.occlusion.delta)?;
        if let Some(w) = f.occlusion.width {
            ck.positive("factors.occlusion.width", w)?;
        }
        ck.non_negative("factors.light.delta", f.light.delta)?;
        ck.positive("factors.light.width", f.light.width)?;
        ck.non_negative("factors.redundancy.delta", f.redundancy.delta)?;
        ck.positive("factors.redundancy.sigma", f.redundancy.sigma)?;
        ck.non_negative("factors.visibility.delta", f.visibility.delta)?;
        if !(1..=2).contains(&f.psi_power) {
            return Err(ck.err("factors.psi_power", format!("is {}; expected 1 (R·Ψ) or 2 (R·Ψ²)", f.psi_power)));
        }
        if let Some(k) = f.visibility.rays
            && !(1..=MAX_VISIBILITY_RAYS).contains(&k)
        {
            return Err(ck.err("factors.visibility.rays", format!("{k} is outside 1..={MAX_VISIBILITY_RAYS}")));
        }
        match &self.map {
            None if f.visibility.enabled => {
                return Err(ck.err(
                    "factors.visibility.enabled",
                    "is true but the scene has no map; the visibility factor casts rays through a \"map\" (add one, or disable the factor)",
                ));
            }
            Some(m) if m.dims != self.dims => {
                return Err(ck.err("map", format!("is a {}D map in a {}D scene", m.dims, self.dims)));
            }
            _ => {}
        }
        let s = &self.sensor;
        ck.positive("sensor.range", s.range)?;
        let min_range = ck.non_negative("sensor.min_range", s.min_range)?;
        if min_range > s.range {
            let default = if min_range == DEFAULT_MIN_RANGE { " (the default)" } else { "" };
            return Err(ck.err(
                "sensor.min_range",
                format!("{min_range} m{default} is above sensor.range {} m; expected at most the range", s.range),
            ));
        }
        for (name, v) in [("sensor.fov_deg", s.fov_deg), ("sensor.vfov_deg", s.vfov_deg)] {
            let v = ck.positive(name, v)?;
            if v > 360.0 {
                return Err(ck.err(name, format!("{v} is above 360 degrees")));
            }
        }
        ck.positive("sensor.sigma_range", s.sigma_range)?;
        ck.positive("sensor.sigma_bearing", s.sigma_bearing)?;
        for (name, v) in [("sensor.confidence_near", s.confidence_near), ("sensor.confidence_far", s.confidence_far)] {
            let v = ck.finite(name, v)?;
            if !(v > 0.0 && v < 1.0) {
                return Err(ck.err(name, format!("{v} is not a probability strictly between 0 and 1")));
            }
        }
        Ok(())
    }
}

fn check_covariance(ck: &Checker, path: &str, m: &Matrix3<f64>) -> Result<()> {
    let d = ck.dims;
    for i in 0..3 {
        for j in 0..3 {
            ck.finite(&format!("{path}[{i}][{j}]"), m[(i, j)])?;
            if (i >= d || j >= d) && m[(i, j)] != 0.0 {
                return Err(ck.err(path, format!("a {d}D covariance has zeros outside its {d}x{d} block")));
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            let (a, b) = (m[(i, j)], m[(j, i)]);
            if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                return Err(
                    ck.err(format!("{path}[{i}][{j}]"), format!("{a} differs from [{j}][{i}] = {b}; a covariance is symmetric"))
                );
            }
        }
    }
    let block = m.view((0, 0), (d, d)).clone_owned();
    if block.cholesky().is_none() {
        return Err(ck.err(path, "is not positive definite; a covariance needs positive eigenvalues"));
    }
    Ok(())
}
