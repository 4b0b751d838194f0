//! `permap plan`: the next best view from a pose, among given or sampled candidates.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use permap::planner::{self, Plan, PlanBatch, PlanOptions};
use permap::scene::Viewpoint;
use permap::scene::geodesic::{ReachField, ReachInput};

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
    /// The travel budget (metres): candidates lie within this distance of the pose, and with a
    /// map at most this far along a collision-free path through its free cells.
    #[arg(long, default_value_t = planner::DEFAULT_BUDGET)]
    pub budget: f64,

    /// With a map: the free space every sampled candidate, and the path to it, keeps around it
    /// (metres).
    #[arg(long, default_value_t = 0.0, value_parser = non_negative_metres)]
    pub clearance: f64,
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
    #[command(flatten)]
    pub horizon: crate::cli::plan_horizon::HorizonArgs,
    /// Where the views below the tree's root come from (--horizon above 1): geodesic (the
    /// geodesic field of every node's pose) or straight (the views a straight collision-free
    /// move reaches: no field per node, several times faster; views around a corner only at the root).
    #[arg(long, value_enum, default_value_t = permap::planner::tree::DeeperViews::Geodesic)]
    pub deeper_views: permap::planner::tree::DeeperViews,
}

/// The JSON of a plan (the format `permap plan --out` writes).
pub fn plan_json(plan: &Plan, dims: usize, task: Task) -> serde_json::Value {
    plan.to_json(dims, task)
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
    // The reach of the pose (with a map: its errors name the option to blame); given candidates
    // get the path to the chosen one when the pose can reach it at all.
    let field = match args.candidates {
        Some(_) => ReachField::compute(&scene, &pose.position, args.clearance, f64::INFINITY),
        None => planner::reach::plan_field(&scene, &pose, args.budget, args.clearance),
    };
    let field = field.map_err(|e| {
        let (option, value) = match e.input {
            ReachInput::Pose => ("--pose", args.pose.clone()),
            ReachInput::Budget => ("--budget", args.budget.to_string()),
            ReachInput::Clearance => ("--clearance", args.clearance.to_string()),
        };
        anyhow::anyhow!("{option} {value}: {e}")
    })?;
    let horizon = args.horizon.options(args.seed)?;
    if horizon.horizon > 1 {
        return run_horizon(args, &scene, &pose, &horizon);
    }
    let mut ev = evaluator(args.backend)?;
    let mut staged = Vec::new();
    let mut utilities = match &args.utilities {
        Some(path) => {
            let mut file = output::Staged::create(path)?;
            file.write(b"candidate,utility\n")?;
            Some(file)
        }
        None => None,
    };
    let plan = match &args.candidates {
        Some(path) => {
            let cands = load_candidates(path, scene.dims)?;
            let plan = match utilities.as_mut() {
                Some(file) => {
                    let (plan, u) = planner::plan_with_utilities(&mut ev, &scene, &cands, args.task)?;
                    file.write(utility_rows(0, &u).as_bytes())?;
                    plan
                }
                None => planner::plan(&mut ev, &scene, &cands, args.task)?,
            };
            plan.with_path_from(&field)
        }
        None => {
            if args.samples == 0 {
                bail!("--samples must be at least 1");
            }
            // Sampled in batches, so that any --samples runs in constant memory; the utilities are
            // written row by row as they come.
            let options = PlanOptions { samples: args.samples, budget: args.budget, seed: args.seed, clearance: args.clearance };
            let progress = Progress::new(args.samples);
            let want_utilities = utilities.is_some();
            let mut observe = |batch: &PlanBatch<'_>| -> permap::Result<()> {
                if let (Some(file), Some(u)) = (utilities.as_mut(), batch.utilities) {
                    file.write(utility_rows(batch.first, u).as_bytes())?;
                }
                progress.update(batch.drawn);
                Ok(())
            };
            let plan = planner::plan_reachable(
                &mut ev,
                &scene,
                &pose,
                &options,
                args.task,
                &field,
                Some((&mut observe, want_utilities)),
            );
            progress.finish();
            plan?
        }
    };
    println!("backend: {}", plan.backend);
    println!(
        "best of {} candidates ({} task): #{} at {}, utility {}",
        plan.candidates,
        args.task.name(),
        plan.index,
        crate::cli::common::describe_view(&plan.view, scene.dims),
        plan.utility
    );
    let gains: Vec<String> = plan.gains.iter().map(|g| format!("{g:.4}")).collect();
    println!("per-target gains: [{}]", gains.join(", "));
    match plan.path_length() {
        Some(length) => println!("path from the pose: {length:.3} m ({} points)", plan.path.as_ref().map_or(0, Vec::len)),
        None => println!("path from the pose: none (the map's free space does not connect the pose to the view)"),
    }
    if let Some(file) = utilities {
        staged.push(file);
    }
    if let Some(path) = &args.out {
        let text = serde_json::to_string_pretty(&plan_json(&plan, scene.dims, args.task))? + "\n";
        let mut file = output::Staged::create(path)?;
        file.write(text.as_bytes())?;
        staged.push(file);
    }
    output::commit_all(staged)?;
    if let Some(path) = &args.utilities {
        println!("{}: utilities of {} candidates", path.display(), plan.candidates);
    }
    if let Some(path) = &args.out {
        println!("{}: the chosen view", path.display());
    }
    Ok(())
}

