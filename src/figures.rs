//! Paper figures: flown trajectories in 3-D, cost curves and box plots.
//!
//! Every figure is written twice, as `<dir>/<stem>.svg` and `<dir>/<stem>.png`.
//! Non-finite values are skipped; empty or degenerate data yield a (sparse)
//! figure rather than an error.

use std::ops::Range;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::coord::cartesian::Cartesian3d;
use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Width of every figure in pixels (PNG) or user units (SVG).
const WIDTH: u32 = 1600;
/// Font family used throughout.
const FONT: &str = "sans-serif";
/// Font size of the axis descriptions and legend in the 2-D figures.
const LABEL_PX: u32 = 30;
/// Font size of the tick labels in the 2-D figures.
const TICK_PX: u32 = 24;
/// Color of the flown path in the trajectory panels.
const PATH_COLOR: RGBColor = RGBColor(31, 119, 180);
/// Color of the sensor markers in the trajectory panels.
const SENSOR_COLOR: RGBColor = RGBColor(214, 39, 40);
/// Per-method colors of the cost curves and box plots (matplotlib's "tab10" without red).
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

/// One panel of the trajectory figure: one method's flown path in one realization.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryPanel {
    /// Method name, used as the panel title.
    pub method: String,
    /// measurement positions in order, [x, y, z] metres
    pub path: Vec<[f64; 3]>,
    /// true sensor positions
    pub truth: Vec<[f64; 3]>,
    /// final estimated sensor positions
    pub estimate: Vec<[f64; 3]>,
}

/// One method's cost curve: tr(F^-1) per step (index = step), median and quartiles over realizations.
#[derive(Debug, Clone, Default)]
pub struct CostSeries {
    /// Method name, used in the legend.
    pub method: String,
    /// Median over realizations, one value per step.
    pub median: Vec<f64>,
    /// First quartile over realizations, one value per step.
    pub q1: Vec<f64>,
    /// Third quartile over realizations, one value per step.
    pub q3: Vec<f64>,
}

/// Writes the trajectory figure: a grid of 3-D panels, one per entry of `panels`.
///
/// Each panel shows the path (line with markers), its projections on the floor
/// (z = z-min), the back wall (y = y-max) and the side wall (x = x-min), true
/// sensors (filled red circles) and estimated sensors (open red circles).
/// `region` holds the scenario's x, y, z plotting ranges (`[min, max]` each);
/// every axis is widened to also contain all plotted points.
pub fn trajectories(
    dir: &Path,
    stem: &str,
    panels: &[TrajectoryPanel],
    region: [[f64; 2]; 3],
) -> Result<()> {
    write_figure(dir, stem, &TrajectoryFigure { panels, region })
}

/// Writes the cost-curve figure: median tr(F⁻¹) per step on a log axis, one
/// line per method with a shaded band between the quartiles, and a legend.
///
/// Non-positive values cannot be shown on the log axis and are skipped.
pub fn cost_curves(dir: &Path, stem: &str, series: &[CostSeries]) -> Result<()> {
    write_figure(dir, stem, &CostFigure { series })
}

/// Writes a box-plot figure of one quantity, one box per method side by side.
///
/// Boxes span the quartiles with a line at the median; whiskers reach the most
/// extreme values within 1.5 IQR of the box, values beyond are drawn as open
/// circles. The y axis is labelled `"<title> [<unit>]"` (just the title when
/// `unit` is empty) and is logarithmic if `log_y` is set and every finite value
/// is positive.
pub fn boxplots(
    dir: &Path,
    stem: &str,
    title: &str,
    unit: &str,
    per_method: &[(String, Vec<f64>)],
    log_y: bool,
) -> Result<()> {
    write_figure(
        dir,
        stem,
        &BoxFigure {
            title,
            unit,
            per_method,
            log_y,
        },
    )
}

// ---------------------------------------------------------------------------
// Output plumbing
// ---------------------------------------------------------------------------

/// A figure that can be drawn on any plotters backend.
trait Figure {
    /// Size of the figure in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the figure on a white `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Writes `fig` as `<dir>/<stem>.svg` and `<dir>/<stem>.png`.
fn write_figure<F: Figure>(dir: &Path, stem: &str, fig: &F) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating figure directory {}", dir.display()))?;
    let size = fig.size();
    let svg = dir.join(format!("{stem}.svg"));
    render(SVGBackend::new(&svg, size).into_drawing_area(), fig)
        .with_context(|| format!("writing {}", svg.display()))?;
    let png = dir.join(format!("{stem}.png"));
    render(BitMapBackend::new(&png, size).into_drawing_area(), fig)
        .with_context(|| format!("writing {}", png.display()))?;
    Ok(())
}

