//! The heatmap PNG: a 2D field over the scene's bounds in viridis, a colour bar with labelled
//! ticks, axes in metres, the scene's map under the field, and the scene drawn on top (targets,
//! occluders, lights, previous poses).

use anyhow::{Result, anyhow};
use permap::scene::{Cell, Light, Scene, Vec3, Viewpoint};
use permap::sim::{FONT_FAMILY, register_fonts};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A 2D field of values on a regular grid of `nx × ny` cells (x fastest) over `[x0,x1] × [y0,y1]`.
pub struct Field {
    pub values: Vec<f64>,
    pub nx: usize,
    pub ny: usize,
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Field {
    /// The value of the cell containing `(x, y)` (clamped to the grid).
    fn sample(&self, x: f64, y: f64) -> f64 {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0) * self.nx as f64;
        let fy = (y - self.y.0) / (self.y.1 - self.y.0) * self.ny as f64;
        let i = (fx.floor().max(0.0) as usize).min(self.nx - 1);
        let j = (fy.floor().max(0.0) as usize).min(self.ny - 1);
        self.values[j * self.nx + i]
    }

    /// The smallest and largest finite values (a unit range around a constant field).
    pub fn range(&self) -> Option<(f64, f64)> {
        let (lo, hi) = self
            .values
            .iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        if !lo.is_finite() {
            return None;
        }
        if hi - lo <= 1e-12 * (1.0 + lo.abs()) {
            let pad = 0.5 * (1.0 + lo.abs()) * 1e-3;
            return Some((lo - pad, hi + pad));
        }
        Some((lo, hi))
    }
}

/// What to draw: the field, its labels, the scene, and optional marked viewpoints.
pub struct Heatmap<'a> {
    pub field: &'a Field,
    pub scene: &'a Scene,
    pub title: String,
    /// The quantity the colours show, e.g. `Ψ` or `ln Ψ` (the colour bar's label).
    pub value_label: String,
    /// The current pose of a planning problem, drawn as a white arrow.
    pub current_pose: Option<Viewpoint>,
    /// The chosen next best view, drawn as a magenta arrow with a ring.
    pub next_best_view: Option<Viewpoint>,
}

const PLOT_LONG_SIDE: f64 = 720.0;
const LEFT: u32 = 70;
const BOTTOM: u32 = 55;
const TOP: u32 = 50;
const MARGIN: u32 = 14;
const BAR_AREA: u32 = 130;

