//! SVG figures for the accuracy benchmark, drawn with `plotters`.
//!
//! Only the SVG backend is used, without the `ttf` feature: text is written
//! as plain SVG `<text>` elements (font family `sans-serif`) and rendered by
//! whatever views the file, so no system fonts or fontconfig are needed.
//! Text widths used for layout are plotters' crude estimates.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Size of a trajectory figure, in pixels (width, height).
const TRAJECTORY_SIZE: (u32, u32) = (800, 720);
/// Size of a line figure, in pixels (width, height).
const LINES_SIZE: (u32, u32) = (800, 500);
/// Fraction of the data span added on each side of an automatic axis range.
const RANGE_MARGIN: f64 = 0.05;
/// Series colours, cycled in order (tab10-like, first is near-black for truth).
const PALETTE: [RGBColor; 8] = [
    RGBColor(30, 30, 30),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];
/// Colour of landmark markers.
const LANDMARK_COLOUR: RGBColor = RGBColor(200, 150, 0);

/// Drawing context of one figure: SVG backend, linear `f64` axes.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// How a trajectory series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesStyle {
    /// A polyline joining the points in order (e.g. truth, odometry, EKF).
    Line,
    /// Unconnected point markers (e.g. individual landmark fixes).
    Points,
}

/// One named trajectory series in the plane.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry, e.g. `"truth"` or `"EKF"`.
    pub name: String,
    /// Positions `(x, y)` in metres, in time order. Non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Line or point markers.
    pub style: SeriesStyle,
}

/// Failure to produce a figure, naming the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed while laying out or drawing the figure.
    #[error("failed to draw plot {}: {message}", path.display())]
    Draw {
        /// File the figure was meant for.
        path: PathBuf,
        /// plotters' error message.
        message: String,
    },
    /// The finished SVG could not be written.
    #[error("failed to write plot {}: {source}", path.display())]
    Write {
        /// File that could not be written.
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// Writes a trajectory figure to `path` as SVG.
///
/// Both axes are in metres ("x (m)", "y (m)") with equal scaling, so paths
/// are not distorted. Each series gets a colour and a legend entry;
/// `landmarks` (ceiling LED positions `(x, y)` in metres) are drawn as
/// triangle markers. Ranges cover all points and landmarks with a 5 % margin.
pub fn trajectory_svg(
    path: &Path,
    title: &str,
    series: &[Series],
    landmarks: &[(f64, f64)],
) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_trajectory(&mut svg, title, series, landmarks).map_err(|message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    })?;
    write_svg(path, &svg)
}

/// Writes a line figure to `path` as SVG: each `(name, points)` series is a
/// polyline with a marker at every point, e.g. error (m) against ceiling
/// height (m). Axis units are whatever `x_label` and `y_label` state; ranges
/// are automatic with a 5 % margin and independent scaling.
pub fn lines_svg(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    let mut svg = String::new();
    render_lines(&mut svg, title, (x_label, y_label), series).map_err(|message| {
        PlotError::Draw {
            path: path.to_path_buf(),
            message,
        }
    })?;
    write_svg(path, &svg)
}

/// Writes the finished SVG text to `path`.
fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    std::fs::write(path, svg).map_err(|source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Renders the trajectory figure into `buf`; errors are plotters' messages.
fn render_trajectory(
    buf: &mut String,
    title: &str,
    series: &[Series],
    landmarks: &[(f64, f64)],
) -> Result<(), String> {
    let root = SVGBackend::with_string(buf, TRAJECTORY_SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(msg)?;
    let area = root.titled(title, ("sans-serif", 24)).map_err(msg)?;
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .chain(landmarks.iter().copied())
        .collect();
    let x = auto_range(all.iter().map(|p| p.0));
    let y = auto_range(all.iter().map(|p| p.1));
    let pixels = chart_builder(&area)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(msg)?
        .plotting_area()
        .dim_in_pixel();
    let (x, y) = equal_scale(x, y, pixels);
    let mut chart = chart_builder(&area)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(msg)?;
    draw_mesh(&mut chart, "x (m)", "y (m)")?;
    for (i, s) in series.iter().enumerate() {
        draw_trajectory_series(&mut chart, s, PALETTE[i % PALETTE.len()])?;
    }
    if !landmarks.is_empty() {
        draw_landmarks(&mut chart, landmarks)?;
    }
    if !series.is_empty() || !landmarks.is_empty() {
        draw_legend(&mut chart, legend_corner(&all, x, y))?;
    }
    root.present().map_err(msg)
}

/// Renders the line figure into `buf`; errors are plotters' messages.
fn render_lines(
    buf: &mut String,
    title: &str,
    (x_label, y_label): (&str, &str),
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), String> {
    let root = SVGBackend::with_string(buf, LINES_SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(msg)?;
    let area = root.titled(title, ("sans-serif", 24)).map_err(msg)?;
    let all: Vec<(f64, f64)> = series.iter().flat_map(|(_, p)| p.iter().copied()).collect();
    let x = auto_range(all.iter().map(|p| p.0));
    let y = auto_range(all.iter().map(|p| p.1));
    let mut chart = chart_builder(&area)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(msg)?;
    draw_mesh(&mut chart, x_label, y_label)?;
    for (i, (name, points)) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let pts: Vec<(f64, f64)> = finite(points).collect();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
            .map_err(msg)?
            .label(name.as_str())
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (20, 0)], colour.stroke_width(2))
                    + Circle::new((10, 0), 3, colour.filled())
            });
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(msg)?;
    }
    if !series.is_empty() {
        draw_legend(&mut chart, legend_corner(&all, x, y))?;
    }
    root.present().map_err(msg)
}

