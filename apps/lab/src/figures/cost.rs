//! The cost-curve figure: median tr(F⁻¹) per step with a quartile band, one line per method.

use super::axes::*;
use super::*;

/// The cost-curve figure.
pub(super) struct CostFigure<'a> {
    pub(super) series: &'a [CostSeries],
}

/// Length of the line samples in the cost-curve legend.
pub(super) const LEGEND_LINE_PX: i32 = 40;

/// `(step, value)` for every positive finite value of `values`, `None` elsewhere.
pub(super) fn positive_steps(values: &[f64]) -> impl Iterator<Item = Option<(f64, f64)>> + '_ {
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| (v.is_finite() && v > 0.0).then_some((i as f64, v)))
}

/// Closed outline of the band between `lower` and `upper` over the steps where both are plottable.
pub(super) fn band_polygons(lower: &[f64], upper: &[f64]) -> Vec<Vec<(f64, f64)>> {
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
        let ticks = log_ticks_over(&yr);
        let mut chart = ChartBuilder::on(root)
            .caption(
                "tr(F⁻¹) at the estimate: median over realizations, first to third quartile shaded",
                (FONT, LABEL_PX),
            )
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
            .y_label_formatter(&ticks)
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.12))
            .draw()?;

        for (s, &color) in self.series.iter().zip(PALETTE.iter().cycle()) {
            chart.draw_series(
                band_polygons(&s.q1, &s.q3)
                    .into_iter()
                    .map(|poly| Polygon::new(poly, color.mix(0.10).filled())),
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
