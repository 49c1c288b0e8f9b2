//! The result files of a run as typed rows: `front.csv`, `front.json` and `history.csv` are
//! written by the run and read back by the report, through the same types, so a resumed study
//! reports exactly like an uninterrupted one. Floats are written in the shortest form that reads
//! back to the same bits; every file is written whole ([`crate::files`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

use common::problems::Problem;
use common::simulate::{Trace, channel};

use crate::files::write_atomically;
use crate::run::{HistoryRow, HvNormalisation, RunOutcome};

/// `front.json`: the run's settings and outcome, and its final non-dominated feasible designs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontDocument {
    pub problem: String,
    pub seed: u64,
    pub pop_size: usize,
    pub generations: u32,
    pub stopped_early: bool,
    pub evaluations: u64,
    pub failed_evaluations: BTreeMap<String, u64>,
    pub hypervolume_normalisation: Option<HvNormalisation>,
    /// What the evaluator counted (the bus's leases, refusals, ...), if anything.
    pub transport: Option<serde_json::Value>,
    pub variables: Vec<String>,
    pub objectives: Vec<String>,
    pub constraints: Vec<String>,
    pub front: Vec<FrontDesign>,
}

/// One design of the front, each value by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontDesign {
    pub variables: IndexMap<String, f64>,
    pub objectives: IndexMap<String, f64>,
    pub constraints: IndexMap<String, f64>,
}

/// A design of a front read back, its values in the order of the document's names.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredDesign {
    pub x: Vec<f64>,
    pub objectives: Vec<f64>,
    pub constraints: Vec<f64>,
}

impl FrontDocument {
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("front.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a front of this program", path.display()))
    }

    /// The designs, every value present under the names the document lists.
    pub fn designs(&self) -> Result<Vec<StoredDesign>> {
        let ordered = |map: &IndexMap<String, f64>, names: &[String], what: &str| -> Result<Vec<f64>> {
            if map.len() != names.len() {
                bail!("front.json: a design has {} {what}, the front names {}", map.len(), names.len());
            }
            names
                .iter()
                .map(|n| map.get(n).copied().with_context(|| format!("front.json: a design lacks {n}")))
                .collect()
        };
        self.front
            .iter()
            .map(|d| {
                Ok(StoredDesign {
                    x: ordered(&d.variables, &self.variables, "variables")?,
                    objectives: ordered(&d.objectives, &self.objectives, "objectives")?,
                    constraints: ordered(&d.constraints, &self.constraints, "constraints")?,
                })
            })
            .collect()
    }
}

/// The final front, sorted by the first objective (then the rest, then the variables), for stable
/// files.
fn sorted_front(outcome: &RunOutcome) -> Vec<&crate::optimizer::Individual> {
    let mut front = outcome.optimizer.front();
    crate::live::sort_front(&mut front);
    front
}

/// CSV text of a header and rows of numbers printed in the shortest form that reads back to the
/// same bits (`f64`'s `Display`, never an exponent).
fn csv_text<'a>(header: &[String], rows: impl Iterator<Item = Vec<f64>> + 'a) -> Result<Vec<u8>> {
    let mut out = csv::Writer::from_writer(Vec::new());
    out.write_record(header)?;
    for row in rows {
        out.write_record(row.iter().map(f64::to_string))?;
    }
    out.into_inner().context("CSV")
}

/// Writes `front.csv`, `front.json` and `history.csv` into `dir`.
pub fn write_results(dir: &Path, problem: &dyn Problem, outcome: &RunOutcome) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let (variables, objectives, constraints) =
        (problem.variable_names(), problem.objective_names(), problem.constraint_names());
    let front = sorted_front(outcome);
    let header: Vec<String> = variables.iter().chain(&objectives).chain(&constraints).cloned().collect();
    let rows = front.iter().map(|p| p.x.iter().chain(&p.objectives).chain(&p.constraints).copied().collect());
    write_atomically(&dir.join("front.csv"), &csv_text(&header, rows)?)?;
    let named = |names: &[String], values: &[f64]| names.iter().cloned().zip(values.iter().copied()).collect();
    let params = outcome.optimizer.params();
    let document = FrontDocument {
        problem: problem.id(),
        seed: params.seed,
        pop_size: params.pop_size,
        generations: outcome.optimizer.generation(),
        stopped_early: outcome.stopped,
        evaluations: outcome.optimizer.evaluations(),
        failed_evaluations: outcome.optimizer.failures().clone(),
        hypervolume_normalisation: outcome.normalisation.clone(),
        transport: outcome.transport.clone(),
        front: front
            .iter()
            .map(|p| FrontDesign {
                variables: named(&variables, &p.x),
                objectives: named(&objectives, &p.objectives),
                constraints: named(&constraints, &p.constraints),
            })
            .collect(),
        variables,
        objectives,
        constraints,
    };
    write_atomically(&dir.join("front.json"), serde_json::to_string_pretty(&document)?.as_bytes())?;
    write_history(&dir.join("history.csv"), &outcome.history)
}

fn write_history(path: &Path, history: &[HistoryRow]) -> Result<()> {
    let mut out = csv::Writer::from_writer(Vec::new());
    for row in history {
        out.serialize(row)?;
    }
    write_atomically(path, &out.into_inner().context("CSV")?)
}

/// `history.csv`, row by row.
pub fn read_history(dir: &Path) -> Result<Vec<HistoryRow>> {
    let path = dir.join("history.csv");
    let mut reader = csv::Reader::from_path(&path).with_context(|| format!("cannot read {}", path.display()))?;
    reader.deserialize().collect::<Result<_, _>>().with_context(|| format!("{} is malformed", path.display()))
}

/// Writes time histories as CSV: `t_s` and one column per output channel, with units.
pub fn write_trace(path: &Path, trace: &Trace) -> Result<()> {
    let header: Vec<String> = std::iter::once("t_s").chain(channel::NAMES).map(String::from).collect();
    let rows = trace.t_s.iter().zip(&trace.channels).map(|(&t, row)| std::iter::once(t).chain(*row).collect());
    write_atomically(path, &csv_text(&header, rows)?)
}
