//! PNG plots of an experiment, like the paper's figures: the metrics over the steps (one line per
//! method, the NEES with its 95% interval), bar charts of the factors hit, and a picture of
//! environment 0 with each method's path and final estimates.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::error::{PermapError, Result};
use crate::geometry::Rect;
use crate::sim::config::Method;
use crate::sim::plot_style::{FONT_FAMILY, register_fonts};
use crate::sim::records::{ExperimentResults, RunTrace, StepRecord, step_means};
use crate::sim::world::World;
use crate::vocab::Task;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> PermapError {
    PermapError::io(path, std::io::Error::other(format!("drawing the plot failed: {e}")))
}

/// The colour of a method's line.
pub fn method_colour(m: Method) -> RGBColor {
    match m {
        Method::Basic => RGBColor(214, 39, 40),
        Method::Occlusions => RGBColor(31, 119, 180),
        Method::Light => RGBColor(255, 127, 14),
        Method::PreviousPoses => RGBColor(44, 160, 44),
        Method::Visibility => RGBColor(148, 103, 189),
        Method::Complete => RGBColor(20, 20, 20),
        Method::CompleteVisibility => RGBColor(23, 190, 207),
        Method::Calibrated => RGBColor(227, 119, 194),
    }
}

fn class_colour(c: usize) -> RGBColor {
    let col = colorous::CATEGORY10[(c + 4) % 10];
    RGBColor(col.r, col.g, col.b)
}