/// Fills `root` white, draws `fig` on it and flushes it to its file.
fn render<DB: DrawingBackend, F: Figure>(root: DrawingArea<DB, Shift>, fig: &F) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    fig.draw(&root)?;
    root.present()?;
    Ok(())
}

/// Writes `text` in the middle of `area` (used when there is nothing to plot).
fn draw_note<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let style = TextStyle::from((FONT, 28).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw_text(text, &style, (w as i32 / 2, h as i32 / 2))?;
    Ok(())
}

// ---------------------------------------------------------------------------
// Ranges and statistics
// ---------------------------------------------------------------------------

/// Smallest interval containing all finite `values`, or `None` if there are none.
fn extent(values: impl IntoIterator<Item = f64>) -> Option<[f64; 2]> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some([v, v]),
            Some([lo, hi]) => Some([lo.min(v), hi.max(v)]),
        })
}

/// Largest magnitude of an axis bound, so that spans and logarithms stay finite.
const MAX_BOUND: f64 = 1e300;

/// Linear axis range: `extent` widened by `margin` of its span on each side,
/// padded if degenerate, `0..1` if absent.
fn linear_range(extent: Option<[f64; 2]>, margin: f64) -> Range<f64> {
    let Some([lo, hi]) = extent else {
        return 0.0..1.0;
    };
    let [lo, hi] = [lo, hi].map(|v| v.clamp(-MAX_BOUND, MAX_BOUND));
    let span = hi - lo;
    let (lo, hi) = if span > 1e-9 * lo.abs().max(hi.abs()) {
        (lo - margin * span, hi + margin * span)
    } else {
        let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        (lo - pad, hi + pad)
    };
    lo.max(-MAX_BOUND)..hi.min(MAX_BOUND)
}

/// Log axis range for positive `extent`: widened by `margin` of its span in
/// decades, at least 0.6 decades (a factor 4) wide, `0.1..10` if absent.
fn log_range(extent: Option<[f64; 2]>, margin: f64) -> Range<f64> {
    let Some([lo, hi]) = extent else {
        return 0.1..10.0;
    };
    let max_exp = MAX_BOUND.log10();
    let r = linear_range(Some([lo.log10(), hi.log10()]), margin);
    let (a, b) = if r.end - r.start < 0.6 {
        let mid = 0.5 * (r.start + r.end);
        (mid - 0.3, mid + 0.3)
    } else {
        (r.start, r.end)
    };
    10f64.powf(a.clamp(-max_exp, max_exp))..10f64.powf(b.clamp(-max_exp, max_exp))
}

