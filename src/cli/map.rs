//! `permap map`: a heatmap PNG of Ψ, ln Ψ or the utility U over a scene's bounds.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use permap::Evaluator;
use permap::scene::{Scene, Viewpoint};
use permap::{Grid, Reduction, TargetSelection};

use crate::cli::common::{check_task, evaluator, load_scene};
use crate::cli::heatmap::{Field, Heatmap, format_value, render_png};
use crate::cli::{npy, output};
use permap::{BackendChoice, Task};

/// Arguments of `permap map`.
#[derive(Args, Debug)]
pub struct MapArgs {
    /// The scene (JSON; see "Scene files" in the README).
    #[arg(long)]
    pub scene: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Show target K (numbered from 0). Default: target 0 with one target, else --reduce mean.
    #[arg(long, conflicts_with = "reduce")]
    pub target: Option<usize>,
    /// Combine the targets: min, max or mean of Ψ.
    #[arg(long, value_enum)]
    pub reduce: Option<Reduction>,
    /// Cells along the longest side of the bounds (default 400 in 2D, 160 in 3D, 160 for --utility).
    #[arg(long)]
    pub resolution: Option<usize>,
    /// Show ln Ψ instead of Ψ.
    #[arg(long)]
    pub log: bool,
    /// 3D: the height (metres) of the horizontal slice to show (default: the middle of the bounds).
    #[arg(long, conflicts_with = "max_projection")]
    pub slice_z: Option<f64>,
    /// 3D: show the maximum over z instead of a slice.
    #[arg(long)]
    pub max_projection: bool,
    /// Also write the raw grid as a NumPy .npy file (f64, C order; shape (ny, nx) in 2D and for
    /// --utility, (nz, ny, nx) for Ψ of a 3D scene).
    #[arg(long)]
    pub values: Option<PathBuf>,
    /// Map the utility U of a candidate placed at each cell instead of Ψ.
    #[arg(long)]
    pub utility: bool,
    /// With --utility: the heading (2D) or yaw (3D, pitch 0) of the candidates, in radians.
    /// Default: the best of --headings evenly spaced headings.
    #[arg(long, requires = "utility")]
    pub heading: Option<f64>,
    /// With --utility and no --heading: how many headings to try at each cell.
    #[arg(long, default_value_t = 16, requires = "utility")]
    pub headings: usize,
    /// With --utility: the planning task.
    #[arg(long, value_enum, default_value_t = Task::Metric, requires = "utility")]
    pub task: Task,
    /// Which evaluator computes the map.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// What the map shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Quantity {
    /// Ψ (or ln Ψ when `log`) for a target selection.
    Psi { selection: TargetSelection, log: bool },
    /// The utility for a task, at one heading or the best of `headings`.
    Utility { task: Task, heading: Option<f64>, headings: usize },
}

/// How a 3D grid becomes a picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum View3d {
    Slice(Option<f64>),
    MaxProjection,
}

/// The most values (cells, or cells × headings for a utility map) one map may compute.
pub const MAX_VALUES: usize = 1 << 28;

/// A checked map request (the same for the command line and the demo).
#[derive(Clone, Debug)]
pub struct MapRequest {
    pub quantity: Quantity,
    pub resolution: usize,
    pub view: View3d,
    pub want_values: bool,
    pub current_pose: Option<Viewpoint>,
    pub next_best_view: Option<Viewpoint>,
}

/// A rendered map, not yet written anywhere.
pub struct RenderedMap {
    pub png: Vec<u8>,
    pub npy: Option<Vec<u8>>,
    pub title: String,
    pub range: (f64, f64),
    /// Cells whose value overflows `f64` (Ψ beyond 1.8e308).
    pub overflowed: usize,
}

impl MapArgs {
    /// Checks the arguments against the scene and turns them into a request.
    pub fn request(&self, scene: &Scene) -> Result<MapRequest> {
        if self.max_projection && scene.dims == 2 {
            bail!("--max-projection: {} is a 2D scene; it applies to 3D scenes only", self.scene.display());
        }
        if self.slice_z.is_some() && scene.dims == 2 {
            bail!("--slice-z: {} is a 2D scene; it applies to 3D scenes only", self.scene.display());
        }
        let quantity = if self.utility {
            if self.target.is_some() || self.reduce.is_some() {
                bail!("--utility sums the gains of every visible target; --target and --reduce do not apply");
            }
            if self.log {
                bail!("--log applies to Ψ, not to --utility");
            }
            if self.max_projection {
                bail!("--utility: a 3D utility map is drawn on a slice (--slice-z), not as a maximum projection");
            }
            check_task(self.task, scene, &self.scene)?;
            if let Some(h) = self.heading.filter(|h| !h.is_finite()) {
                bail!("--heading {h}: not a finite number");
            }
            if self.headings == 0 {
                bail!("--headings must be at least 1");
            }
            Quantity::Utility { task: self.task, heading: self.heading, headings: self.headings }
        } else {
            let selection = match (self.target, self.reduce) {
                (Some(k), _) => TargetSelection::Target(k),
                (None, Some(r)) => TargetSelection::Reduce(r),
                (None, None) if scene.targets.len() == 1 => TargetSelection::Target(0),
                (None, None) => TargetSelection::Reduce(Reduction::Mean),
            };
            Quantity::Psi { selection, log: self.log }
        };
        let default_resolution = if self.utility || scene.dims == 3 { 160 } else { 400 };
        let view = if self.max_projection { View3d::MaxProjection } else { View3d::Slice(self.slice_z) };
        let req = MapRequest {
            quantity,
            resolution: self.resolution.unwrap_or(default_resolution),
            view,
            want_values: self.values.is_some(),
            current_pose: None,
            next_best_view: None,
        };
        req.check(scene, &self.scene)?;
        Ok(req)
    }
}