/// Renders the heatmap and returns the PNG bytes.
pub fn render_png(map: &Heatmap) -> Result<Vec<u8>> {
    register_fonts();
    let f = map.field;
    let (dx, dy) = (f.x.1 - f.x.0, f.y.1 - f.y.0);
    let (pw, ph) = if dx >= dy {
        (PLOT_LONG_SIDE, (PLOT_LONG_SIDE * dy / dx).max(160.0))
    } else {
        ((PLOT_LONG_SIDE * dx / dy).max(160.0), PLOT_LONG_SIDE)
    };
    let (pw, ph) = (pw.round() as u32, ph.round() as u32);
    let map_w = LEFT + pw + 2 * MARGIN;
    let width = map_w + BAR_AREA;
    let height = TOP + ph + BOTTOM + MARGIN;
    let mut rgb = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        draw(&root, map, map_w).map_err(|e| anyhow!("drawing the heatmap: {e}"))?;
        root.present().map_err(|e| anyhow!("drawing the heatmap: {e}"))?;
    }
    let img = image::RgbImage::from_raw(width, height, rgb).ok_or_else(|| anyhow!("heatmap buffer size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    Ok(png)
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

fn draw(root: &DrawingArea<BitMapBackend, Shift>, map: &Heatmap, map_w: u32) -> DrawResult {
    root.fill(&WHITE)?;
    let f = map.field;
    let (lo, hi) = f.range().unwrap_or((0.0, 1.0));
    let (left, right) = root.split_horizontally(map_w);
    let font = |size: u32| (FONT_FAMILY, size).into_font();

    // --- The map.
    let mut chart = ChartBuilder::on(&left)
        .margin(MARGIN)
        .margin_top(MARGIN)
        .caption(&map.title, font(20))
        .x_label_area_size(BOTTOM - MARGIN)
        .y_label_area_size(LEFT - MARGIN)
        .build_cartesian_2d(f.x.0..f.x.1, f.y.0..f.y.1)?;
    let area = chart.plotting_area();
    let (xr, yr) = area.get_pixel_range();
    let (w, h) = ((xr.end - xr.start).max(1), (yr.end - yr.start).max(1));
    let pixels = area.strip_coord_spec();
    for py in 0..h {
        let y = f.y.1 - (py as f64 + 0.5) / h as f64 * (f.y.1 - f.y.0);
        for px in 0..w {
            let x = f.x.0 + (px as f64 + 0.5) / w as f64 * (f.x.1 - f.x.0);
            let colour = colour_of(f.sample(x, y), lo, hi);
            pixels.draw_pixel((px, py), &with_occupancy(map.scene, x, y, colour))?;
        }
    }
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .label_style(font(14))
        .axis_desc_style(font(15))
        .draw()?;
    draw_scene(&mut chart, map)?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(font(13))
        .position(legend_corner(map))
        .draw()?;

    // --- The colour bar.
    let mut bar = ChartBuilder::on(&right)
        .margin_top(MARGIN)
        .margin_bottom(BOTTOM)
        .margin_left(6)
        .margin_right(8)
        .caption(map.value_label.as_str(), font(20))
        .y_label_area_size(0)
        .right_y_label_area_size(82)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    let barea = bar.plotting_area();
    let (bxr, byr) = barea.get_pixel_range();
    let (bw, bh) = ((bxr.end - bxr.start).max(1), (byr.end - byr.start).max(1));
    let bpix = barea.strip_coord_spec();
    for py in 0..bh {
        let v = hi - (py as f64 + 0.5) / bh as f64 * (hi - lo);
        let c = colour_of(v, lo, hi);
        for px in 0..bw {
            bpix.draw_pixel((px, py), &c)?;
        }
    }
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(8)
        .y_label_formatter(&|v| format!("  {}", tick_label(*v, hi - lo)))
        .label_style(font(13))
        .draw()?;
    Ok(())
}

/// A 2D scene's map drawn under the field at its own resolution: occupied cells black, unknown
/// ones (and space outside the map) the field's colour half mixed with grey, free ones the field.
fn with_occupancy(scene: &Scene, x: f64, y: f64, colour: RGBColor) -> RGBColor {
    let Some(m) = scene.map.as_ref().filter(|m| m.dims == 2) else {
        return colour;
    };
    let cell = m.cell_of(&Vec3::new(x, y, 0.0)).map(|[i, j, _]| m.cell(i, j, 0)).unwrap_or(Cell::Unknown);
    let grey = |c: u8| ((c as u16 + 128) / 2) as u8;
    match cell {
        Cell::Free => colour,
        Cell::Occupied => BLACK,
        Cell::Unknown => RGBColor(grey(colour.0), grey(colour.1), grey(colour.2)),
    }
}

/// The corner of the map whose neighbourhood holds the fewest scene objects (for the legend).
fn legend_corner(map: &Heatmap) -> SeriesLabelPosition {
    let f = map.field;
    let s = map.scene;
    let mut points: Vec<Vec3> = s.targets.iter().map(|t| t.position).collect();
    points.extend(s.occluders.iter().map(|o| o.position));
    points.extend(s.lights.iter().filter_map(|l| match l {
        Light::Point { position } => Some(*position),
        Light::Directional { .. } => None,
    }));
    points.extend(s.previous_poses.iter().map(|p| p.position));
    points.extend(map.current_pose.iter().chain(map.next_best_view.iter()).map(|v| v.position));
    let (w, h) = (f.x.1 - f.x.0, f.y.1 - f.y.0);
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let crowd = |right: bool, upper: bool| {
        points
            .iter()
            .filter(|p| {
                let u = (p.x - f.x.0) / w;
                let v = (p.y - f.y.0) / h;
                (if right { u > 0.6 } else { u < 0.4 }) && (if upper { v > 0.72 } else { v < 0.28 })
            })
            .count()
    };
    corners.into_iter().min_by_key(|&(_, r, u)| crowd(r, u)).map(|(pos, _, _)| pos).unwrap_or(SeriesLabelPosition::UpperRight)
}

/// The viridis colour of `v` on `[lo, hi]`: +∞ (a Ψ that overflows `f64`) takes the top of the
/// scale, NaN is grey.
fn colour_of(v: f64, lo: f64, hi: f64) -> RGBColor {
    if v.is_nan() {
        return RGBColor(128, 128, 128);
    }
    let t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
    let c = colorous::VIRIDIS.eval_continuous(t);
    RGBColor(c.r, c.g, c.b)
}

/// A tick label with as many digits as the range `span` needs: fixed decimals below 10⁴,
/// scientific notation from 10⁴ on (so that the colour bar's labels fit it).
fn tick_label(v: f64, span: f64) -> String {
    if v.abs() >= SCIENTIFIC_FROM {
        let digits = if span > 0.0 { (v.abs() / span).log10().ceil().clamp(1.0, 5.0) as usize } else { 3 };
        return format!("{v:.digits$e}");
    }
    let decimals = if span <= 0.0 { 3 } else { (1.0 - span.log10().floor()).clamp(0.0, 6.0) as usize };
    format!("{v:.decimals$}")
}

/// Values from this magnitude on are written in scientific notation.
const SCIENTIFIC_FROM: f64 = 1e4;

/// A value as text for people: up to six significant digits, scientific from 10⁴ on or below
/// 10⁻³, and `inf` spelled out as an overflow of `f64`.
pub fn format_value(v: f64) -> String {
    if v.is_infinite() {
        return format!("{}inf (beyond f64's {:.3e})", if v < 0.0 { "-" } else { "" }, f64::MAX);
    }
    if v != 0.0 && (v.abs() >= SCIENTIFIC_FROM || v.abs() < 1e-3) {
        return format!("{v:.5e}");
    }
    let s = format!("{v:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// A closed polygon approximating the circle of `radius` around `c` (in data coordinates).
fn circle_points(c: &Vec3, radius: f64) -> Vec<(f64, f64)> {
    (0..=48)
        .map(|i| {
            let a = i as f64 / 48.0 * std::f64::consts::TAU;
            (c.x + radius * a.cos(), c.y + radius * a.sin())
        })
        .collect()
}

/// The segments of an arrow from `from` along the 2D angle `heading`, `len` long.
fn arrow(from: (f64, f64), heading: f64, len: f64) -> Vec<Vec<(f64, f64)>> {
    let tip = (from.0 + len * heading.cos(), from.1 + len * heading.sin());
    let head = len * 0.38;
    let wing = |da: f64| {
        let a = heading + std::f64::consts::PI + da;
        (tip.0 + head * a.cos(), tip.1 + head * a.sin())
    };
    vec![vec![from, tip], vec![wing(0.45), tip, wing(-0.45)]]
}

fn draw_scene<'a>(
    chart: &mut ChartContext<
        'a,
        BitMapBackend<'a>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    map: &Heatmap,
) -> DrawResult {
    let scene = map.scene;
    let f = map.field;
    let size = (f.x.1 - f.x.0).min(f.y.1 - f.y.0);
    let centre = Vec3::new(0.5 * (f.x.0 + f.x.1), 0.5 * (f.y.0 + f.y.1), 0.0);
    let occluder_fill = RGBColor(70, 70, 70);
    let target_colour = RGBColor(230, 60, 60);
    let light_colour = RGBColor(255, 200, 0);

    if !scene.occluders.is_empty() {
        for (j, o) in scene.occluders.iter().enumerate() {
            let r = o.radius.max(size * 0.004);
            let series =
                chart.draw_series(std::iter::once(Polygon::new(circle_points(&o.position, r), occluder_fill.filled())))?;
            if j == 0 {
                series.label("occluder").legend(move |(x, y)| Circle::new((x + 8, y), 5, occluder_fill.filled()));
            }
            chart.draw_series(std::iter::once(PathElement::new(circle_points(&o.position, r), WHITE.stroke_width(1))))?;
        }
    }
    for (k, t) in scene.targets.iter().enumerate() {
        let r = t.radius.max(size * 0.006);
        let series =
            chart.draw_series(std::iter::once(PathElement::new(circle_points(&t.position, r), target_colour.stroke_width(3))))?;
        if k == 0 {
            series.label("target").legend(move |(x, y)| Circle::new((x + 8, y), 5, target_colour.stroke_width(2)));
        }
        chart.draw_series(std::iter::once(Cross::new((t.position.x, t.position.y), 4, target_colour.stroke_width(2))))?;
        if scene.targets.len() > 1 {
            let style = TextStyle::from((FONT_FAMILY, 13).into_font()).color(&WHITE);
            chart.draw_series(std::iter::once(Text::new(
                format!("t{k}"),
                (t.position.x + r * 1.1, t.position.y + r * 1.1),
                style,
            )))?;
        }
    }
    let mut first_point = true;
    let mut first_dir = true;
    for light in &scene.lights {
        match light {
            Light::Point { position } => {
                let p = (position.x, position.y);
                let series = chart.draw_series(std::iter::once(Circle::new(p, 8, light_colour.filled())))?;
                if first_point {
                    series.label("point light").legend(move |(x, y)| Circle::new((x + 8, y), 5, light_colour.filled()));
                    first_point = false;
                }
                chart.draw_series(std::iter::once(Circle::new(p, 8, BLACK.stroke_width(1))))?;
            }
            Light::Directional { direction } => {
                let d = Vec3::new(direction.x, direction.y, 0.0);
                let heading = if d.norm() > 1e-9 { d.y.atan2(d.x) } else { -std::f64::consts::FRAC_PI_2 };
                let len = 0.16 * size;
                let from = centre - Vec3::new(heading.cos(), heading.sin(), 0.0) * (0.46 * size);
                let mut first = true;
                for seg in arrow((from.x, from.y), heading, len) {
                    let series = chart.draw_series(std::iter::once(PathElement::new(seg, light_colour.stroke_width(4))))?;
                    if first && first_dir {
                        series
                            .label("directional light")
                            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], light_colour.stroke_width(3)));
                        first_dir = false;
                    }
                    first = false;
                }
            }
        }
    }
    for (i, pose) in scene.previous_poses.iter().enumerate() {
        let segs = arrow((pose.position.x, pose.position.y), pose.yaw, 0.05 * size);
        for (s, seg) in segs.into_iter().enumerate() {
            chart.draw_series(std::iter::once(PathElement::new(seg.clone(), BLACK.stroke_width(4))))?;
            let series = chart.draw_series(std::iter::once(PathElement::new(seg, WHITE.stroke_width(2))))?;
            if i == 0 && s == 0 {
                series
                    .label("previous pose")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], WHITE.stroke_width(3)));
            }
        }
    }
    if let Some(pose) = map.current_pose {
        let cyan = RGBColor(0, 220, 255);
        for (s, seg) in arrow((pose.position.x, pose.position.y), pose.yaw, 0.07 * size).into_iter().enumerate() {
            let series = chart.draw_series(std::iter::once(PathElement::new(seg, cyan.stroke_width(3))))?;
            if s == 0 {
                series
                    .label("current pose")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], cyan.stroke_width(3)));
            }
        }
    }
    if let Some(view) = map.next_best_view {
        let magenta = RGBColor(255, 0, 220);
        let p = (view.position.x, view.position.y);
        chart.draw_series(std::iter::once(Circle::new(p, 9, WHITE.stroke_width(3))))?;
        let series = chart.draw_series(std::iter::once(Circle::new(p, 9, magenta.stroke_width(2))))?;
        series.label("next best view").legend(move |(x, y)| Circle::new((x + 8, y), 5, magenta.stroke_width(2)));
        for seg in arrow(p, view.yaw, 0.08 * size) {
            chart.draw_series(std::iter::once(PathElement::new(seg, magenta.stroke_width(3))))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_png_of_the_expected_size() {
        let scene = Scene::from_json_str(
            r#"{"dims": 2, "bounds": {"min": [0, 0], "max": [4, 2]},
                "targets": [{"position": [1, 1], "radius": 0.2}],
                "occluders": [{"position": [2, 1], "radius": 0.3}],
                "lights": [{"position": [3.5, 1.5]}, {"direction": [0, -1]}],
                "previous_poses": [{"position": [0.5, 0.5], "heading": 1.0}]}"#,
            "t.json",
        )
        .unwrap();
        let field = Field { values: (0..8).map(|v| v as f64).collect(), nx: 4, ny: 2, x: (0.0, 4.0), y: (0.0, 2.0) };
        let png = render_png(&Heatmap {
            field: &field,
            scene: &scene,
            title: "test".into(),
            value_label: "Ψ".into(),
            current_pose: Some(Viewpoint::planar(1.0, 0.5, 0.0)),
            next_best_view: Some(Viewpoint::planar(3.0, 0.5, 1.0)),
        })
        .unwrap();
        let img = image::load_from_memory(&png).unwrap();
        assert!(img.width() > img.height());
        // The cell (0,0) holds the smallest value: viridis' dark purple at the bottom-left of the plot.
        let rgb = img.to_rgb8();
        let p = rgb.get_pixel(LEFT + MARGIN + 20, img.height() - BOTTOM - MARGIN - 8);
        let lowest = colorous::VIRIDIS.eval_continuous(0.0);
        let close = |a: u8, b: u8| (a as i32 - b as i32).abs() <= 40;
        assert!(close(p[0], lowest.r) && close(p[1], lowest.g) && close(p[2], lowest.b), "{p:?}");
    }

    #[test]
    fn values_print_with_sensible_precision() {
        assert_eq!(format_value(1.0), "1");
        assert_eq!(format_value(2.5), "2.5");
        assert_eq!(format_value(1.234_567_8), "1.234568");
        assert_eq!(format_value(1.368_450_466_188_536e301), "1.36845e301");
        assert_eq!(format_value(12_345.0), "1.23450e4");
        assert_eq!(format_value(2e-5), "2.00000e-5");
        assert!(format_value(f64::INFINITY).starts_with("inf (beyond f64's 1.798e308)"));
        assert_eq!(tick_label(0.25, 0.5), "0.25");
        assert_eq!(tick_label(3.0e301, 1.3e301), "3.0e301");
        assert_eq!(tick_label(2.0e5, 1.0e3), "2.000e5");
        assert_eq!(colour_of(f64::INFINITY, 0.0, 1.0), colour_of(1.0, 0.0, 1.0), "an overflowed Ψ is at the top");
        assert_eq!(colour_of(f64::NAN, 0.0, 1.0), RGBColor(128, 128, 128));
    }

    #[test]
    fn field_sampling_and_range() {
        let field = Field { values: vec![1.0, 2.0, 3.0, f64::NAN], nx: 2, ny: 2, x: (0.0, 2.0), y: (0.0, 2.0) };
        assert_eq!(field.sample(0.5, 0.5), 1.0);
        assert_eq!(field.sample(1.5, 0.5), 2.0);
        assert_eq!(field.sample(0.5, 1.5), 3.0);
        assert_eq!(field.range(), Some((1.0, 3.0)));
    }
}