/// Splits a sequence into maximal runs of `Some` values.
fn runs<T>(items: impl IntoIterator<Item = Option<T>>) -> Vec<Vec<T>> {
    let mut out = Vec::new();
    let mut current = Vec::new();
    for item in items {
        match item {
            Some(v) => current.push(v),
            None if !current.is_empty() => out.push(std::mem::take(&mut current)),
            None => {}
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Box-plot summary of one sample.
#[derive(Debug, Clone, PartialEq)]
struct BoxStats {
    q1: f64,
    median: f64,
    q3: f64,
    /// Most extreme values within 1.5 IQR of the box.
    whiskers: [f64; 2],
    /// Values beyond the whiskers.
    outliers: Vec<f64>,
}

impl BoxStats {
    /// Summarises the finite values of `values`; `None` if there are none.
    fn new(values: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let (q1, median, q3) = (quantile(&v, 0.25), quantile(&v, 0.5), quantile(&v, 0.75));
        let iqr = q3 - q1;
        let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
        let inside = || {
            v.iter()
                .copied()
                .filter(|x| (lo_fence..=hi_fence).contains(x))
        };
        let whiskers = [inside().fold(q1, f64::min), inside().fold(q3, f64::max)];
        let outliers = v
            .iter()
            .copied()
            .filter(|x| !(lo_fence..=hi_fence).contains(x))
            .collect();
        Some(Self {
            q1,
            median,
            q3,
            whiskers,
            outliers,
        })
    }
}

/// Quantile `p` of non-empty sorted `v`, linearly interpolated.
fn quantile(v: &[f64], p: f64) -> f64 {
    let pos = p * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    match v.get(i + 1) {
        Some(next) => v[i] + frac * (next - v[i]),
        None => v[i],
    }
}

/// Log axis over `range` with readable ticks: decades when it spans several,
/// else the 1-2-5 (or 1…9) multiples of each decade.
fn log_axis(range: Range<f64>) -> WithKeyPoints<LogCoord<f64>> {
    let multiples = |ms: &[f64]| -> Vec<f64> {
        let (lo, hi) = (
            range.start.log10().floor() as i32,
            range.end.log10().ceil() as i32,
        );
        (lo..=hi)
            .flat_map(|e| ms.iter().map(move |m| m * 10f64.powi(e)))
            .filter(|v| range.contains(v))
            .collect()
    };
    let all: Vec<f64> = (1..10).map(f64::from).collect();
    let decades = multiples(&[1.0]);
    let bold = if decades.len() >= 3 {
        // At most about eight labels.
        let step = decades.len().div_ceil(8);
        decades.into_iter().step_by(step).collect()
    } else {
        let one_two_five = multiples(&[1.0, 2.0, 5.0]);
        if one_two_five.len() >= 3 {
            one_two_five
        } else {
            multiples(&all)
        }
    };
    range
        .clone()
        .log_scale()
        .with_key_points(bold)
        .with_light_points(multiples(&all))
}

/// Tick label for a log axis: plain numbers for moderate magnitudes, else `1e-3` style.
fn log_tick(v: &f64) -> String {
    let a = v.abs();
    if (1e-2..1e4).contains(&a) {
        format!("{}", (v * 1000.0).round() / 1000.0)
    } else {
        format!("{v:.0e}")
    }
}

// ---------------------------------------------------------------------------
// Trajectories
// ---------------------------------------------------------------------------

/// The trajectory figure.
struct TrajectoryFigure<'a> {
    panels: &'a [TrajectoryPanel],
    region: [[f64; 2]; 3],
}

impl TrajectoryFigure<'_> {
    /// Number of panels per row.
    fn columns(&self) -> usize {
        match self.panels.len() {
            0 => 1,
            n @ 1..=3 => n,
            4 => 2,
            _ => 3,
        }
    }

    /// Number of panel rows.
    fn rows(&self) -> usize {
        self.panels.len().div_ceil(self.columns()).max(1)
    }

    /// Plotting ranges shared by all panels: region ∪ every plotted point, with a margin.
    fn ranges(&self) -> [Range<f64>; 3] {
        std::array::from_fn(|axis| {
            let points = self
                .panels
                .iter()
                .flat_map(|p| p.path.iter().chain(&p.truth).chain(&p.estimate));
            let values = self.region[axis]
                .iter()
                .copied()
                .chain(points.map(|p| p[axis]));
            linear_range(extent(values), 0.03)
        })
    }
}

impl Figure for TrajectoryFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let panel_w = WIDTH / self.columns() as u32;
        let panel_h = panel_w.min(760);
        (WIDTH, LEGEND_STRIP_PX + panel_h * self.rows() as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        if self.panels.is_empty() {
            return draw_note(root, "no trajectories");
        }
        let (legend, grid) = root.split_vertically(LEGEND_STRIP_PX);
        draw_trajectory_legend(&legend)?;
        let ranges = self.ranges();
        let areas = grid.split_evenly((self.rows(), self.columns()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            draw_trajectory_panel(area, panel, &ranges)?;
        }
        Ok(())
    }
}

/// Height of the legend strip above the trajectory panels.
const LEGEND_STRIP_PX: u32 = 60;
/// Font size of the trajectory legend and panel titles.
const TRAJ_TITLE_PX: u32 = 28;
/// Font size of the tick labels and axis names in the trajectory panels.
const TRAJ_LABEL_PX: u32 = 18;

/// Light line style of the path projections.
fn projection_style() -> ShapeStyle {
    PATH_COLOR.mix(0.35).stroke_width(2)
}

/// Draws one legend entry's symbol centred at `(x, y)`.
type LegendSymbol<DB> = fn(&DrawingArea<DB, Shift>, (i32, i32)) -> Result<()>;

/// Draws the legend of the trajectory figure, centred in `area`.
fn draw_trajectory_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    const SYMBOL_PX: i32 = 40;
    const GAP_PX: i32 = 50;
    let entries: [(&str, LegendSymbol<DB>); 4] = [
        ("flown path", |a, (x, y)| {
            let line = PathElement::new([(x - 18, y), (x + 18, y)], PATH_COLOR.stroke_width(2));
            a.draw(&line)?;
            a.draw(&Circle::new((x, y), 3, PATH_COLOR.filled()))?;
            Ok(())
        }),
        ("projections", |a, (x, y)| {
            a.draw(&PathElement::new(
                [(x - 18, y), (x + 18, y)],
                projection_style(),
            ))?;
            Ok(())
        }),
        ("true sensor", |a, p| {
            a.draw(&Circle::new(p, 6, SENSOR_COLOR.filled()))?;
            Ok(())
        }),
        ("estimated sensor", |a, p| {
            a.draw(&Circle::new(p, 9, SENSOR_COLOR.stroke_width(2)))?;
            Ok(())
        }),
    ];
    let font =
        TextStyle::from((FONT, TRAJ_TITLE_PX).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let widths = entries
        .iter()
        .map(|(text, _)| Ok(area.estimate_text_size(text, &font)?.0 as i32))
        .collect::<Result<Vec<i32>>>()?;
    let total: i32 = widths.iter().map(|w| SYMBOL_PX + 10 + w).sum::<i32>()
        + GAP_PX * (entries.len() as i32 - 1);
    let (w, h) = area.dim_in_pixel();
    let (mut x, y) = ((w as i32 - total) / 2, h as i32 / 2);
    for ((text, symbol), width) in entries.iter().zip(widths) {
        symbol(area, (x + SYMBOL_PX / 2, y))?;
        area.draw_text(text, &font, (x + SYMBOL_PX + 10, y))?;
        x += SYMBOL_PX + 10 + width + GAP_PX;
    }
    Ok(())
}

/// Maps an `[x, y, z]` point to plotters' 3-D coordinates `(y, z, x)`: plotters'
/// second axis is the vertical one, and this cyclic order keeps the view right-handed.
fn to_chart(p: [f64; 3]) -> (f64, f64, f64) {
    (p[1], p[2], p[0])
}

/// Runs of consecutive finite points of `points`, in chart coordinates.
fn finite_runs(points: impl IntoIterator<Item = [f64; 3]>) -> Vec<Vec<(f64, f64, f64)>> {
    runs(
        points
            .into_iter()
            .map(|p| p.iter().all(|v| v.is_finite()).then(|| to_chart(p))),
    )
}

/// The finite points of `points`, in chart coordinates.
fn finite_points(points: &[[f64; 3]]) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
    finite_runs(points.iter().copied()).into_iter().flatten()
}