impl MapRequest {
    /// Checks the request against the scene (`source` names the scene file in errors).
    pub fn check(&self, scene: &Scene, source: &Path) -> Result<()> {
        if let Quantity::Psi { selection: TargetSelection::Target(k), .. } = self.quantity
            && k >= scene.targets.len()
        {
            bail!("--target {k}: {} has {} target(s), numbered from 0", source.display(), scene.targets.len());
        }
        if self.resolution == 0 || self.resolution > 8192 {
            bail!("--resolution {}: expected 1 to 8192 cells along the longest side", self.resolution);
        }
        let grid = Grid::for_scene(scene, self.resolution)?;
        let values = match self.quantity {
            Quantity::Psi { .. } => grid.cell_count(),
            Quantity::Utility { heading: Some(_), .. } => grid.nx * grid.ny,
            Quantity::Utility { headings, .. } => grid.nx * grid.ny * headings,
        };
        if values > MAX_VALUES {
            bail!(
                "--resolution {}: {} x {} x {} cells{} is {values} values, more than the {MAX_VALUES} a map may have",
                self.resolution,
                grid.nx,
                grid.ny,
                grid.nz,
                if matches!(self.quantity, Quantity::Utility { heading: None, .. }) { " times the headings" } else { "" }
            );
        }
        if let View3d::Slice(Some(z)) = self.view {
            let (lo, hi) = (scene.bounds.min.z, scene.bounds.max.z);
            if !(z.is_finite() && z >= lo && z <= hi) {
                bail!("--slice-z {z}: outside the scene's bounds in z, [{lo}, {hi}] m");
            }
        }
        Ok(())
    }
}

/// `permap map`.
pub fn run(args: &MapArgs) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let request = args.request(&scene)?;
    output::check_output_file(&args.out, "--out", &["png"])?;
    if let Some(v) = &args.values {
        output::check_output_file(v, "--values", &["npy"])?;
    }
    let mut ev = evaluator(args.backend)?;
    let name = file_label(&args.scene);
    let map = render(&scene, &name, &request, &mut ev)?;
    let mut files: Vec<(&Path, &[u8])> = vec![(&args.out, &map.png)];
    if let (Some(path), Some(bytes)) = (&args.values, &map.npy) {
        files.push((path, bytes));
    }
    output::write_all_atomic(&files)?;
    println!("{}: {} ({})", args.out.display(), map.title, ev.describe());
    println!("  range {} .. {}", format_value(map.range.0), format_value(map.range.1));
    if map.overflowed > 0 {
        println!(
            "  Ψ exceeds f64 ({}) in {} cells, drawn at the top of the scale; --log shows ln Ψ",
            format_value(f64::MAX),
            map.overflowed
        );
    }
    if let Some(path) = &args.values {
        println!("{}: raw grid (.npy)", path.display());
    }
    Ok(())
}

/// The short name of a scene file, for titles.
pub fn file_label(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}

/// Computes and renders a map in memory.
pub fn render(scene: &Scene, scene_name: &str, req: &MapRequest, ev: &mut Evaluator) -> Result<RenderedMap> {
    let (field, raw, shape, what, label) = match req.quantity {
        Quantity::Psi { selection, log } => psi_field(scene, req, ev, selection, log)?,
        Quantity::Utility { task, heading, headings } => utility_field(scene, req, ev, task, heading, headings)?,
    };
    let title = format!("{what} — {scene_name}");
    let range = field.range().unwrap_or((f64::NAN, f64::NAN));
    let overflowed = raw.iter().filter(|v| v.is_infinite()).count();
    let png = render_png(&Heatmap {
        field: &field,
        scene,
        title: title.clone(),
        value_label: label,
        current_pose: req.current_pose,
        next_best_view: req.next_best_view,
    })?;
    let npy = if req.want_values { Some(npy::encode_f64(&raw, &shape)?) } else { None };
    Ok(RenderedMap { png, npy, title, range, overflowed })
}

