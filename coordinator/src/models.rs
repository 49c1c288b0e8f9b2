//! The models this coordinator evaluates external problems with. With `--direct`, or in the
//! in-process mode (its own worker), those of `--model`; on a bus that workers join (`--connect`,
//! `--listen`) none: each worker has its own, and the coordinator knows the problem only by its
//! interface (names and bounds), which is all NSGA-II needs.

use std::sync::Arc;

use anyhow::{Result, bail};

use common::problems::external::{ExternalSpec, Model, ModelInterface, ModelSource};
use common::problems::{Candidate, Evaluation, Problem, ProblemSpec};
use worker::models::{Models, Registry};

use crate::config::RunConfig;

/// Whether this process evaluates (`--direct`, or the in-process mode), rather than workers.
fn evaluates_here(config: &RunConfig) -> bool {
    config.transport.direct || config.transport.bus.is_local()
}

/// Refuses `--model` where it cannot be used, and an external problem with nothing to evaluate
/// it, before anything is started.
pub fn check(config: &RunConfig) -> Result<()> {
    let given = !config.transport.models.models.is_empty();
    let external = matches!(config.problem.name, crate::config::ProblemName::External(_));
    if given && !evaluates_here(config) {
        bail!(
            "--model evaluates in this process (--direct, or the in-process mode); with --connect or --listen the workers evaluate, each with its own --model"
        );
    }
    if given && !external {
        bail!("--model is for --problem external:NAME");
    }
    registry(config)?;
    Ok(())
}

/// The models of `--model`, their relative paths taken from the working directory.
fn registry(config: &RunConfig) -> Result<Registry> {
    let cwd = std::env::current_dir()?;
    config.transport.models.registry(&cwd).map_err(anyhow::Error::msg)
}

/// Stands in for a model evaluated by workers on the bus: the coordinator builds the problem for
/// its interface and never evaluates it.
struct OnTheBus;

impl Model for OnTheBus {
    fn interface(&self) -> Option<&ModelInterface> {
        None
    }

    fn evaluate(&self, _spec: &ExternalSpec, candidates: &[Candidate<'_>], _threads: usize) -> Vec<Evaluation> {
        vec![Err("this process has no model: workers on the bus evaluate it".into()); candidates.len()]
    }
}

impl ModelSource for OnTheBus {
    fn model(&self, _name: &str) -> Option<Arc<dyn Model>> {
        Some(Arc::new(OnTheBus))
    }
}

/// The models problems are built with in this process.
fn source(config: &RunConfig) -> Result<Arc<dyn ModelSource>> {
    Ok(if evaluates_here(config) { Arc::new(registry(config)?) } else { Arc::new(OnTheBus) })
}

/// Builds a job's problem: an external one with its model here (`--direct`, in-process), or by
/// its interface alone when workers evaluate it.
pub fn build(config: &RunConfig, spec: &ProblemSpec) -> Result<Box<dyn Problem>> {
    build_from(config, spec, None)
}

/// As [`build`], with the models of `models` instead of `--model`'s when given.
pub fn build_from(
    config: &RunConfig,
    spec: &ProblemSpec,
    models: Option<&dyn ModelSource>,
) -> Result<Box<dyn Problem>> {
    if let Some(models) = models {
        return Ok(spec.build_with(models)?);
    }
    let problem = spec.build_with(source(config)?.as_ref());
    match (problem, spec) {
        (Err(e), ProblemSpec::External(_)) if config.transport.models.models.is_empty() => Err(anyhow::anyhow!(
            "{e}; --direct and the in-process mode evaluate in this process and need --model NAME=PROGRAM, or let workers evaluate (--connect/--listen)"
        )),
        (problem, _) => Ok(problem?),
    }
}

/// The models of the in-process worker.
pub fn worker_models(config: &RunConfig) -> Result<Models> {
    Ok(Models(Arc::new(registry(config)?)))
}