/// Tick label of a linear axis, without trailing zeros or rounding noise.
fn tick(v: &f64) -> String {
    format!("{}", (v * 1e6).round() / 1e6)
}

/// A 3-D chart with linear axes.
type Chart3d<'a, DB> =
    ChartContext<'a, DB, Cartesian3d<RangedCoordf64, RangedCoordf64, RangedCoordf64>>;

/// Writes "x [m]", "y [m]" and "z [m]" next to the middle of the ticked edges
/// (x along y-min, y along x-max, both on the floor) and atop the vertical
/// axis at (x-max, y-max).
fn draw_axis_names<DB: DrawingBackend>(
    chart: &mut Chart3d<DB>,
    [xr, yr, zr]: [&Range<f64>; 3],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mid = |r: &Range<f64>| 0.5 * (r.start + r.end);
    let font = TextStyle::from((FONT, TRAJ_LABEL_PX).into_font());
    let names = [
        (
            "x [m]",
            [mid(xr), yr.start, zr.start],
            (-45, 35),
            HPos::Right,
        ),
        ("y [m]", [xr.end, mid(yr), zr.start], (45, 35), HPos::Left),
        ("z [m]", [xr.end, yr.end, zr.end], (0, -25), HPos::Center),
    ];
    for (name, at, offset, hpos) in names {
        let style = font.pos(Pos::new(hpos, VPos::Center));
        let label = EmptyElement::at(to_chart(at)) + Text::new(name, offset, style);
        chart.plotting_area().draw(&label)?;
    }
    Ok(())
}