type FieldParts = (Field, Vec<f64>, Vec<usize>, String, String);

fn psi_field(scene: &Scene, req: &MapRequest, ev: &mut Evaluator, sel: TargetSelection, log: bool) -> Result<FieldParts> {
    let grid = Grid::for_scene(scene, req.resolution)?;
    let raw: Vec<f64> =
        ev.log_psi_grid(scene, &grid, sel)?.into_iter().map(|v| if log { v as f64 } else { (v as f64).exp() }).collect();
    let symbol = if log { "ln Ψ" } else { "Ψ" };
    let mut what = match sel {
        TargetSelection::Target(k) => format!("{symbol} of target {k}"),
        TargetSelection::Reduce(Reduction::Min) => format!("{symbol}, min over targets"),
        TargetSelection::Reduce(Reduction::Max) => format!("{symbol}, max over targets"),
        TargetSelection::Reduce(Reduction::Mean) => format!("{} over targets", if log { "ln(mean Ψ)" } else { "mean Ψ" }),
    };
    let plane = grid.nx * grid.ny;
    let values = if scene.dims == 2 {
        raw.clone()
    } else {
        match req.view {
            View3d::MaxProjection => {
                what.push_str(", max over z");
                (0..plane).map(|c| (0..grid.nz).map(|l| raw[l * plane + c]).fold(f64::NEG_INFINITY, f64::max)).collect()
            }
            View3d::Slice(z) => {
                let z = z.unwrap_or(0.5 * (scene.bounds.min.z + scene.bounds.max.z));
                let h = grid.spacing().z;
                let layer = (((z - scene.bounds.min.z) / h - 0.5).round().max(0.0) as usize).min(grid.nz - 1);
                let zc = grid.cell_centre(layer * plane).z;
                what.push_str(&format!(", slice z = {zc:.2} m"));
                raw[layer * plane..(layer + 1) * plane].to_vec()
            }
        }
    };
    let field = Field {
        values,
        nx: grid.nx,
        ny: grid.ny,
        x: (scene.bounds.min.x, scene.bounds.max.x),
        y: (scene.bounds.min.y, scene.bounds.max.y),
    };
    let label = match (sel, log) {
        (TargetSelection::Reduce(Reduction::Mean), true) => "ln(mean Ψ)",
        (TargetSelection::Reduce(Reduction::Mean), false) => "mean Ψ",
        (_, true) => "ln Ψ",
        (_, false) => "Ψ",
    }
    .to_string();
    Ok((field, raw, npy::grid_shape(&grid), what, label))
}

fn utility_field(
    scene: &Scene,
    req: &MapRequest,
    ev: &mut Evaluator,
    task: Task,
    heading: Option<f64>,
    headings: usize,
) -> Result<FieldParts> {
    let grid = Grid::for_scene(scene, req.resolution)?;
    let plane = Grid::new(2, scene.bounds, grid.nx, grid.ny, 1)?;
    let z = match req.view {
        View3d::Slice(z) if scene.dims == 3 => z.unwrap_or(0.5 * (scene.bounds.min.z + scene.bounds.max.z)),
        _ => 0.0,
    };
    let angles: Vec<f64> = match heading {
        Some(h) => vec![h],
        None => (0..headings).map(|i| i as f64 / headings as f64 * std::f64::consts::TAU).collect(),
    };
    let cells = plane.cell_count();
    let mut cands = Vec::with_capacity(cells * angles.len());
    for c in 0..cells {
        let mut p = plane.cell_centre(c);
        p.z = z;
        for &a in &angles {
            cands.push(Viewpoint { position: p, yaw: a, pitch: 0.0 });
        }
    }
    let u = ev.utilities(scene, &cands, task)?;
    let values: Vec<f64> = (0..cells)
        .map(|c| u[c * angles.len()..(c + 1) * angles.len()].iter().map(|&v| v as f64).fold(f64::NEG_INFINITY, f64::max))
        .collect();
    let mut what = match heading {
        Some(h) => format!("utility U ({}), heading {h:.2} rad", task.name()),
        None => format!("utility U ({}), best of {headings} headings", task.name()),
    };
    if scene.dims == 3 {
        what.push_str(&format!(", z = {z:.2} m"));
    }
    let field = Field {
        values: values.clone(),
        nx: plane.nx,
        ny: plane.ny,
        x: (scene.bounds.min.x, scene.bounds.max.x),
        y: (scene.bounds.min.y, scene.bounds.max.y),
    };
    Ok((field, values, vec![plane.ny, plane.nx], what, "U [nats]".to_string()))
}