/// Writes every plot of `results` into `out_dir`.
pub fn write_plots(results: &ExperimentResults, out_dir: &Path) -> Result<()> {
    register_fonts();
    let recs = &results.records;
    let methods = &results.config.methods;
    for task in results.config.task.tasks() {
        match task {
            Task::Metric => {
                let interval = results.summary.task(Task::Metric).and_then(|t| t.nees_interval);
                line_plot(
                    &out_dir.join("metric_nees.png"),
                    "Average NEES (metric)",
                    "NEES",
                    recs,
                    methods,
                    task,
                    |r| r.nees,
                    interval,
                    true,
                )?;
                line_plot(
                    &out_dir.join("metric_rmse.png"),
                    "RMSE (metric)",
                    "RMSE [m]",
                    recs,
                    methods,
                    task,
                    |r| r.rmse,
                    None,
                    false,
                )?;
            }
            Task::Semantic => {
                line_plot(
                    &out_dir.join("semantic_confidence.png"),
                    "True-class confidence (semantic)",
                    "confidence",
                    recs,
                    methods,
                    task,
                    |r| r.confidence,
                    None,
                    false,
                )?;
                line_plot(
                    &out_dir.join("semantic_accuracy.png"),
                    "Accuracy (semantic)",
                    "accuracy",
                    recs,
                    methods,
                    task,
                    |r| r.accuracy,
                    None,
                    false,
                )?;
            }
        }
        hits_plot(&out_dir.join(format!("{}_hits.png", task.name())), results, task)?;
        for trace in results.traces.iter().filter(|t| t.task == task && t.env == 0) {
            let path = out_dir.join(format!("env_{}_{}.png", task.name(), trace.method.name()));
            environment_plot(&path, &results.worlds[0], trace)?;
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn line_plot(
    path: &Path,
    title: &str,
    y_desc: &str,
    records: &[StepRecord],
    methods: &[Method],
    task: Task,
    pick: impl Fn(&StepRecord) -> Option<f64>,
    interval: Option<(f64, f64)>,
    log_y: bool,
) -> Result<()> {
    let means: Vec<_> = step_means(records, |r| if r.task == task { pick(r) } else { None });
    let steps = means.iter().map(|m| m.2).max().unwrap_or(1).max(1) as f64;
    let mut lo = means.iter().map(|m| m.3).fold(f64::INFINITY, f64::min);
    let mut hi = means.iter().map(|m| m.3).fold(f64::NEG_INFINITY, f64::max);
    if let Some((a, b)) = interval {
        lo = lo.min(a);
        hi = hi.max(b);
    }
    if !lo.is_finite() || !hi.is_finite() {
        lo = 0.0;
        hi = 1.0;
    }
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let series = |m: Method| -> Vec<(f64, f64)> { means.iter().filter(|x| x.1 == m).map(|x| (x.2 as f64, x.3)).collect() };
    let font = |s: u32| (FONT_FAMILY, s).into_font();
    let mut builder = ChartBuilder::on(&root);
    builder.caption(title, font(24)).margin(12).x_label_area_size(45).y_label_area_size(70);
    let lines = Lines { path, steps, interval, methods, series: &series };
    if log_y {
        let lo = (lo.max(1e-6) * 0.8).max(1e-6);
        let hi = hi * 1.25;
        let mut chart = builder.build_cartesian_2d(0f64..steps, (lo..hi).log_scale()).map_err(|e| plot_err(path, e))?;
        lines.draw(&mut chart, &format!("{y_desc} (log scale)"), SeriesLabelPosition::UpperLeft)?;
    } else {
        let pad = ((hi - lo) * 0.08).max(1e-3);
        let mut chart = builder.build_cartesian_2d(0f64..steps, (lo - pad)..(hi + pad)).map_err(|e| plot_err(path, e))?;
        lines.draw(&mut chart, y_desc, SeriesLabelPosition::LowerRight)?;
    }
    root.present().map_err(|e| plot_err(path, e))
}

/// What a line plot draws on its chart, whichever its y axis (linear or log).
struct Lines<'a> {
    path: &'a Path,
    steps: f64,
    /// Drawn as two black lines (the NEES interval).
    interval: Option<(f64, f64)>,
    methods: &'a [Method],
    series: &'a dyn Fn(Method) -> Vec<(f64, f64)>,
}

impl Lines<'_> {
    /// The mesh, the interval, one line per method and the legend.
    fn draw<'b, Y>(
        &self,
        chart: &mut ChartContext<'b, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
        y_desc: &str,
        legend: SeriesLabelPosition,
    ) -> Result<()>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (path, font) = (self.path, |s: u32| (FONT_FAMILY, s).into_font());
        chart
            .configure_mesh()
            .x_desc("step")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc(y_desc)
            .label_style(font(15))
            .axis_desc_style(font(17))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        if let Some((a, b)) = self.interval {
            for v in [a, b] {
                chart
                    .draw_series(LineSeries::new(vec![(0.0, v), (self.steps, v)], BLACK.stroke_width(1)))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        for &m in self.methods {
            let c = method_colour(m);
            chart
                .draw_series(LineSeries::new((self.series)(m), c.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?
                .label(m.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(legend)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(font(15))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        Ok(())
    }
}

fn hits_plot(path: &Path, results: &ExperimentResults, task: Task) -> Result<()> {
    let Some(summary) = results.summary.task(task) else { return Ok(()) };
    let names: Vec<&str> = summary.methods.iter().map(|m| m.method.name()).collect();
    let max = summary.methods.iter().map(|m| m.occlusion_hits.max(m.light_hits)).max().unwrap_or(1).max(1) as f64;
    let n = summary.methods.len();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let font = |s: u32| (FONT_FAMILY, s).into_font();
    let label = |x: &f64| -> String {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() { names[i as usize].to_string() } else { String::new() }
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("Perceptual factors hit ({})", task.name()), font(24))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), 0f64..max * 1.15)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&label)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .y_desc("measurements affected")
        .label_style(font(15))
        .axis_desc_style(font(17))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    let occ = RGBColor(90, 90, 90);
    let light = RGBColor(240, 190, 30);
    chart
        .draw_series(
            summary
                .methods
                .iter()
                .enumerate()
                .map(|(i, m)| Rectangle::new([(i as f64 - 0.38, 0.0), (i as f64 - 0.02, m.occlusion_hits as f64)], occ.filled())),
        )
        .map_err(|e| plot_err(path, e))?
        .label("occlusion")
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], occ.filled()));
    chart
        .draw_series(
            summary
                .methods
                .iter()
                .enumerate()
                .map(|(i, m)| Rectangle::new([(i as f64 + 0.02, 0.0), (i as f64 + 0.38, m.light_hits as f64)], light.filled())),
        )
        .map_err(|e| plot_err(path, e))?
        .label("light")
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], light.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(font(15))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