/// Draws one method's 3-D panel on `area`.
fn draw_trajectory_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &TrajectoryPanel,
    [xr, yr, zr]: &[Range<f64>; 3],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.method, (FONT, TRAJ_TITLE_PX))
        .margin(10)
        .build_cartesian_3d(yr.clone(), zr.clone(), xr.clone())?;
    // Looking from the +x, -y side: the walls at x-min and y-max are at the back.
    chart.with_projection(|mut pb| {
        pb.yaw = -0.6;
        pb.pitch = 0.45;
        pb.scale = 0.68;
        pb.into_matrix()
    });
    // The x and y tick labels at the front corner (x-max, y-min) would overlap:
    // leave out the y label there. Chart axes are (y, z, x), see `to_chart`.
    let y_tick = |v: &f64| {
        let near_corner = v - yr.start < 0.1 * (yr.end - yr.start);
        if near_corner {
            String::new()
        } else {
            tick(v)
        }
    };
    chart
        .configure_axes()
        .label_style((FONT, TRAJ_LABEL_PX))
        .max_light_lines(1)
        .x_labels(5)
        .y_labels(5)
        .z_labels(5)
        .x_formatter(&y_tick)
        .y_formatter(&tick)
        .z_formatter(&tick)
        .draw()?;
    draw_axis_names(&mut chart, [xr, yr, zr])?;

    // Projections of the path on the floor, the back wall and the side wall.
    for (axis, plane) in [(2, zr.start), (1, yr.end), (0, xr.start)] {
        let projected = panel.path.iter().map(|&p| {
            let mut q = p;
            q[axis] = plane;
            q
        });
        let lines = finite_runs(projected).into_iter();
        chart.draw_series(lines.map(|run| PathElement::new(run, projection_style())))?;
    }

    // The path itself, then the sensors on top.
    let path = finite_runs(panel.path.iter().copied()).into_iter();
    chart.draw_series(path.map(|run| PathElement::new(run, PATH_COLOR.stroke_width(2))))?;
    let markers = finite_points(&panel.path);
    chart.draw_series(markers.map(|p| Circle::new(p, 3, PATH_COLOR.filled())))?;
    let truth = finite_points(&panel.truth);
    chart.draw_series(truth.map(|p| Circle::new(p, 6, SENSOR_COLOR.filled())))?;
    let estimate = finite_points(&panel.estimate);
    chart.draw_series(estimate.map(|p| Circle::new(p, 9, SENSOR_COLOR.stroke_width(2))))?;
    Ok(())
}

// ---------------------------------------------------------------------------
// Cost curves
// ---------------------------------------------------------------------------

/// The cost-curve figure.
struct CostFigure<'a> {
    series: &'a [CostSeries],
}

/// Length of the line samples in the cost-curve legend.
const LEGEND_LINE_PX: i32 = 40;

/// `(step, value)` for every positive finite value of `values`, `None` elsewhere.
fn positive_steps(values: &[f64]) -> impl Iterator<Item = Option<(f64, f64)>> + '_ {
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| (v.is_finite() && v > 0.0).then_some((i as f64, v)))
}

/// Closed outline of the band between `lower` and `upper` over the steps where both are plottable.
fn band_polygons(lower: &[f64], upper: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let pairs = lower.iter().zip(upper).enumerate().map(|(i, (&lo, &hi))| {
        let ok = [lo, hi].iter().all(|v| v.is_finite() && *v > 0.0);
        ok.then_some((i as f64, lo, hi))
    });
    runs(pairs)
        .into_iter()
        .map(|run| {
            let top = run.iter().map(|&(x, _, hi)| (x, hi));
            let bottom = run.iter().rev().map(|&(x, lo, _)| (x, lo));
            top.chain(bottom).collect()
        })
        .collect()
}

impl CostFigure<'_> {
    /// All plottable `(step, value)` points of medians and quartiles.
    fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.series
            .iter()
            .flat_map(|s| [&s.median, &s.q1, &s.q3])
            .flat_map(|v| positive_steps(v).flatten())
    }

    /// Legend corner covering the fewest data points, given the plot ranges
    /// and the plotting area's size in pixels.
    fn legend_corner(
        &self,
        xr: &Range<f64>,
        yr: &Range<f64>,
        (area_w, area_h): (u32, u32),
    ) -> SeriesLabelPosition {
        let longest = self.series.iter().map(|s| s.method.chars().count()).max();
        let rows = self.series.len() as f64;
        // Estimated legend size as a fraction of the plotting area.
        let label_px = f64::from(LABEL_PX);
        let legend_w = longest.unwrap_or(0) as f64 * 0.6 * label_px + 100.0;
        let legend_h = rows * 1.3 * label_px + 40.0;
        let (w, h) = (legend_w / f64::from(area_w), legend_h / f64::from(area_h));
        let (ly0, ly1) = (yr.start.log10(), yr.end.log10());
        let normalized: Vec<(f64, f64)> = self
            .points()
            .map(|(x, y)| {
                let u = (x - xr.start) / (xr.end - xr.start);
                (u, (y.log10() - ly0) / (ly1 - ly0))
            })
            .collect();
        let count = |u: Range<f64>, v: Range<f64>| {
            let inside = |&&(a, b): &&(f64, f64)| u.contains(&a) && v.contains(&b);
            normalized.iter().filter(inside).count()
        };
        let (left, right, low, high) = (0.0..w, 1.0 - w..1.0, 0.0..h, 1.0 - h..1.0);
        [
            (
                SeriesLabelPosition::UpperRight,
                count(right.clone(), high.clone()),
            ),
            (SeriesLabelPosition::UpperLeft, count(left.clone(), high)),
            (SeriesLabelPosition::LowerLeft, count(left, low.clone())),
            (SeriesLabelPosition::LowerRight, count(right, low)),
        ]
        .into_iter()
        .min_by_key(|&(_, n)| n)
        .map_or(SeriesLabelPosition::UpperRight, |(pos, _)| pos)
    }
}

