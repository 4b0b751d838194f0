//! `permap plan`: the next best view from a pose, among given or sampled candidates.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use permap::planner::{self, Plan};
use permap::scene::{Scene, Viewpoint};
use serde_json::json;

use crate::cli::common::{check_task, evaluator, load_candidates, load_scene, parse_pose};
use crate::cli::output;
use permap::{BackendChoice, Task};

/// Arguments of `permap plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {
    /// The scene (JSON; see "Scene files" in the README), with the targets' beliefs.
    #[arg(long)]
    pub scene: PathBuf,
    /// The current pose: x,y,heading in 2D; x,y,z,yaw,pitch in 3D (metres, radians).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Candidates to choose from (CSV); otherwise --samples are drawn around the pose.
    #[arg(long, conflicts_with_all = ["samples", "budget", "seed"])]
    pub candidates: Option<PathBuf>,
    /// How many candidates to draw within --budget of the pose.
    #[arg(long, default_value_t = planner::DEFAULT_SAMPLES)]
    pub samples: usize,
    /// The travel budget: candidates lie within this distance of the pose (metres).
    #[arg(long, default_value_t = planner::DEFAULT_BUDGET)]
    pub budget: f64,
    /// The seed of the candidate sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The planning task.
    #[arg(long, value_enum, default_value_t = Task::Metric)]
    pub task: Task,
    /// Write the chosen view as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write every candidate's utility as CSV (candidate,utility).
    #[arg(long)]
    pub utilities: Option<PathBuf>,
    /// Which evaluator computes the utilities.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// The JSON of a plan (the format `permap plan --out` writes).
pub fn plan_json(plan: &Plan, dims: usize, task: Task) -> serde_json::Value {
    let v = &plan.view;
    let mut best = json!({
        "index": plan.index,
        "position": v.position.iter().take(dims).copied().collect::<Vec<f64>>(),
        "utility": plan.utility,
        "gains": plan.gains,
    });
    if dims == 2 {
        best["heading"] = json!(v.yaw);
    } else {
        best["yaw"] = json!(v.yaw);
        best["pitch"] = json!(v.pitch);
    }
    json!({ "best": best, "candidates": plan.candidates, "task": task.name(), "backend": plan.backend })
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

/// The candidates of a plan request: from the file, or drawn around the pose.
pub fn candidates_for(args: &PlanArgs, scene: &Scene, pose: &Viewpoint) -> Result<Vec<Viewpoint>> {
    match &args.candidates {
        Some(path) => load_candidates(path, scene.dims),
        None => {
            if args.samples == 0 {
                bail!("--samples must be at least 1");
            }
            Ok(planner::sample_candidates_checked(scene, pose, args.budget, args.samples, args.seed)?)
        }
    }
}

/// `permap plan`.
pub fn run(args: &PlanArgs) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let pose = parse_pose(&args.pose, scene.dims)?;
    if !scene.bounds.contains(&pose.position, scene.dims) {
        bail!("--pose {}: outside the scene's bounds", args.pose);
    }
    check_task(args.task, &scene, &args.scene)?;
    if let Some(p) = &args.out {
        output::check_output_file(p, "--out", &["json"])?;
    }
    if let Some(p) = &args.utilities {
        output::check_output_file(p, "--utilities", &[])?;
    }
    let cands = candidates_for(args, &scene, &pose)?;
    let mut ev = evaluator(args.backend)?;
    let (plan, utilities) = if args.utilities.is_some() {
        let (plan, u) = planner::plan_with_utilities(&mut ev, &scene, &cands, args.task)?;
        (plan, Some(u))
    } else {
        (planner::plan(&mut ev, &scene, &cands, args.task)?, None)
    };
    println!("backend: {}", plan.backend);
    println!(
        "best of {} candidates ({} task): #{} at {}, utility {}",
        plan.candidates,
        args.task.name(),
        plan.index,
        describe_view(&plan.view, scene.dims),
        plan.utility
    );
    let gains: Vec<String> = plan.gains.iter().map(|g| format!("{g:.4}")).collect();
    println!("per-target gains: [{}]", gains.join(", "));
    let mut files: Vec<(&Path, Vec<u8>)> = Vec::new();
    if let (Some(path), Some(u)) = (&args.utilities, &utilities) {
        let mut s = String::from("candidate,utility\n");
        for (i, v) in u.iter().enumerate() {
            let _ = writeln!(s, "{i},{}", *v as f64);
        }
        files.push((path, s.into_bytes()));
    }
    if let Some(path) = &args.out {
        let text = serde_json::to_string_pretty(&plan_json(&plan, scene.dims, args.task))? + "\n";
        files.push((path, text.into_bytes()));
    }
    let borrowed: Vec<(&Path, &[u8])> = files.iter().map(|(p, b)| (*p, b.as_slice())).collect();
    output::write_all_atomic(&borrowed)?;
    if let Some(path) = &args.utilities {
        println!("{}: utilities of {} candidates", path.display(), cands.len());
    }
    if let Some(path) = &args.out {
        println!("{}: the chosen view", path.display());
    }
    Ok(())
}
