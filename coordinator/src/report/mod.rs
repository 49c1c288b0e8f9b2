//! The study's report, made from the files its runs wrote (so a resumed study reports exactly like
//! an uninterrupted one): the chosen design of each kind, re-simulated for its time response, the
//! figures and `report.md`.
//!
//! # Layout
//! - [`files`]: the run's result files as typed rows (written by the run, read back here).
//! - [`pick`]: which design of a front is chosen.
//! - [`summary`]: a simulated design as JSON (`chosen.json`, `coordinator simulate`).
//! - `figures`: the plots; `markdown`: `report.md`; `generic`: `report.md` of an external problem.

mod figures;
pub mod files;
mod generic;
mod markdown;
pub mod pick;
pub mod summary;

use anyhow::{Context, Result};

use common::design::{DesignSpace, SuspensionKind};
use common::model::N_STATE;
use common::simulate::{Trace, simulate_traced};

use crate::config::RunConfig;
use crate::files::write_atomically;
use crate::jobs::Job;
use crate::plots::{self, Chart, Series};
use files::{FrontDocument, read_history, write_trace};
pub(crate) use markdown::{PAPER_ROLL, PAPER_SEAT};
use summary::{ChosenDocument, DesignSummary};

/// The chosen design of one job, with what the report and figures show of it.
struct Chosen {
    kind: SuspensionKind,
    robust: bool,
    x: Vec<f64>,
    /// Names of the objectives, in order.
    objective_names: Vec<String>,
    /// Every front member's objectives.
    front_objectives: Vec<Vec<f64>>,
    objectives: Vec<f64>,
    variables: Vec<(String, f64)>,
    constraints: Vec<f64>,
    trace: Trace,
}

/// Writes the chosen designs, their responses, the plots and `report.md` from the files of
/// `jobs` (jobs without a front yet, as after Ctrl-C, are left out).
pub fn write_report(config: &RunConfig, jobs: &[Job]) -> Result<()> {
    let out = &config.output.dir;
    let mut hv_series = Vec::new();
    let mut chosen: Vec<Chosen> = Vec::new();
    for job in jobs {
        if !job.out_dir.join("front.json").exists() {
            continue;
        }
        let document = FrontDocument::read(&job.out_dir)?;
        let designs = document.designs()?;
        let label = job.kind.map_or(config.problem.name.to_string(), |k| k.name().to_string());
        let history = read_history(&job.out_dir)?;
        hv_series.push(Series {
            label: label.clone(),
            points: history.iter().map(|h| (h.evaluations as f64, h.hypervolume)).collect(),
        });
        let objectives: Vec<Vec<f64>> = designs.iter().map(|d| d.objectives.clone()).collect();
        let Some(kind) = job.kind else {
            if config.output.plots {
                let points = objectives.iter().filter(|o| o.len() >= 2).map(|o| (o[0], o[1])).collect();
                let series = [Series { label, points }];
                let axis = |k: usize, default: &'static str| document.objectives.get(k).map_or(default, String::as_str);
                let chart = Chart::new("Final front", axis(0, "f1"), axis(1, "f2"), &series, true);
                plots::save(&out.join("front"), &[chart], 1)?;
            }
            if let common::problems::ProblemSpec::External(_) = job.spec {
                let report = generic::report(&document, config.output.pick)?;
                write_atomically(&out.join("report.md"), report.as_bytes())?;
            }
            continue;
        };
        let Some(i) = pick::pick(&objectives, config.output.pick) else { continue };
        let design = &designs[i];
        let space = DesignSpace::new(kind, &config.design_space)?;
        let prepared = config.scenario(kind)?.prepare()?;
        let (response, trace) = simulate_traced(&prepared, kind, &space.decode(&design.x), &[0.0; N_STATE]);
        write_trace(&job.out_dir.join("response.csv"), &trace)?;
        let variables: Vec<(String, f64)> = document.variables.iter().cloned().zip(design.x.iter().copied()).collect();
        let doc = ChosenDocument {
            pick: config.output.pick,
            variables: variables.iter().cloned().collect(),
            summary: DesignSummary::new(&response, &config.objectives.objectives, &config.objectives.constraints),
        };
        write_atomically(&job.out_dir.join("chosen.json"), serde_json::to_string_pretty(&doc)?.as_bytes())
            .context("chosen.json")?;
        chosen.push(Chosen {
            kind,
            robust: job.robust,
            x: design.x.clone(),
            objective_names: document.objectives.clone(),
            front_objectives: objectives,
            objectives: design.objectives.clone(),
            variables,
            constraints: design.constraints.clone(),
            trace,
        });
    }
    let (robust, chosen): (Vec<Chosen>, Vec<Chosen>) = chosen.into_iter().partition(|c| c.robust);
    if config.output.plots {
        figures::write_hypervolume(out, &hv_series)?;
        if !chosen.is_empty() {
            figures::write_suspension_plots(out, &chosen)?;
        }
    }
    if !chosen.is_empty() {
        let mut report = markdown::suspension_report(config, &chosen);
        if !robust.is_empty() {
            report.push_str(&markdown::robust_section(config, &chosen, &robust)?);
        }
        write_atomically(&out.join("report.md"), report.as_bytes())?;
    }
    Ok(())
}