/// `permap plan --horizon H` with `H > 1`: the horizon planner among sampled views.
fn run_horizon(
    args: &PlanArgs,
    scene: &permap::Scene,
    pose: &Viewpoint,
    horizon: &permap::planner::HorizonOptions,
) -> Result<()> {
    if args.candidates.is_some() {
        bail!(
            "--horizon {}: the horizon planner draws the views around every pose of a sequence; give --samples, not --candidates",
            horizon.horizon
        );
    }
    if args.utilities.is_some() {
        bail!("--utilities: written by a horizon-1 plan only (--horizon {})", horizon.horizon);
    }
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let mut ev = evaluator(args.backend)?;
    let options = PlanOptions { samples: args.samples, budget: args.budget, seed: args.seed, clearance: args.clearance };
    let plan = crate::cli::plan_horizon::run(&mut ev, scene, pose, &options, horizon, args.deeper_views, args.task)?;
    if let Some(path) = &args.out {
        let mut json = plan.to_json(scene.dims, args.task);
        json["search"]["deeper_views"] = args.deeper_views.name().into();
        let text = serde_json::to_string_pretty(&json)? + "\n";
        let mut file = output::Staged::create(path)?;
        file.write(text.as_bytes())?;
        output::commit_all(vec![file])?;
        println!("{}: the planned sequence", path.display());
    }
    Ok(())
}

/// CSV rows `candidate,utility` for utilities `u` of candidates `first..`.
fn utility_rows(first: usize, u: &[f32]) -> String {
    let mut s = String::with_capacity(u.len() * 16);
    for (i, v) in u.iter().enumerate() {
        let _ = writeln!(s, "{},{}", first + i, *v as f64);
    }
    s
}

/// A progress bar for long sampled plans, on a terminal only, shown once a plan has run for a
/// few seconds.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(total: usize) -> Progress {
        use std::io::IsTerminal;
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("plan [{bar:40}] {pos}/{len} candidates, {elapsed} (eta {eta})")
                    .expect("a valid template")
                    .progress_chars("=> "),
            );
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
            bar
        });
        Progress { bar }
    }

    fn update(&self, drawn: usize) {
        if let Some(bar) = &self.bar {
            if bar.is_hidden() && bar.elapsed() > std::time::Duration::from_secs(3) {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            }
            bar.set_position(drawn as u64);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn non_negative_metres(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("{s:?} is not a finite distance >= 0 (metres)")),
    }
}
