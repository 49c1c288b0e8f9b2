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

/// A single point worth naming on a chart: a chosen design, or a reference from the literature.
pub struct Mark {
    pub label: String,
    pub point: (f64, f64),
    /// The series whose colour it takes.
    pub series: usize,
    pub style: MarkStyle,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkStyle {
    /// A large ringed dot: the design the report chose.
    Chosen,
    /// A cross: a published value, for comparison.
    Reference,
}

/// What a chart shows.
pub struct Chart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: &'a [Series],
    /// Points (scatter) rather than lines.
    pub scatter: bool,
    /// Named points drawn over the series.
    pub marks: &'a [Mark],
    /// A line of small print under the chart (what to keep in mind when reading it).
    pub note: Option<&'a str>,
}

impl<'a> Chart<'a> {
    /// A chart of `series` with no marks and no note.
    pub fn new(title: &'a str, x_label: &'a str, y_label: &'a str, series: &'a [Series], scatter: bool) -> Self {
        Self { title, x_label, y_label, series, scatter, marks: &[], note: None }
    }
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

/// A tick label with the decimals the value needs on this axis and no trailing zeros (5000, not
/// 5000.0; 0.25; 3).
fn tick_label(value: f64, span: f64) -> String {
    let step = span / 8.0;
    let decimals =
        if step > 0.0 && step.is_finite() { (1.0 - step.log10()).ceil().clamp(0.0, 8.0) as usize } else { 3 };
    let text = format!("{value:.decimals$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    if text == "-0" { "0".into() } else { text.to_string() }
}

/// The corner of the plot with the fewest points near it, for the legend.
fn emptiest_corner(chart: &Chart, xs: &std::ops::Range<f64>, ys: &std::ops::Range<f64>) -> SeriesLabelPosition {
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let (w, h) = (xs.end - xs.start, ys.end - ys.start);
    let near = |right: bool, top: bool| {
        let points = chart.series.iter().flat_map(|s| s.points.iter()).chain(chart.marks.iter().map(|m| &m.point));
        points
            .filter(|&&(x, y)| {
                let (u, v) = ((x - xs.start) / w, (y - ys.start) / h);
                (if right { u > 0.6 } else { u < 0.4 }) && (if top { v > 0.65 } else { v < 0.35 })
            })
            .count()
    };
    corners.into_iter().min_by_key(|&(_, right, top)| near(right, top)).map_or(SeriesLabelPosition::UpperRight, |c| c.0)
}

fn draw_chart<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, chart: &Chart) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = match chart.note {
        Some(note) => {
            let height = area.dim_in_pixel().1;
            let (plot, below) = area.split_vertically(height.saturating_sub(22));
            below
                .draw_text(note, &("sans-serif", 12).into_font().color(&RGBColor(80, 80, 80)), (14, 2))
                .map_err(|e| anyhow!("plot: {e}"))?;
            plot
        }
        None => area.clone(),
    };
    let marked = chart.marks.iter().map(|m| m.point);
    let xs = range(chart.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).chain(marked.clone().map(|p| p.0)));
    let ys = range(chart.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).chain(marked.map(|p| p.1)));
    let legend = emptiest_corner(chart, &xs, &ys);
    let (x_span, y_span) = (xs.end - xs.start, ys.end - ys.start);
    let mut c = ChartBuilder::on(&area)
        .caption(chart.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(xs, ys)
        .map_err(|e| anyhow!("plot: {e}"))?;
    c.configure_mesh()
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .x_label_formatter(&|v| tick_label(*v, x_span))
        .y_label_formatter(&|v| tick_label(*v, y_span))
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
    for mark in chart.marks {
        let colour = COLOURS[mark.series % COLOURS.len()];
        let label = Text::new(mark.label.clone(), (9, -16), ("sans-serif", 13).into_font().color(&BLACK));
        let at = EmptyElement::at(mark.point);
        let drawn = match mark.style {
            MarkStyle::Chosen => c.draw_series(std::iter::once(
                at + Circle::new((0, 0), 7, colour.filled()) + Circle::new((0, 0), 7, BLACK.stroke_width(2)) + label,
            )),
            MarkStyle::Reference => c.draw_series(std::iter::once(
                at + Circle::new((0, 0), 6, WHITE.filled()) + Cross::new((0, 0), 6, colour.stroke_width(3)) + label,
            )),
        };
        drawn.map_err(|e| anyhow!("plot: {e}"))?;
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(legend)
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
    let size = (660 * columns as u32, 460 * rows);
    write_atomically_with(&stem.with_extension("svg"), |tmp| {
        draw_grid(SVGBackend::new(tmp, size).into_drawing_area(), charts, columns)
    })?;
    write_atomically_with(&stem.with_extension("png"), |tmp| {
        draw_grid(BitMapBackend::new(tmp, size).into_drawing_area(), charts, columns)
    })
}

#[cfg(test)]
mod tests {
    use super::tick_label;

    #[test]
    fn tick_labels_have_the_decimals_the_axis_needs() {
        assert_eq!(tick_label(5000.0, 25_000.0), "5000");
        assert_eq!(tick_label(0.25, 1.0), "0.25");
        assert_eq!(tick_label(0.1, 0.5), "0.1");
        assert_eq!(tick_label(-0.0, 1.0), "0");
        assert_eq!(tick_label(3.0, 8.0), "3");
        assert_eq!(tick_label(1.55, 0.4), "1.55");
        assert_eq!(tick_label(-0.02, 0.06), "-0.02");
    }
}
