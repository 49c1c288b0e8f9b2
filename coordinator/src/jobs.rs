//! The jobs of a study, planned from the configuration before anything runs: one optimisation per
//! suspension kind (or one benchmark), twice per kind with robust design, each with its problem as
//! data (what workers rebuild) and its output directory.

use std::path::PathBuf;

use anyhow::{Result, bail};

use common::design::SuspensionKind;
use common::problems::{Benchmark, ProblemSpec, SuspensionSpec};

use crate::config::RunConfig;

/// One optimisation of a study.
pub struct Job {
    pub kind: Option<SuspensionKind>,
    /// Scored over the robust roads too.
    pub robust: bool,
    pub out_dir: PathBuf,
    pub spec: ProblemSpec,
}

/// The problem of one job, as data workers can rebuild.
pub fn problem_spec(config: &RunConfig, kind: Option<SuspensionKind>, robust: bool) -> Result<ProblemSpec> {
    let name = config.problem.name.as_str();
    if Benchmark::from_name(name).is_some() {
        return Ok(ProblemSpec::Benchmark(name.to_string()));
    }
    match (name, kind) {
        ("suspension", Some(kind)) => Ok(ProblemSpec::Suspension(Box::new(SuspensionSpec {
            kind,
            scenario: config.scenario()?,
            design_space: config.design_space.clone(),
            objectives: config.objectives.objectives.clone(),
            constraints: config.objectives.constraints.clone(),
            robust: match (robust, config.robust.aggregate) {
                (true, Some(aggregate)) => Some(common::problems::Robust {
                    roads: config.robust.roads.iter().map(|r| config.named_road(r)).collect::<Result<_>>()?,
                    aggregate,
                }),
                _ => None,
            },
        }))),
        ("diagnostic", _) => Ok(ProblemSpec::Diagnostic(config.diagnostic.clone())),
        _ => bail!(
            "unknown problem `{name}` (expected zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension or diagnostic)"
        ),
    }
}

/// The jobs of a study: three kinds for `--suspension all`, else one; with robust design on,
/// each kind twice (on its road, and robust over more roads, into `<kind>-robust`).
pub fn jobs(config: &RunConfig) -> Result<Vec<Job>> {
    let out = &config.output.dir;
    if config.problem.name != "suspension" {
        return Ok(vec![Job {
            kind: None,
            robust: false,
            out_dir: out.clone(),
            spec: problem_spec(config, None, false)?,
        }]);
    }
    let kinds: Vec<SuspensionKind> = match config.problem.suspension.as_str() {
        "all" => SuspensionKind::ALL.to_vec(),
        one => vec![one.parse().map_err(anyhow::Error::msg)?],
    };
    let robust = config.robust.aggregate.is_some();
    let several = kinds.len() > 1 || robust;
    let mut jobs = Vec::new();
    for k in kinds {
        let out_dir = if several { out.join(k.name()) } else { out.clone() };
        jobs.push(Job { kind: Some(k), robust: false, out_dir, spec: problem_spec(config, Some(k), false)? });
        if robust {
            let out_dir = out.join(format!("{}-robust", k.name()));
            jobs.push(Job { kind: Some(k), robust: true, out_dir, spec: problem_spec(config, Some(k), true)? });
        }
    }
    Ok(jobs)
}

impl Job {
    /// How the job is named in progress lines and plots.
    pub fn label(&self, problem_id: &str) -> String {
        self.kind.map_or(problem_id.to_string(), |k| if self.robust { format!("{k} robust") } else { k.to_string() })
    }
}
