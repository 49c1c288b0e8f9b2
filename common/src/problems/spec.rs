//! A problem as data: what the coordinator sends to workers so that they build the same problem,
//! what building it may cost ([`budget`]), and the building itself.

use serde::{Deserialize, Serialize};

use super::external::{ExternalError, ExternalSpec, ModelSource, NoModels};
use super::{Benchmark, Diagnostic, Problem, Robust, SuspensionProblem};
use crate::design::{DesignError, DesignSpace, DesignSpaceConfig, SuspensionKind};
use crate::metrics::{ConstraintSpec, Metric};
use crate::road::RoadProfile;
use crate::simulate::{Scenario, ScenarioError, check_integrator};

/// The suspension problem as data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuspensionSpec {
    pub kind: SuspensionKind,
    pub scenario: Scenario,
    pub design_space: DesignSpaceConfig,
    pub objectives: Vec<Metric>,
    pub constraints: Vec<ConstraintSpec>,
    /// Score each design over more roads as well (robust design).
    pub robust: Option<Robust>,
}

/// A problem as data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ProblemSpec {
    /// A benchmark.
    Benchmark(Benchmark),
    /// The suspension problem.
    Suspension(Box<SuspensionSpec>),
    /// A problem for testing deployments (see [`Diagnostic`]).
    Diagnostic(Diagnostic),
    /// A problem defined by its interface, evaluated by the model registered under its name.
    External(ExternalSpec),
}

/// What a problem may cost a worker that builds it from the wire: a coordinator of this version
/// never announces more, and a worker refuses a run that asks for more.
pub mod budget {
    /// Time steps of one road's simulation.
    pub const MAX_STEPS: f64 = 2e6;
    /// Roads a design is scored on (its own and the robust ones).
    pub const MAX_ROADS: usize = 16;
    /// Time steps summed over the roads.
    pub const MAX_TOTAL_STEPS: f64 = 4e6;
    /// Bumps per track.
    pub const MAX_BUMPS: usize = 1000;
    /// Harmonic samples of a random road (harmonics times half-steps).
    pub const MAX_HARMONIC_SAMPLES: f64 = 2e10;
    /// Objectives, and constraints, of the suspension problem.
    pub const MAX_OBJECTIVES: usize = 32;
    /// Variables of the diagnostic problem.
    pub const MAX_DIAGNOSTIC_VARS: usize = 10_000;
    /// CPU time (and wait) per evaluation of the diagnostic problem, microseconds.
    pub const MAX_DIAGNOSTIC_BUSY_US: f64 = 1e6;
}

/// Why a problem cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    Design(#[from] DesignError),
    #[error("the suspension problem needs at least one objective")]
    NoObjectives,
    #[error("the diagnostic problem needs at least 2 variables")]
    TooFewDiagnosticVariables,
    #[error("t_end / dt = {0} steps is over {max}", max = budget::MAX_STEPS)]
    TooManySteps(f64),
    #[error("{0} roads is over {max}", max = budget::MAX_ROADS)]
    TooManyRoads(usize),
    #[error("{0} steps over all roads is over {max}", max = budget::MAX_TOTAL_STEPS)]
    TooManyTotalSteps(f64),
    #[error("a road with more than {max} bumps per track", max = budget::MAX_BUMPS)]
    TooManyBumps,
    #[error("{harmonics} harmonics over {steps} steps is too costly to sample")]
    TooManyHarmonics { harmonics: usize, steps: f64 },
    #[error("more than {max} objectives or constraints", max = budget::MAX_OBJECTIVES)]
    TooManyObjectives,
    #[error("{0} diagnostic variables is over {max}", max = budget::MAX_DIAGNOSTIC_VARS)]
    TooManyDiagnosticVariables(usize),
    #[error("diagnostic busy or wait time {0} us is not within 0..=1e6")]
    DiagnosticBusyTime(f64),
    #[error("external problem: {0}")]
    External(#[from] ExternalError),
}