/// Chart layout shared by both figure kinds: fixed margins and label areas
/// (pixels), so the plotting area size is the same for equal-sized figures.
fn chart_builder<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60);
    builder
}

/// Draws grid, tick labels and the axis descriptions.
fn draw_mesh(chart: &mut Chart<'_, '_>, x_label: &str, y_label: &str) -> Result<(), String> {
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(msg)
}

/// Draws one trajectory series as a 2 px polyline or as filled dots
/// (radius 3 px), and registers its legend entry.
fn draw_trajectory_series(
    chart: &mut Chart<'_, '_>,
    series: &Series,
    colour: RGBColor,
) -> Result<(), String> {
    let pts = finite(&series.points);
    let anno = match series.style {
        SeriesStyle::Line => chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(msg)?,
        SeriesStyle::Points => chart
            .draw_series(pts.map(|p| Circle::new(p, 3, colour.filled())))
            .map_err(msg)?,
    };
    anno.label(series.name.as_str());
    match series.style {
        SeriesStyle::Line => anno.legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
        }),
        SeriesStyle::Points => {
            anno.legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()))
        }
    };
    Ok(())
}

/// Draws landmark positions (metres) as hollow triangles with a legend entry.
fn draw_landmarks(chart: &mut Chart<'_, '_>, landmarks: &[(f64, f64)]) -> Result<(), String> {
    let style = LANDMARK_COLOUR.stroke_width(2);
    chart
        .draw_series(finite(landmarks).map(|p| TriangleMarker::new(p, 7, style)))
        .map_err(msg)?
        .label("landmarks")
        .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, style));
    Ok(())
}

/// Picks the plotting-area corner for the legend whose box (the outer 35 %
/// of the x range by 30 % of the y range) holds the fewest of `points`;
/// ties prefer upper right, upper left, lower right, lower left.
fn legend_corner(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let (xw, yh) = (0.35 * (x.1 - x.0), 0.30 * (y.1 - y.0));
    let corners = [
        (
            SeriesLabelPosition::UpperRight,
            x.1 - xw..=x.1,
            y.1 - yh..=y.1,
        ),
        (
            SeriesLabelPosition::UpperLeft,
            x.0..=x.0 + xw,
            y.1 - yh..=y.1,
        ),
        (
            SeriesLabelPosition::LowerRight,
            x.1 - xw..=x.1,
            y.0..=y.0 + yh,
        ),
        (
            SeriesLabelPosition::LowerLeft,
            x.0..=x.0 + xw,
            y.0..=y.0 + yh,
        ),
    ];
    let crowding = |xr: &std::ops::RangeInclusive<f64>, yr: &std::ops::RangeInclusive<f64>| {
        points
            .iter()
            .filter(|p| xr.contains(&p.0) && yr.contains(&p.1))
            .count()
    };
    corners
        .into_iter()
        .min_by_key(|(_, xr, yr)| crowding(xr, yr))
        .map_or(SeriesLabelPosition::UpperRight, |(pos, _, _)| pos)
}

/// Draws the legend box at `position` inside the plotting area.
fn draw_legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(msg)
}

/// Formats any plotters error as a message string.
fn msg<E: std::fmt::Display>(err: E) -> String {
    err.to_string()
}

/// Iterates over the finite points of `points`, skipping NaN and infinities.
fn finite(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
}

/// Axis range `(low, high)` covering the finite `values` with a 5 % margin
/// on each side. Never empty: no values give `(0, 1)`; a zero span is
/// widened by 10 % of the value (or ±1 for zero).
fn auto_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let range = if span <= 1e-12 * lo.abs().max(hi.abs()).max(1.0) {
        let centre = 0.5 * (lo + hi);
        let pad = if centre == 0.0 {
            1.0
        } else {
            0.1 * centre.abs()
        };
        (centre - pad, centre + pad)
    } else {
        (lo - RANGE_MARGIN * span, hi + RANGE_MARGIN * span)
    };
    if range.0.is_finite() && range.1.is_finite() && range.0 < range.1 {
        range
    } else {
        (0.0, 1.0)
    }
}

/// Widens the `x` or `y` range (same units) about its centre so that one
/// unit spans the same number of pixels on both axes of a plotting area of
/// `pixels = (width, height)` pixels.
fn equal_scale(x: (f64, f64), y: (f64, f64), pixels: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(pixels.0.max(1)), f64::from(pixels.1.max(1)));
    let per_pixel = ((x.1 - x.0) / w).max((y.1 - y.0) / h);
    let widen = |r: (f64, f64), px: f64| {
        let (centre, half) = (0.5 * (r.0 + r.1), 0.5 * per_pixel * px);
        (centre - half, centre + half)
    };
    (widen(x, w), widen(y, h))
}

#[cfg(test)]
mod tests;
