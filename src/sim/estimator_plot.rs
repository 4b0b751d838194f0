//! The figure that compares estimators: the average NEES over the steps of two runs of the same
//! experiment with different metric estimators, one line per method (solid: the first run,
//! dashed: the second), with the 95% interval.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{PermapError, Result};
use crate::sim::config::Method;
use crate::sim::plot_style::{FONT_FAMILY, register_fonts};
use crate::sim::plots::method_colour;
use crate::sim::records::{ExperimentResults, step_means};
use crate::vocab::Task;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> PermapError {
    PermapError::io(path, std::io::Error::other(format!("drawing the plot failed: {e}")))
}

/// Writes the NEES of `solid` and `dashed` (each labelled by its estimator's name) for `methods`
/// into the PNG `path`, on a log scale.
pub fn estimators_nees_plot(
    path: &Path,
    solid: &ExperimentResults,
    dashed: &ExperimentResults,
    methods: &[Method],
) -> Result<()> {
    register_fonts();
    let name = |r: &ExperimentResults| r.config.estimator.name();
    let series = |r: &ExperimentResults, m: Method| -> Vec<(f64, f64)> {
        step_means(&r.records, |x| if x.task == Task::Metric && x.method == m { x.nees } else { None })
            .into_iter()
            .map(|(_, _, s, v)| (s as f64, v))
            .collect()
    };
    let interval = solid.summary.task(Task::Metric).and_then(|t| t.nees_interval);
    let all: Vec<f64> =
        methods.iter().flat_map(|&m| series(solid, m).into_iter().chain(series(dashed, m))).map(|p| p.1).collect();
    let lo = all.iter().copied().chain(interval.map(|i| i.0)).fold(f64::INFINITY, f64::min).max(1e-3) * 0.8;
    let hi = all.iter().copied().chain(interval.map(|i| i.1)).fold(f64::NEG_INFINITY, f64::max).max(lo * 2.0) * 1.25;
    let steps = solid.config.steps as f64;
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let font = |s: u32| (FONT_FAMILY, s).into_font();
    let caption = format!("Average NEES (metric): {} solid, {} dashed", name(solid), name(dashed));
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, font(24))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..steps, (lo..hi).log_scale())
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("step")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc("NEES (log scale)")
        .label_style(font(15))
        .axis_desc_style(font(17))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    if let Some((a, b)) = interval {
        for v in [a, b] {
            chart
                .draw_series(LineSeries::new(vec![(0.0, v), (steps, v)], BLACK.stroke_width(1)))
                .map_err(|e| plot_err(path, e))?;
        }
    }
    for &m in methods {
        let c = method_colour(m);
        chart
            .draw_series(LineSeries::new(series(solid, m), c.stroke_width(2)))
            .map_err(|e| plot_err(path, e))?
            .label(format!("{} ({})", m.name(), name(solid)))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(DashedLineSeries::new(series(dashed, m), 6, 4, c.stroke_width(2)))
            .map_err(|e| plot_err(path, e))?
            .label(format!("{} ({})", m.name(), name(dashed)))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(font(13))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}
