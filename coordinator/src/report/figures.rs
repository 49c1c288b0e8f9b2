//! The study's figures: the fronts overlaid and one per kind, every pair of objectives when there
//! are three or more, the chosen designs' time responses, and the hypervolume against evaluations.

use std::path::Path;

use anyhow::Result;

use common::design::SuspensionKind;
use common::simulate::channel;

use super::Chosen;
use super::markdown::{PAPER_ROLL, PAPER_SEAT};
use crate::plots::{self, Chart, Mark, MarkStyle, Series};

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

/// The hypervolume of each job's front against evaluations, one panel per job: each run
/// normalises its objectives by its own first generation, so curves of different kinds are not
/// on one scale and are not drawn on one axis (`report.md` compares the final fronts on one).
pub(super) fn write_hypervolume(out: &Path, series: &[Series]) -> Result<()> {
    if series.is_empty() {
        return Ok(());
    }
    let titles: Vec<String> = series.iter().map(|s| format!("Hypervolume, {}", s.label)).collect();
    let charts: Vec<Chart> = series
        .iter()
        .zip(&titles)
        .map(|(s, title)| {
            let mut chart = Chart::new(title, "evaluations", "hypervolume (own scale)", std::slice::from_ref(s), false);
            chart.note = Some("normalised by this run's first feasible designs; reference 1.1");
            chart
        })
        .collect();
    plots::save(&out.join("hypervolume"), &charts, charts.len().clamp(1, 3))
}

/// The paper's chosen points (its Table 4) as marks, when the objectives are the paper's.
fn paper_marks(chosen: &[Chosen]) -> Vec<Mark> {
    let names = &chosen[0].objective_names;
    if names.len() < 2 || names[0] != "max_seat_acc" || names[1] != "max_roll" {
        return Vec::new();
    }
    chosen
        .iter()
        .enumerate()
        .filter(|(_, c)| !c.robust)
        .map(|(series, c)| {
            let i = SuspensionKind::ALL.iter().position(|k| *k == c.kind).expect("a kind");
            Mark {
                label: format!("paper {}", c.kind),
                point: (PAPER_SEAT[i], PAPER_ROLL[i]),
                series,
                style: MarkStyle::Reference,
            }
        })
        .collect()
}

fn chosen_mark(c: &Chosen, series: usize) -> Mark {
    Mark {
        label: format!("chosen {}", c.kind),
        point: (c.objectives[0], c.objectives[1]),
        series,
        style: MarkStyle::Chosen,
    }
}

/// Under a front beside the paper's points: our road is a reconstruction of the paper's.
const ROAD_NOTE: &str =
    "x: the paper's chosen designs, on its unpublished road; ours use the reconstruction R1 (see report.md)";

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
            .map(|(s, (a, b))| Chart::new("Pareto fronts, projected", a, b, s, true))
            .collect();
        plots::save(&out.join("fronts-pairs"), &charts, 2)?;
    }
    let all: Vec<Series> =
        chosen.iter().map(|c| Series { label: c.kind.name().into(), points: objective_pairs(c, 0, 1) }).collect();
    let paper = paper_marks(chosen);
    let mut marks: Vec<Mark> = chosen.iter().enumerate().map(|(i, c)| chosen_mark(c, i)).collect();
    marks.extend(paper_marks(chosen));
    let note = (!paper.is_empty()).then_some(ROAD_NOTE);
    let mut overlaid = Chart::new("Pareto fronts", x, y, &all, true);
    (overlaid.marks, overlaid.note) = (&marks, note);
    plots::save(&out.join("fronts"), &[overlaid], 1)?;
    for (i, (c, s)) in chosen.iter().zip(&all).enumerate() {
        let title = format!("Pareto front, {}", c.kind);
        // One series per chart: its marks take colour 0.
        let mut own = vec![chosen_mark(c, 0)];
        own.extend(paper.iter().filter(|m| m.series == i).map(|m| Mark { series: 0, label: m.label.clone(), ..*m }));
        let mut chart = Chart::new(&title, x, y, std::slice::from_ref(s), true);
        (chart.marks, chart.note) = (&own, note.filter(|_| own.len() > 1));
        plots::save(&out.join(format!("front-{}", c.kind)), &[chart], 1)?;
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
        .map(|(&(title, y_label, _), s)| Chart::new(title, "time (s)", y_label, s, false))
        .collect();
    plots::save(&out.join("responses"), &charts, 2)
}
