//! Paper figures: flown trajectories in 3-D, cost curves and box plots.
//!
//! Every figure is written twice, as `<dir>/<stem>.svg` and `<dir>/<stem>.png`.
//! Non-finite values are skipped; empty or degenerate data yield a (sparse)
//! figure rather than an error.

mod axes;
mod boxplot;
mod cost;
#[cfg(test)]
mod tests;
mod trajectory;

use std::ops::Range;
use std::path::Path;

use boxplot::BoxFigure;
use cost::CostFigure;
use plotters::coord::cartesian::Cartesian3d;
use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use trajectory::TrajectoryFigure;

/// A figure that could not be drawn or written; the message names the file.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct FigureError(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for FigureError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self(e.to_string())
    }
}

type Result<T, E = FigureError> = std::result::Result<T, E>;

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
/// Per-method colors of the cost curves and box plots: matplotlib's "tab10" without red (the
/// sensors' color), then black, so that the team experiment's nine series (one agent, and four
/// schemes for each of two larger teams) all differ.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(0, 0, 0),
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

/// A figure that can be drawn on any plotters backend.
trait Figure {
    /// Size of the figure in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the figure on a white `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Make the embedded font (DejaVu Sans) the one every figure's text uses, once per process: PNG
/// text is then rendered with no font from the system (SVG text names the family only).
fn register_fonts() -> Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        [FontStyle::Normal, FontStyle::Bold]
            .into_iter()
            .all(|style| {
                let bytes = match style {
                    FontStyle::Bold => dejavu::sans::bold(),
                    _ => dejavu::sans::regular(),
                };
                plotters::style::register_font(FONT, style, bytes).is_ok()
            })
    });
    if ok {
        Ok(())
    } else {
        Err(FigureError("the embedded font cannot be read".into()))
    }
}

/// Writes `fig` as `<dir>/<stem>.svg` and `<dir>/<stem>.png`.
fn write_figure<F: Figure>(dir: &Path, stem: &str, fig: &F) -> Result<()> {
    register_fonts()?;
    std::fs::create_dir_all(dir).map_err(|e| {
        FigureError(format!(
            "cannot create the figure folder {}: {e}",
            dir.display()
        ))
    })?;
    let size = fig.size();
    let in_file = |path: &Path, e: FigureError| FigureError(format!("{}: {e}", path.display()));
    // Each file is drawn under a temporary name (with the same extension, which picks the
    // format) and renamed once whole.
    for ext in ["svg", "png"] {
        let path = dir.join(format!("{stem}.{ext}"));
        let tmp = dir.join(format!(".{stem}.{ext}.{}.tmp.{ext}", std::process::id()));
        let drawn = if ext == "svg" {
            render(SVGBackend::new(&tmp, size).into_drawing_area(), fig)
        } else {
            render(BitMapBackend::new(&tmp, size).into_drawing_area(), fig)
        };
        let done = drawn.and_then(|()| {
            std::fs::rename(&tmp, &path).map_err(|e| FigureError(format!("cannot rename: {e}")))
        });
        if let Err(e) = done {
            let _ = std::fs::remove_file(&tmp);
            return Err(in_file(&path, e));
        }
    }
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
