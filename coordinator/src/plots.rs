//! Plots an engineer would rather look at than read: fronts, time responses, hypervolume, as SVG
//! and PNG. Text uses the DejaVu Sans font kept in the repository (no system fonts needed).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::files::write_atomically_with;

/// One labelled series of (x, y) points.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// What a chart shows.
pub struct Chart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: &'a [Series],
    /// Points (scatter) rather than lines.
    pub scatter: bool,
}

const COLOURS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            tracing::warn!("cannot load the plot font; plots will have no text");
        }
    });
}

/// A padded range that contains every value (never empty).
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.05 * lo.abs().max(1e-3) };
    (lo - pad)..(hi + pad)
}

fn draw_chart<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, chart: &Chart) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = range(chart.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = range(chart.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut c = ChartBuilder::on(area)
        .caption(chart.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(xs, ys)
        .map_err(|e| anyhow!("plot: {e}"))?;
    c.configure_mesh()
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    for (i, s) in chart.series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let drawn = if chart.scatter {
            c.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| anyhow!("plot: {e}"))?
        } else {
            c.draw_series(LineSeries::new(s.points.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| anyhow!("plot: {e}"))?
        };
        drawn
            .label(s.label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 16, y + 4)], colour.filled()));
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}

fn draw_grid<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, charts: &[Chart], columns: usize) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let rows = charts.len().div_ceil(columns);
    let areas = root.split_evenly((rows, columns));
    for (area, chart) in areas.iter().zip(charts) {
        draw_chart(area, chart)?;
    }
    root.present().map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}

/// Writes `stem.svg` and `stem.png` with the charts in a grid of `columns`.
pub fn save(stem: &Path, charts: &[Chart], columns: usize) -> Result<()> {
    register_font();
    let rows = charts.len().div_ceil(columns) as u32;
    let size = (640 * columns as u32, 440 * rows);
    write_atomically_with(&stem.with_extension("svg"), |tmp| {
        draw_grid(SVGBackend::new(tmp, size).into_drawing_area(), charts, columns)
    })?;
    write_atomically_with(&stem.with_extension("png"), |tmp| {
        draw_grid(BitMapBackend::new(tmp, size).into_drawing_area(), charts, columns)
    })
}
