//! `permap demo`: the README's main job. Heatmaps of every example scene, a utility map with the
//! chosen next best view, and the paper's experiment with its plots.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use crate::cli::common::evaluator;
use permap::Evaluator;
use permap::planner;
use permap::scene::{Scene, Viewpoint};
use permap::sim::{ExperimentConfig, TaskSelection};
use permap::{Reduction, TargetSelection};

use crate::cli::map::{MapRequest, Quantity, View3d, render};
use crate::cli::{experiment, output, plan};
use permap::{BackendChoice, Task};

/// The example scenes, embedded so that the demo runs from any folder.
pub const EXAMPLES: [(&str, &str); 3] = [
    ("teaser", include_str!("../../examples/scenes/teaser.json")),
    ("multi", include_str!("../../examples/scenes/multi.json")),
    ("room3d", include_str!("../../examples/scenes/room3d.json")),
];

/// Arguments of `permap demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// The folder to write into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Which evaluator computes the maps.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

struct Written {
    path: PathBuf,
    what: String,
}

struct Demo<'a> {
    out: &'a Path,
    ev: Evaluator,
    written: Vec<Written>,
}

impl Demo<'_> {
    fn map(&mut self, scene: &Scene, label: &str, file: &str, req: MapRequest) -> Result<()> {
        let map = render(scene, label, &req, &mut self.ev)?;
        let path = self.out.join(file);
        output::write_atomic(&path, &map.png)?;
        self.written.push(Written { path, what: map.title });
        Ok(())
    }
}

fn psi(selection: TargetSelection, log: bool, resolution: usize, view: View3d) -> MapRequest {
    MapRequest {
        quantity: Quantity::Psi { selection, log },
        resolution,
        view,
        want_values: false,
        current_pose: None,
        next_best_view: None,
    }
}

