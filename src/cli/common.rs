//! Helpers shared by the subcommands: the evaluator `--backend` names, the task check, input loading,
//! a viewpoint as text.

use std::path::Path;

use anyhow::{Context, Result, bail};
use permap::scene::{Scene, Viewpoint};
use permap::{BackendChoice, Evaluator, Task};

/// Opens the evaluator `--backend` names.
pub fn evaluator(choice: BackendChoice) -> Result<Evaluator> {
    Evaluator::new(choice).with_context(|| format!("--backend {choice}"))
}

/// Checks that the scene (named `source`) carries what `task` needs.
pub fn check_task(task: Task, scene: &Scene, source: &Path) -> Result<()> {
    scene.check_task(task).with_context(|| source.display().to_string())
}

/// Loads and validates a scene file (the error names the file and the JSON path).
pub fn load_scene(path: &Path) -> Result<Scene> {
    Ok(Scene::load(path)?)
}

/// Loads a candidate CSV for a scene of `dims` dimensions.
pub fn load_candidates(path: &Path, dims: usize) -> Result<Vec<Viewpoint>> {
    let cands = permap::scene::candidates::load(path, dims)?;
    if cands.is_empty() {
        bail!("{}: has no candidate rows", path.display());
    }
    Ok(cands)
}

/// Parses `--pose`: `x,y,heading` in 2D, `x,y,z,yaw,pitch` in 3D.
pub fn parse_pose(text: &str, dims: usize) -> Result<Viewpoint> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let expected = if dims == 2 { "x,y,heading" } else { "x,y,z,yaw,pitch" };
    if parts.len() != dims + if dims == 2 { 1 } else { 2 } {
        bail!("--pose {text:?}: a {dims}D scene expects {expected} ({} numbers)", if dims == 2 { 3 } else { 5 });
    }
    let mut v = Vec::with_capacity(parts.len());
    for (p, name) in parts.iter().zip(expected.split(',')) {
        let x: f64 = p.parse().map_err(|_| anyhow::anyhow!("--pose {text:?}: {name} = {p:?} is not a number"))?;
        if !x.is_finite() {
            bail!("--pose {text:?}: {name} = {p:?} is not a finite number");
        }
        v.push(x);
    }
    Ok(if dims == 2 {
        Viewpoint::planar(v[0], v[1], v[2])
    } else {
        Viewpoint { position: permap::scene::Vec3::new(v[0], v[1], v[2]), yaw: v[3], pitch: v[4] }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_in_2d_and_3d_and_reject_bad_text() {
        assert_eq!(parse_pose("1, 2, 0.5", 2).unwrap(), Viewpoint::planar(1.0, 2.0, 0.5));
        let p = parse_pose("1,2,3,0.1,0.2", 3).unwrap();
        assert_eq!((p.position.z, p.yaw, p.pitch), (3.0, 0.1, 0.2));
        assert!(parse_pose("1,2", 2).is_err());
        assert!(parse_pose("1,2,x", 2).is_err());
        assert!(parse_pose("1,2,inf", 2).is_err());
        assert!(parse_pose("1,2,3", 3).is_err());
    }
}

/// A viewpoint as short text: `(x, y) heading h` or `(x, y, z) yaw a pitch b`.
pub fn describe_view(v: &Viewpoint, dims: usize) -> String {
    let p = v.position;
    if dims == 2 {
        format!("({:.3}, {:.3}) heading {:.3} rad", p.x, p.y, v.yaw)
    } else {
        format!("({:.3}, {:.3}, {:.3}) yaw {:.3} pitch {:.3} rad", p.x, p.y, p.z, v.yaw, v.pitch)
    }
}