impl ProblemSpec {
    /// Refuses a problem whose cost is beyond [`budget`], naming the limit.
    pub fn check_budget(&self) -> Result<(), ProblemError> {
        match self {
            ProblemSpec::Benchmark(_) => Ok(()),
            ProblemSpec::External(spec) => Ok(spec.validate()?),
            ProblemSpec::Diagnostic(d) => {
                if d.n_vars > budget::MAX_DIAGNOSTIC_VARS {
                    return Err(ProblemError::TooManyDiagnosticVariables(d.n_vars));
                }
                for time in [d.busy_us, d.wait_us] {
                    if !(time.is_finite() && (0.0..=budget::MAX_DIAGNOSTIC_BUSY_US).contains(&time)) {
                        return Err(ProblemError::DiagnosticBusyTime(time));
                    }
                }
                Ok(())
            }
            ProblemSpec::Suspension(spec) => {
                let sim = &spec.scenario.sim;
                let steps = sim.t_end_s / sim.dt_s;
                if !(steps.is_finite() && steps <= budget::MAX_STEPS) {
                    return Err(ProblemError::TooManySteps(steps));
                }
                let roads: Vec<&RoadProfile> = std::iter::once(&spec.scenario.road)
                    .chain(spec.robust.iter().flat_map(|r| r.roads.iter()))
                    .collect();
                if roads.len() > budget::MAX_ROADS {
                    return Err(ProblemError::TooManyRoads(roads.len()));
                }
                if steps * roads.len() as f64 > budget::MAX_TOTAL_STEPS {
                    return Err(ProblemError::TooManyTotalSteps(steps * roads.len() as f64));
                }
                for road in roads {
                    if road.left.len().max(road.right.len()) > budget::MAX_BUMPS {
                        return Err(ProblemError::TooManyBumps);
                    }
                    if let Some(r) = &road.random
                        && r.harmonics as f64 * 2.0 * steps > budget::MAX_HARMONIC_SAMPLES
                    {
                        return Err(ProblemError::TooManyHarmonics { harmonics: r.harmonics, steps });
                    }
                }
                if spec.objectives.len() > budget::MAX_OBJECTIVES || spec.constraints.len() > budget::MAX_OBJECTIVES {
                    return Err(ProblemError::TooManyObjectives);
                }
                Ok(())
            }
        }
    }

    /// What building the problem costs in memory, bytes, from its description alone (checked by a
    /// worker against its own budget before it builds anything): each road is sampled twice a
    /// step at every corner.
    pub fn memory_bytes(&self) -> f64 {
        const BASE: f64 = 64.0 * 1024.0;
        match self {
            ProblemSpec::Benchmark(_) => BASE,
            ProblemSpec::Diagnostic(d) => BASE + 16.0 * d.n_vars as f64,
            // Names (at most 64 bytes each) and bounds.
            ProblemSpec::External(spec) => {
                BASE + 96.0 * (spec.variables.len() + spec.objectives.len() + spec.constraints.len()) as f64
            }
            ProblemSpec::Suspension(spec) => {
                let sim = &spec.scenario.sim;
                let steps = (sim.t_end_s / sim.dt_s).max(0.0);
                let roads = 1 + spec.robust.as_ref().map_or(0, |r| r.roads.len());
                let per_road = (2.0 * steps + 2.0) * 8.0 * crate::vehicle::N_CORNERS as f64;
                BASE + roads as f64 * per_road
            }
        }
    }

    /// Builds a built-in problem (within the budget): roads sampled, design space made. An
    /// external problem needs its model: [`ProblemSpec::build_with`].
    pub fn build(&self) -> Result<Box<dyn Problem>, ProblemError> {
        self.build_with(&NoModels)
    }

    /// Builds the problem, an external one with the model registered under its name in `models`
    /// (refused when there is none, or its names differ); the built-in problems ignore `models`.
    pub fn build_with(&self, models: &dyn ModelSource) -> Result<Box<dyn Problem>, ProblemError> {
        self.check_budget()?;
        match self {
            ProblemSpec::Benchmark(b) => Ok(Box::new(*b)),
            ProblemSpec::External(spec) => Ok(Box::new(spec.build_with(models)?)),
            ProblemSpec::Suspension(spec) => {
                let SuspensionSpec { kind, scenario, design_space, objectives, constraints, robust } = spec.as_ref();
                check_integrator(*kind, scenario.sim.integrator)?;
                if objectives.is_empty() {
                    return Err(ProblemError::NoObjectives);
                }
                let comfort = objectives.iter().chain(constraints.iter().map(|c| &c.metric)).any(|m| m.needs_comfort());
                let prepare = |road: &RoadProfile| {
                    Scenario { road: road.clone(), ..scenario.clone() }.prepare().map(|p| p.with_comfort(comfort))
                };
                let extra = match robust {
                    Some(r) => r.roads.iter().map(prepare).collect::<Result<Vec<_>, _>>()?,
                    None => vec![],
                };
                Ok(Box::new(SuspensionProblem::new(
                    DesignSpace::new(*kind, design_space)?,
                    prepare(&scenario.road)?,
                    objectives.clone(),
                    constraints.clone(),
                    extra,
                    robust.as_ref().map(|r| r.aggregate).unwrap_or_default(),
                )?))
            }
            ProblemSpec::Diagnostic(d) => {
                if d.n_vars < 2 {
                    return Err(ProblemError::TooFewDiagnosticVariables);
                }
                Ok(Box::new(d.clone()))
            }
        }
    }
}
