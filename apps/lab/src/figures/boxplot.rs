//! Box plots of one quantity, one box per method.

use super::axes::*;
use super::*;

/// The box-plot figure.
pub(super) struct BoxFigure<'a> {
    pub(super) title: &'a str,
    pub(super) unit: &'a str,
    pub(super) per_method: &'a [(String, Vec<f64>)],
    pub(super) log_y: bool,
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
pub(super) const SLOT: i32 = 100;
/// Half width of a box, in x-axis units.
pub(super) const HALF_BOX: i32 = 30;
/// Half width of a whisker cap, in x-axis units.
pub(super) const HALF_CAP: i32 = 12;

/// Corners of the box of a method centred at `x`.
pub(super) fn box_corners(x: i32, s: &BoxStats) -> [(i32, f64); 2] {
    [(x - HALF_BOX, s.q1), (x + HALF_BOX, s.q3)]
}

/// Median line, whiskers and whisker caps of a method centred at `x`.
pub(super) fn box_lines(x: i32, s: &BoxStats) -> [Vec<(i32, f64)>; 5] {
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
            let ticks = log_ticks_over(&yr);
            self.draw_with(root, log_axis(yr), &ticks)
        } else {
            self.draw_with(root, linear_range(extent(values), 0.05), &tick)
        }
    }
}
