//! The jobs of a study, planned from the configuration before anything runs: one optimisation per
//! suspension kind (or one benchmark), twice per kind with robust design, each with its problem as
//! data (what workers rebuild) and its output directory.

use std::path::PathBuf;

use anyhow::{Context, Result};

use common::design::SuspensionKind;
use common::problems::{ProblemSpec, SuspensionSpec};

use crate::config::{ProblemName, RunConfig};

/// One optimisation of a study.
pub struct Job {
    pub kind: Option<SuspensionKind>,
    /// Scored over the robust roads too.
    pub robust: bool,
    pub out_dir: PathBuf,
    pub spec: ProblemSpec,
}

/// The problem of one job, as data workers can rebuild (`kind` is that of a suspension job).
pub fn problem_spec(config: &RunConfig, kind: Option<SuspensionKind>, robust: bool) -> Result<ProblemSpec> {
    Ok(match (&config.problem.name, kind) {
        (ProblemName::Benchmark(b), _) => ProblemSpec::Benchmark(*b),
        (ProblemName::External(model), _) => ProblemSpec::External(
            config
                .problem
                .external
                .as_ref()
                .with_context(|| {
                    format!("external:{model} needs --variables and --objectives (or a [problem.external] table)")
                })?
                .spec(model)?,
        ),
        (ProblemName::Diagnostic, _) => ProblemSpec::Diagnostic(config.diagnostic.clone()),
        (ProblemName::Suspension, kind) => {
            let kind = kind.context("a suspension job names its law")?;
            ProblemSpec::Suspension(Box::new(SuspensionSpec {
                kind,
                scenario: config.scenario(kind)?,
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
            }))
        }
    })
}

/// The jobs of a study: three kinds for `--suspension all`, else one; with robust design on,
/// each kind twice (on its road, and robust over more roads, into `<kind>-robust`).
pub fn jobs(config: &RunConfig) -> Result<Vec<Job>> {
    let out = &config.output.dir;
    if config.problem.name != ProblemName::Suspension {
        return Ok(vec![Job {
            kind: None,
            robust: false,
            out_dir: out.clone(),
            spec: problem_spec(config, None, false)?,
        }]);
    }
    let kinds = config.problem.suspension.kinds();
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
