//! The study's figures: the fronts overlaid and one per kind, every pair of objectives when there
//! are three or more, the chosen designs' time responses, and the hypervolume against evaluations.

use std::path::Path;

use anyhow::Result;

use common::simulate::channel;

use super::Chosen;
use crate::plots::{self, Chart, Series};

/// An axis label for a metric: what it is, with its unit.
fn axis_label(name: &str) -> String {
    let unit = common::metrics::Metric::from_name(name).map(|m| m.unit().replace("^2", "²")).unwrap_or_default();
    let what = match name {
        "max_seat_acc" => "peak seat acceleration".to_string(),
        "max_roll" => "peak roll angle".to_string(),
        other => other.replace('_', " "),
    };
    format!("{what} ({unit})")
}

/// The hypervolume of each job's front against evaluations.
pub(super) fn write_hypervolume(out: &Path, series: &[Series]) -> Result<()> {
    let hv = Chart {
        title: "Hypervolume of the front",
        x_label: "evaluations",
        y_label: "hypervolume (normalised)",
        series,
        scatter: false,
    };
    plots::save(&out.join("hypervolume"), &[hv], 1)
}

/// The front of a chosen design's job in objectives `i` and `j`.
fn objective_pairs(c: &Chosen, i: usize, j: usize) -> Vec<(f64, f64)> {
    c.front_objectives.iter().filter(|o| o.len() > i.max(j)).map(|o| (o[i], o[j])).collect()
}

pub(super) fn write_suspension_plots(out: &Path, chosen: &[Chosen]) -> Result<()> {
    let names = &chosen[0].objective_names;
    let (x_label, y_label) = (axis_label(&names[0]), axis_label(&names[1]));
    let (x, y) = (x_label.as_str(), y_label.as_str());
    if names.len() >= 3 {
        // Three or more objectives: every pair of them, each front projected.
        let pairs: Vec<(usize, usize)> =
            (0..names.len()).flat_map(|i| (i + 1..names.len()).map(move |j| (i, j))).collect();
        let series: Vec<Vec<Series>> = pairs
            .iter()
            .map(|&(i, j)| {
                chosen
                    .iter()
                    .map(|c| Series { label: c.kind.name().into(), points: objective_pairs(c, i, j) })
                    .collect()
            })
            .collect();
        let labels: Vec<(String, String)> =
            pairs.iter().map(|&(i, j)| (axis_label(&names[i]), axis_label(&names[j]))).collect();
        let charts: Vec<Chart> = series
            .iter()
            .zip(&labels)
            .map(|(s, (a, b))| Chart {
                title: "Pareto fronts, projected",
                x_label: a,
                y_label: b,
                series: s,
                scatter: true,
            })
            .collect();
        plots::save(&out.join("fronts-pairs"), &charts, 2)?;
    }
    let all: Vec<Series> =
        chosen.iter().map(|c| Series { label: c.kind.name().into(), points: objective_pairs(c, 0, 1) }).collect();
    plots::save(
        &out.join("fronts"),
        &[Chart { title: "Pareto fronts", x_label: x, y_label: y, series: &all, scatter: true }],
        1,
    )?;
    for (c, s) in chosen.iter().zip(&all) {
        let title = format!("Pareto front, {}", c.kind);
        plots::save(
            &out.join(format!("front-{}", c.kind)),
            &[Chart { title: &title, x_label: x, y_label: y, series: std::slice::from_ref(s), scatter: true }],
            1,
        )?;
    }
    let panels: [(&str, &str, usize); 6] = [
        ("Seat acceleration", "acceleration (m/s²)", channel::SEAT_ACC),
        ("Roll angle", "roll (rad)", channel::ROLL),
        ("Body acceleration", "acceleration (m/s²)", channel::BODY_ACC),
        ("Pitch acceleration", "pitch acceleration (rad/s²)", channel::PITCH_ACC),
        ("Suspension deflection d11 (front left)", "deflection (m)", channel::SUSPENSION[0]),
        ("Suspension deflection d22 (rear right)", "deflection (m)", channel::SUSPENSION[3]),
    ];
    let series: Vec<Vec<Series>> = panels
        .iter()
        .map(|&(_, _, ch)| {
            chosen
                .iter()
                .map(|c| Series {
                    label: c.kind.name().into(),
                    points: c
                        .trace
                        .t_s
                        .iter()
                        .zip(&c.trace.channels)
                        .step_by(2)
                        .map(|(&t, row)| (t, row[ch]))
                        .collect(),
                })
                .collect()
        })
        .collect();
    let charts: Vec<Chart> = panels
        .iter()
        .zip(&series)
        .map(|(&(title, y_label, _), s)| Chart { title, x_label: "time (s)", y_label, series: s, scatter: false })
        .collect();
    plots::save(&out.join("responses"), &charts, 2)
}