impl Figure for CostFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 900)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let steps = self
            .series
            .iter()
            .flat_map(|s| [s.median.len(), s.q1.len(), s.q3.len()])
            .max()
            .unwrap_or(0);
        let xr = linear_range(Some([0.0, steps.saturating_sub(1) as f64]), 0.01);
        let yr = log_range(extent(self.points().map(|(_, y)| y)), 0.03);
        let mut chart = ChartBuilder::on(root)
            .margin(20)
            .margin_right(40)
            .x_label_area_size(80)
            .y_label_area_size(130)
            .build_cartesian_2d(xr.clone(), log_axis(yr.clone()))?;
        let corner = self.legend_corner(&xr, &yr, chart.plotting_area().dim_in_pixel());
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("tr(F⁻¹) at the estimate")
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .x_label_formatter(&tick)
            .y_label_formatter(&log_tick)
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.12))
            .draw()?;

        for (s, &color) in self.series.iter().zip(PALETTE.iter().cycle()) {
            chart.draw_series(
                band_polygons(&s.q1, &s.q3)
                    .into_iter()
                    .map(|poly| Polygon::new(poly, color.mix(0.18).filled())),
            )?;
        }
        for (s, &color) in self.series.iter().zip(PALETTE.iter().cycle()) {
            let line = color.stroke_width(3);
            let median_runs = runs(positive_steps(&s.median));
            // Isolated points would be invisible as lines; mark them.
            let isolated: Vec<(f64, f64)> = median_runs
                .iter()
                .filter_map(|run| match run.as_slice() {
                    [point] => Some(*point),
                    _ => None,
                })
                .collect();
            chart.draw_series(
                isolated
                    .into_iter()
                    .map(|p| Circle::new(p, 5, color.filled())),
            )?;
            chart
                .draw_series(
                    median_runs
                        .into_iter()
                        .map(|run| PathElement::new(run, line)),
                )?
                .label(&s.method)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + LEGEND_LINE_PX, y)], line));
        }
        if !self.series.is_empty() {
            chart
                .configure_series_labels()
                .position(corner)
                .margin(15)
                .legend_area_size(LEGEND_LINE_PX + 15)
                .label_font((FONT, LABEL_PX))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Box plots
// ---------------------------------------------------------------------------

/// The box-plot figure.
struct BoxFigure<'a> {
    title: &'a str,
    unit: &'a str,
    per_method: &'a [(String, Vec<f64>)],
    log_y: bool,
}

impl BoxFigure<'_> {
    /// Whether the y axis is logarithmic: requested, and every finite value positive.
    fn use_log(&self) -> bool {
        let mut finite = self
            .per_method
            .iter()
            .flat_map(|(_, v)| v)
            .filter(|v| v.is_finite())
            .peekable();
        self.log_y && finite.peek().is_some() && finite.all(|&v| v > 0.0)
    }

    /// Font size of the method names: smaller when many or long names share the width.
    fn name_px(&self) -> u32 {
        let names = self.per_method.iter().map(|(m, _)| m.chars().count());
        let longest = names.max().unwrap_or(0).max(1) as f64;
        let slot_px = f64::from(WIDTH - 200) / self.per_method.len().max(1) as f64;
        ((slot_px / (0.6 * longest)) as u32).clamp(12, LABEL_PX)
    }

    /// Axis description of the y axis.
    fn y_desc(&self) -> String {
        if self.unit.is_empty() {
            self.title.to_string()
        } else {
            format!("{} [{}]", self.title, self.unit)
        }
    }

    /// Draws the chart with the given y coordinate (linear or log) and tick labels.
    fn draw_with<DB, Y>(
        &self,
        root: &DrawingArea<DB, Shift>,
        y: Y,
        y_tick: &dyn Fn(&f64) -> String,
    ) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let n = self.per_method.len() as i32;
        let centres: Vec<i32> = (0..n).map(|i| i * SLOT).collect();
        let xr = (-SLOT / 2..n.max(1) * SLOT - SLOT / 2).with_key_points(centres);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, LABEL_PX * 4 / 3))
            .margin(20)
            .margin_right(40)
            .x_label_area_size(70)
            .y_label_area_size(130)
            .build_cartesian_2d(xr, y)?;
        let name = |x: &i32| {
            let index = usize::try_from(x / SLOT).ok().filter(|_| x % SLOT == 0);
            let method = index.and_then(|i| self.per_method.get(i));
            method.map_or_else(String::new, |(m, _)| m.clone())
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(self.y_desc())
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .x_label_style((FONT, self.name_px()))
            .x_label_formatter(&name)
            .y_label_formatter(&y_tick)
            .max_light_lines(4)
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.12))
            .draw()?;

        let colors = PALETTE.iter().cycle();
        for (i, ((_, values), &color)) in self.per_method.iter().zip(colors).enumerate() {
            if let Some(stats) = BoxStats::new(values) {
                let (x, edge) = (i as i32 * SLOT, color.stroke_width(3));
                let corners = box_corners(x, &stats);
                chart.draw_series([
                    Rectangle::new(corners, color.mix(0.25).filled()),
                    Rectangle::new(corners, edge),
                ])?;
                chart.draw_series(box_lines(x, &stats).map(|l| PathElement::new(l, edge)))?;
                let outliers = stats.outliers.iter().map(|&v| (x, v));
                chart.draw_series(outliers.map(|p| Circle::new(p, 7, color.stroke_width(2))))?;
            }
        }
        Ok(())
    }
}