fn disc(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|i| {
            let a = i as f64 / 48.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

/// The 2σ ellipse of a 2×2 covariance around `(cx, cy)`.
fn ellipse(cx: f64, cy: f64, a: f64, b: f64, c: f64) -> Vec<(f64, f64)> {
    // Eigen-decomposition of [[a, b], [b, c]].
    let tr = 0.5 * (a + c);
    let disc = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = (tr + disc, (tr - disc).max(0.0));
    let theta = 0.5 * (2.0 * b).atan2(a - c);
    let (s1, s2) = (2.0 * l1.sqrt(), 2.0 * l2.sqrt());
    (0..=60)
        .map(|i| {
            let t = i as f64 / 60.0 * std::f64::consts::TAU;
            let (x, y) = (s1 * t.cos(), s2 * t.sin());
            (cx + x * theta.cos() - y * theta.sin(), cy + x * theta.sin() + y * theta.cos())
        })
        .collect()
}

/// A picture of `world` (its floor plan too) with one run's path and final estimates.
pub fn environment_plot(path: &Path, world: &World, trace: &RunTrace) -> Result<()> {
    register_fonts();
    let root = BitMapBackend::new(path, (800, 840)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    draw_environment(&root, world, trace).map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

fn draw_environment(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    world: &World,
    trace: &RunTrace,
) -> std::result::Result<(), String> {
    let font = |s: u32| (FONT_FAMILY, s).into_font();
    let (x0, x1) = (world.bounds.min.x, world.bounds.max.x);
    let (y0, y1) = (world.bounds.min.y, world.bounds.max.y);
    let mut chart = ChartBuilder::on(root)
        .caption(format!("{} task, {} — environment {}", trace.task.name(), trace.method.name(), trace.env), font(22))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0 - 0.3..x1 + 0.3, y0 - 0.3..y1 + 0.3)
        .map_err(|e| e.to_string())?;
    chart.configure_mesh().label_style(font(14)).light_line_style(RGBColor(235, 235, 235)).draw().map_err(|e| e.to_string())?;
    macro_rules! e {
        ($x:expr) => {
            $x.map(|_| ()).map_err(|err| err.to_string())
        };
    }
    // A floor plan: walls (dark grey), furniture (brown), and, for a method with the occlusion
    // family, the discs it sees in their place (grey outlines).
    if let Some(plan) = &world.plan {
        let rect = |r: &Rect, c: RGBColor| Rectangle::new([(r.min[0], r.min[1]), (r.max[0], r.max[1])], c.filled());
        if trace.method.factors().occlusion.enabled {
            e!(chart.draw_series(plan.discs.iter().map(|o| {
                let mut ring = disc(o.position.x, o.position.y, o.radius);
                ring.push(ring[0]);
                PathElement::new(ring, RGBColor(170, 170, 170))
            })))?;
        }
        e!(chart.draw_series(plan.walls.iter().map(|r| rect(r, RGBColor(60, 60, 60)))))?;
        e!(chart.draw_series(plan.furniture.iter().map(|r| rect(r, RGBColor(150, 100, 60)))))?;
    }
    // Occluders (black), lights (yellow).
    e!(chart
        .draw_series(world.occluders.iter().map(|o| Polygon::new(disc(o.position.x, o.position.y, o.radius), BLACK.filled()))))?;
    e!(chart.draw_series(world.lights.iter().map(|l| Circle::new((l.x, l.y), 10, RGBColor(250, 200, 0).filled()))))?;
    e!(chart.draw_series(world.lights.iter().map(|l| Circle::new((l.x, l.y), 10, BLACK.stroke_width(1)))))?;
    // Targets (blue), with the class colour as a ring in the semantic task.
    e!(chart.draw_series(
        world.targets.iter().map(|t| Polygon::new(disc(t.position.x, t.position.y, t.radius), RGBColor(40, 90, 220).filled()))
    ))?;
    // The route travelled (red), a dot at every view.
    let pts: Vec<(f64, f64)> = trace.path.iter().map(|p| (p.position.x, p.position.y)).collect();
    let route: Vec<(f64, f64)> = trace.route.iter().map(|p| (p.x, p.y)).collect();
    e!(chart.draw_series(LineSeries::new(route, RGBColor(220, 30, 30).stroke_width(2))))?;
    e!(chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, RGBColor(220, 30, 30).filled()))))?;
    if let Some(&start) = pts.first() {
        e!(chart.draw_series(std::iter::once(Circle::new(start, 7, RGBColor(220, 30, 30).stroke_width(2)))))?;
    }
    if let Some(last) = trace.path.last() {
        let (x, y) = (last.position.x, last.position.y);
        let (dx, dy) = (0.6 * last.yaw.cos(), 0.6 * last.yaw.sin());
        e!(chart.draw_series(std::iter::once(PathElement::new(
            vec![(x, y), (x + dx, y + dy)],
            RGBColor(220, 30, 30).stroke_width(3)
        ))))?;
    }
    match trace.task {
        Task::Metric => {
            for b in &trace.beliefs {
                let c = &b.covariance;
                let (x, y) = (b.position.x, b.position.y);
                e!(chart.draw_series(std::iter::once(PathElement::new(
                    ellipse(x, y, c[(0, 0)], c[(0, 1)], c[(1, 1)]),
                    RGBColor(220, 30, 30).stroke_width(2)
                ))))?;
                e!(chart.draw_series(std::iter::once(Cross::new((x, y), 5, RGBColor(220, 30, 30).stroke_width(2)))))?;
            }
        }
        Task::Semantic => {
            for (b, t) in trace.beliefs.iter().zip(&world.targets) {
                let Some(p) = &b.class_probs else { continue };
                let w = 0.16;
                let base_x = t.position.x + t.radius + 0.08;
                let base_y = t.position.y - 0.35;
                e!(chart.draw_series(p.iter().enumerate().map(|(c, &v)| {
                    let x = base_x + c as f64 * w;
                    Rectangle::new([(x, base_y), (x + w * 0.85, base_y + 0.8 * v)], class_colour(c).filled())
                })))?;
                e!(chart.draw_series(std::iter::once(Rectangle::new(
                    [(base_x - 0.02, base_y), (base_x + p.len() as f64 * w, base_y + 0.8)],
                    BLACK.stroke_width(1),
                ))))?;
                // The true class: a ring of its colour around the target.
                e!(chart.draw_series(std::iter::once(PathElement::new(
                    disc(t.position.x, t.position.y, t.radius + 0.06)
                        .into_iter()
                        .chain(std::iter::once((t.position.x + t.radius + 0.06, t.position.y)))
                        .collect::<Vec<_>>(),
                    class_colour(t.class).stroke_width(3),
                ))))?;
            }
            // A legend of the classes.
            for c in 0..world.classes {
                let x = x0 + 0.2 + c as f64 * 1.4;
                let y = y1 + 0.1;
                e!(chart.draw_series(std::iter::once(Rectangle::new(
                    [(x, y - 0.12), (x + 0.25, y + 0.12)],
                    class_colour(c).filled()
                ))))?;
                e!(chart.draw_series(std::iter::once(Text::new(format!("class {c}"), (x + 0.32, y + 0.12), font(14)))))?;
            }
        }
    }
    Ok(())
}
