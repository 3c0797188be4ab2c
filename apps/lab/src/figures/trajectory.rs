//! The trajectory figure: flown paths in 3-D with their projections, one panel per method.

use super::axes::*;
use super::*;

/// The trajectory figure.
pub(super) struct TrajectoryFigure<'a> {
    pub(super) panels: &'a [TrajectoryPanel],
    pub(super) region: [[f64; 2]; 3],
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
        let truth = self.panels.iter().any(|p| !p.truth.is_empty());
        draw_trajectory_legend(&legend, truth)?;
        let ranges = self.ranges();
        let areas = grid.split_evenly((self.rows(), self.columns()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            draw_trajectory_panel(area, panel, &ranges)?;
        }
        Ok(())
    }
}

/// Height of the legend strip above the trajectory panels.
pub(super) const LEGEND_STRIP_PX: u32 = 60;
/// Font size of the trajectory legend and panel titles.
pub(super) const TRAJ_TITLE_PX: u32 = 28;
/// Font size of the tick labels and axis names in the trajectory panels.
pub(super) const TRAJ_LABEL_PX: u32 = 18;

/// Light line style of the path projections.
pub(super) fn projection_style() -> ShapeStyle {
    PATH_COLOR.mix(0.35).stroke_width(2)
}

/// Draws one legend entry's symbol centred at `(x, y)`.
pub(super) type LegendSymbol<DB> = fn(&DrawingArea<DB, Shift>, (i32, i32)) -> Result<()>;

/// Draws the legend of the trajectory figure, centred in `area`; the true sensors' entry only
/// where `truth` (a fit of a recorded flight knows no truth).
pub(super) fn draw_trajectory_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    truth: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    const SYMBOL_PX: i32 = 40;
    const GAP_PX: i32 = 50;
    let all: [(&str, LegendSymbol<DB>); 4] = [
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
    let entries: Vec<(&str, LegendSymbol<DB>)> = all
        .into_iter()
        .filter(|(text, _)| truth || *text != "true sensor")
        .collect();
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
pub(super) fn to_chart(p: [f64; 3]) -> (f64, f64, f64) {
    (p[1], p[2], p[0])
}

/// Runs of consecutive finite points of `points`, in chart coordinates.
pub(super) fn finite_runs(points: impl IntoIterator<Item = [f64; 3]>) -> Vec<Vec<(f64, f64, f64)>> {
    runs(
        points
            .into_iter()
            .map(|p| p.iter().all(|v| v.is_finite()).then(|| to_chart(p))),
    )
}

/// The finite points of `points`, in chart coordinates.
pub(super) fn finite_points(points: &[[f64; 3]]) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
    finite_runs(points.iter().copied()).into_iter().flatten()
}

/// A 3-D chart with linear axes.
pub(super) type Chart3d<'a, DB> =
    ChartContext<'a, DB, Cartesian3d<RangedCoordf64, RangedCoordf64, RangedCoordf64>>;

/// Writes "x [m]", "y [m]" and "z [m]" next to the middle of the ticked edges
/// (x along y-min, y along x-max, both on the floor) and atop the vertical
/// axis at (x-max, y-max).
pub(super) fn draw_axis_names<DB: DrawingBackend>(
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
pub(super) fn draw_trajectory_panel<DB: DrawingBackend>(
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