/// Horizontal distance between neighbouring boxes, in x-axis units.
const SLOT: i32 = 100;
/// Half width of a box, in x-axis units.
const HALF_BOX: i32 = 30;
/// Half width of a whisker cap, in x-axis units.
const HALF_CAP: i32 = 12;

/// Corners of the box of a method centred at `x`.
fn box_corners(x: i32, s: &BoxStats) -> [(i32, f64); 2] {
    [(x - HALF_BOX, s.q1), (x + HALF_BOX, s.q3)]
}

/// Median line, whiskers and whisker caps of a method centred at `x`.
fn box_lines(x: i32, s: &BoxStats) -> [Vec<(i32, f64)>; 5] {
    let [lo, hi] = s.whiskers;
    [
        vec![(x - HALF_BOX, s.median), (x + HALF_BOX, s.median)],
        vec![(x, s.q1), (x, lo)],
        vec![(x, s.q3), (x, hi)],
        vec![(x - HALF_CAP, lo), (x + HALF_CAP, lo)],
        vec![(x - HALF_CAP, hi), (x + HALF_CAP, hi)],
    ]
}

impl Figure for BoxFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 900)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let values = self.per_method.iter().flat_map(|(_, v)| v.iter().copied());
        if self.use_log() {
            let yr = log_range(extent(values), 0.05);
            self.draw_with(root, log_axis(yr), &log_tick)
        } else {
            self.draw_with(root, linear_range(extent(values), 0.05), &tick)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch directory unique to this process and test.
    fn scratch(test: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("fimrh-figures-{}-{test}", std::process::id()))
    }

    /// Asserts that `<dir>/<stem>.svg` and `.png` exist and are non-empty.
    fn assert_written(dir: &Path, stem: &str) {
        for ext in ["svg", "png"] {
            let path = dir.join(format!("{stem}.{ext}"));
            let len = std::fs::metadata(&path).map_or(0, |m| m.len());
            assert!(len > 0, "{} missing or empty", path.display());
        }
    }

    /// A spiral climbing from 20 m to 80 m above a 200 m square.
    fn spiral(turn: f64) -> Vec<[f64; 3]> {
        (0..30)
            .map(|k| {
                let t = f64::from(k) / 29.0;
                let a = 6.0 * t + turn;
                [
                    100.0 + 80.0 * t * a.cos(),
                    100.0 + 80.0 * t * a.sin(),
                    20.0 + 60.0 * t,
                ]
            })
            .collect()
    }

    #[test]
    fn writes_all_figures() -> Result<()> {
        let dir = scratch("typical");
        let methods = ["FIM receding horizon", "Greedy", "Lawnmower"];
        let truth: Vec<[f64; 3]> = (0..5)
            .map(|i| {
                [
                    40.0 * f64::from(i) + 10.0,
                    150.0 - 25.0 * f64::from(i),
                    2.0 * f64::from(i),
                ]
            })
            .collect();
        let estimate = truth
            .iter()
            .map(|p| [p[0] + 5.0, p[1] - 4.0, p[2] + 1.0])
            .collect();
        let panels: Vec<TrajectoryPanel> = methods
            .iter()
            .zip([0.0, 1.0, 2.0])
            .map(|(m, turn)| TrajectoryPanel {
                method: m.to_string(),
                path: spiral(turn),
                truth: truth.clone(),
                estimate: Vec::clone(&estimate),
            })
            .collect();
        trajectories(
            &dir,
            "traj",
            &panels,
            [[0.0, 200.0], [0.0, 200.0], [0.0, 10.0]],
        )?;

        let series: Vec<CostSeries> = methods
            .iter()
            .zip([0.1, 0.15, 0.2])
            .map(|(m, rate)| {
                let median: Vec<f64> = (0..30)
                    .map(|k| 1e3 * (-rate * f64::from(k)).exp())
                    .collect();
                CostSeries {
                    method: m.to_string(),
                    q1: median.iter().map(|v| 0.6 * v).collect(),
                    q3: median.iter().map(|v| 1.6 * v).collect(),
                    median,
                }
            })
            .collect();
        cost_curves(&dir, "cost", &series)?;

        let per_method: Vec<(String, Vec<f64>)> = methods
            .iter()
            .zip([1.0, 2.0, 3.0])
            .map(|(m, scale)| {
                let values = (0..20).map(|i| scale * (1.0 + f64::from(i % 7))).collect();
                (m.to_string(), values)
            })
            .collect();
        boxplots(&dir, "box", "Location error", "m", &per_method, false)?;
        boxplots(&dir, "box_log", "Location error", "m", &per_method, true)?;

        for stem in ["traj", "cost", "box", "box_log"] {
            assert_written(&dir, stem);
        }
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn survives_degenerate_input() -> Result<()> {
        let dir = scratch("degenerate");
        let (nan, inf) = (f64::NAN, f64::INFINITY);
        let region = [[0.0, 0.0], [nan, 5.0], [inf, 1.0]];
        trajectories(&dir, "traj_none", &[], region)?;
        let panels = [
            TrajectoryPanel::default(),
            TrajectoryPanel {
                method: "single point".into(),
                path: vec![[1.0, 1.0, 1.0]],
                truth: vec![[1.0, 1.0, 1.0]],
                estimate: vec![[nan, 0.0, 0.0]],
            },
            TrajectoryPanel {
                method: "gaps".into(),
                path: vec![
                    [0.0, 0.0, 50.0],
                    [nan, 1.0, 50.0],
                    [2.0, inf, 60.0],
                    [3.0, 3.0, 70.0],
                ],
                truth: vec![],
                estimate: vec![],
            },
            TrajectoryPanel::default(),
        ];
        trajectories(&dir, "traj_odd", &panels, region)?;

        cost_curves(&dir, "cost_none", &[])?;
        let odd = CostSeries {
            method: "odd".into(),
            median: vec![5.0, nan, 0.0, -1.0, 5.0, 5.0, inf],
            q1: vec![4.0],
            q3: vec![],
        };
        let single = CostSeries {
            method: "single".into(),
            median: vec![2.0],
            q1: vec![1.0],
            q3: vec![3.0],
        };
        cost_curves(&dir, "cost_odd", &[odd, single, CostSeries::default()])?;

        boxplots(&dir, "box_none", "Error", "", &[], true)?;
        let per_method = vec![
            ("empty".to_string(), vec![]),
            ("non-finite".to_string(), vec![nan, inf, -inf]),
            ("constant".to_string(), vec![3.0; 20]),
            ("single".to_string(), vec![0.5]),
            ("negative".to_string(), vec![-2.0, 1.0, 4.0]),
        ];
        boxplots(&dir, "box_odd", "Error", "m", &per_method, true)?;

        for stem in [
            "traj_none",
            "traj_odd",
            "cost_none",
            "cost_odd",
            "box_none",
            "box_odd",
        ] {
            assert_written(&dir, stem);
        }
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn box_stats_follow_tukey() {
        let mut values: Vec<f64> = (1..=9).map(f64::from).collect();
        values.push(100.0);
        values.push(f64::NAN);
        let stats = BoxStats::new(&values);
        let expected = BoxStats {
            q1: 3.25,
            median: 5.5,
            q3: 7.75,
            whiskers: [1.0, 9.0],
            outliers: vec![100.0],
        };
        assert_eq!(stats, Some(expected));
        assert_eq!(BoxStats::new(&[f64::NAN]), None);
    }

    #[test]
    fn runs_split_at_gaps() {
        let items = [None, Some(1), Some(2), None, None, Some(3)];
        assert_eq!(runs(items), vec![vec![1, 2], vec![3]]);
    }

    #[test]
    fn ranges_are_padded_and_finite() {
        assert_eq!(linear_range(None, 0.1), 0.0..1.0);
        assert_eq!(linear_range(Some([2.0, 2.0]), 0.1), 1.8..2.2);
        assert_eq!(linear_range(Some([0.0, 10.0]), 0.1), -1.0..11.0);
        let huge = linear_range(Some([-f64::MAX, f64::MAX]), 0.1);
        assert!(huge.start.is_finite() && huge.end.is_finite());
        let r = log_range(Some([10.0, 10.0]), 0.0);
        assert!(r.start < 10.0 && r.end > 10.0 && r.end / r.start >= 3.9);
    }
}