/// `permap demo`.
pub fn run(args: &DemoArgs) -> Result<()> {
    output::check_output_dir(&args.out)?;
    let start = std::time::Instant::now();
    let scenes: Vec<(&str, Scene)> = EXAMPLES
        .iter()
        .map(|(name, text)| Ok((*name, Scene::from_json_str(text, &format!("examples/scenes/{name}.json"))?)))
        .collect::<Result<_>>()?;
    let ev = evaluator(args.backend)?;
    println!("backend: {}{}", ev.describe(), if ev.uses_gpu() { "" } else { " (no GPU adapter used)" });
    let mut demo = Demo { out: &args.out, ev, written: Vec::new() };
    let (res2, res3, res_u) = (400, 120, 160);

    // Ψ and ln Ψ of every example; 3D as a slice through the targets' height and a max projection.
    for (name, scene) in &scenes {
        let sel = if scene.targets.len() == 1 { TargetSelection::Target(0) } else { TargetSelection::Reduce(Reduction::Mean) };
        let label = format!("{name}.json");
        if scene.dims == 2 {
            demo.map(scene, &label, &format!("{name}_psi.png"), psi(sel, false, res2, View3d::Slice(None)))?;
            demo.map(scene, &label, &format!("{name}_log_psi.png"), psi(sel, true, res2, View3d::Slice(None)))?;
        } else {
            let z = scene.targets.iter().map(|t| t.position.z).sum::<f64>() / scene.targets.len() as f64;
            for (log, stem) in [(false, "psi"), (true, "log_psi")] {
                demo.map(scene, &label, &format!("{name}_{stem}_slice.png"), psi(sel, log, res3, View3d::Slice(Some(z))))?;
                demo.map(scene, &label, &format!("{name}_{stem}_max.png"), psi(sel, log, res3, View3d::MaxProjection))?;
            }
        }
    }

    // The next best view from the teaser's last pose, on its utility map; then the same for the
    // semantic task in the multi-target scene.
    for (name, task, pose) in
        [("teaser", Task::Metric, Viewpoint::planar(3.8, 3.7, 0.8)), ("multi", Task::Semantic, Viewpoint::planar(5.0, 5.0, 2.3))]
    {
        let scene = &scenes.iter().find(|(n, _)| *n == name).context("example scene")?.1;
        let cands = planner::sample_candidates_checked(scene, &pose, planner::DEFAULT_BUDGET, planner::DEFAULT_SAMPLES, 0)?;
        let best = planner::plan(&mut demo.ev, scene, &cands, task)?;
        let json = serde_json::to_string_pretty(&plan::plan_json(&best, scene.dims, task))? + "\n";
        let json_path = args.out.join(format!("{name}_plan_{}.json", task.name()));
        output::write_text(&json_path, &json)?;
        demo.written.push(Written {
            path: json_path,
            what: format!(
                "next best view ({} task) of {} candidates: {}",
                task.name(),
                best.candidates,
                crate::cli::common::describe_view(&best.view, scene.dims)
            ),
        });
        let file =
            if task == Task::Metric { format!("{name}_utility.png") } else { format!("{name}_utility_{}.png", task.name()) };
        let req = MapRequest {
            quantity: Quantity::Utility { task, heading: None, headings: 16 },
            resolution: res_u,
            view: View3d::Slice(None),
            want_values: false,
            current_pose: Some(pose),
            next_best_view: Some(best.view),
        };
        demo.map(scene, &format!("{name}.json"), &file, req)?;
    }

    // The office floor plan (a ROS map_server map): ln Ψ with the visibility factor over the map,
    // and the metric utility map with the next best view. Its files are copied into the output so
    // that the scene there reads its map as a user's scene would.
    let office = office_example(&args.out)?;
    demo.written.push(Written {
        path: args.out.join("office"),
        what: "the office example's scene and its ROS map (map_server YAML + PGM)".into(),
    });
    let sel = TargetSelection::Reduce(Reduction::Mean);
    demo.map(&office, "office.json", "office_log_psi.png", psi(sel, true, res2, View3d::Slice(None)))?;
    let pose = free_pose_near_centre(&office).context("the office map has no free cell")?;
    let options = planner::PlanOptions { samples: 2_000, budget: 3.0, seed: 0, clearance: 0.2 };
    let best = planner::plan_from_pose(&mut demo.ev, &office, &pose, &options, Task::Metric)?;
    let req = MapRequest {
        quantity: Quantity::Utility { task: Task::Metric, heading: None, headings: 16 },
        resolution: res_u,
        view: View3d::Slice(None),
        want_values: false,
        current_pose: Some(pose),
        next_best_view: Some(best.view),
    };
    demo.map(&office, "office.json", "office_utility.png", req)?;

    // The office extruded into a 3D building (an OctoMap .bt file): ln Ψ with the visibility
    // factor, as a slice at the ground floor's targets' height and a max projection.
    let office3d = office3d_example(&args.out)?;
    demo.written.push(Written { path: args.out.join("office3d"), what: "the 3D office's scene and its OctoMap".into() });
    for (file, view) in
        [("office3d_log_psi_slice.png", View3d::Slice(Some(1.1))), ("office3d_log_psi_max.png", View3d::MaxProjection)]
    {
        demo.map(&office3d, "office3d.json", file, psi(sel, true, res3, view))?;
    }

    // The paper's experiment at its full size (50 environments × 50 steps, both tasks, all five
    // methods): smaller runs leave the methods' order to chance.
    let exp_dir = args.out.join("experiment");
    let config = ExperimentConfig { task: TaskSelection::All, envs: 50, steps: 50, seed: 0, ..ExperimentConfig::default() };
    let summary = experiment::run_config(&config, &exp_dir, true)?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&exp_dir)
        .with_context(|| format!("{}: cannot list", exp_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    for path in files {
        demo.written.push(Written { path, what: format!("experiment, {} environments × {} steps", config.envs, config.steps) });
    }

    println!("{}", experiment::summary_table(&summary).trim_end());
    println!("demo: {} files in {:.1} s:", demo.written.len(), start.elapsed().as_secs_f64());
    for w in &demo.written {
        println!("  wrote {}  ({})", w.path.display(), w.what);
    }
    Ok(())
}

/// The office example's scene, map YAML and image, embedded like the other examples.
const OFFICE: [(&str, &[u8]); 3] = [
    ("scenes/office.json", include_bytes!("../../examples/scenes/office.json")),
    ("maps/office.yaml", include_bytes!("../../examples/maps/office.yaml")),
    ("maps/office.pgm", include_bytes!("../../examples/maps/office.pgm")),
];

/// Writes the office example under `out/office/` (its scene names its map by a relative path)
/// and reads its scene from there.
fn office_example(out: &Path) -> Result<Scene> {
    let dir = out.join("office");
    for (file, bytes) in OFFICE {
        output::write_atomic(&dir.join(file), bytes)?;
    }
    Ok(Scene::load(dir.join("scenes/office.json"))?)
}

/// The 3D office example's scene and OctoMap (`cargo run --example office3d` writes the map).
const OFFICE3D: [(&str, &[u8]); 2] = [
    ("scenes/office3d.json", include_bytes!("../../examples/scenes/office3d.json")),
    ("maps/office3d.bt", include_bytes!("../../examples/maps/office3d.bt")),
];

/// Writes the 3D office example under `out/office3d/` and reads its scene from there.
fn office3d_example(out: &Path) -> Result<Scene> {
    let dir = out.join("office3d");
    for (file, bytes) in OFFICE3D {
        output::write_atomic(&dir.join(file), bytes)?;
    }
    Ok(Scene::load(dir.join("scenes/office3d.json"))?)
}

/// The free cell (with 0.3 m of free space around it) nearest the centre of a scene's map.
fn free_pose_near_centre(scene: &Scene) -> Option<Viewpoint> {
    let map = scene.map.as_ref()?;
    let centre = (scene.bounds.min + scene.bounds.max) * 0.5;
    let (nx, ny) = (map.size[0], map.size[1]);
    (0..nx * ny)
        .map(|i| map.cell_center(i % nx, i / nx, 0))
        .filter(|p| map.is_free_within(p, 0.3))
        .min_by(|a, b| (a - centre).norm().total_cmp(&(b - centre).norm()))
        .map(|p| Viewpoint::planar(p.x, p.y, 0.0))
}
