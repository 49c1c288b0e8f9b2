//! Optimisation problems a worker can evaluate: the suspension, and the standard benchmarks
//! (ZDT1-4, ZDT6, BNH, OSY) with their analytic Pareto fronts.
//!
//! A problem evaluates a batch of design vectors and returns, for each, objectives to minimise and
//! constraints `g <= 0`, or the reason it could not be evaluated.
//!
//! # Layout
//! - this module: the [`Problem`] trait and what it returns.
//! - [`benchmarks`]: ZDT1-4, ZDT6, BNH, OSY and their true fronts.
//! - [`suspension`]: the paper's problem, on one road or several (robust design).
//! - [`diagnostic`]: a cheap problem for testing deployments.
//! - [`spec`]: a problem as data (what workers rebuild), its cost budget, and building it.
//! - [`external`]: a problem defined by its interface (names, bounds), evaluated by a model
//!   registered under its name (an external program, a Python function).

pub mod benchmarks;
pub mod diagnostic;
pub mod external;
pub mod spec;
pub mod suspension;

use serde::{Deserialize, Serialize};

pub use benchmarks::Benchmark;
pub use diagnostic::Diagnostic;
pub use external::{ExternalSpec, ExternalVariable, Model, ModelSource, NoModels};
pub use spec::{ProblemError, ProblemSpec, SuspensionSpec, budget};
pub use suspension::{Aggregate, Robust, SuspensionProblem};

/// Objectives and constraint values of one design.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub objectives: Vec<f64>,
    pub constraints: Vec<f64>,
}

/// The outcome of evaluating one design.
pub type Evaluation = Result<Scores, String>;

/// A design to evaluate and where it comes from (an external model is told, as DAKOTA tells its
/// analysis driver the evaluation's id).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate<'a> {
    pub generation: u32,
    pub index: u32,
    pub x: &'a [f64],
}

/// A problem to minimise.
pub trait Problem: Send + Sync {
    /// Short identifier (`zdt1`, `suspension-passive`).
    fn id(&self) -> String;
    fn variable_names(&self) -> Vec<String>;
    /// (lower, upper) per variable.
    fn bounds(&self) -> Vec<(f64, f64)>;
    fn objective_names(&self) -> Vec<String>;
    fn constraint_names(&self) -> Vec<String>;
    /// Evaluates many designs; results in the same order.
    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation>;
    /// Evaluates candidates on up to `threads` threads; results in the same order. By default the
    /// batch engine of [`crate::parallel`] over their vectors; a problem that schedules its own
    /// evaluations (an external model) takes the whole batch.
    fn evaluate_candidates(&self, candidates: &[Candidate<'_>], threads: usize) -> Vec<Evaluation> {
        let xs: Vec<Vec<f64>> = candidates.iter().map(|c| c.x.to_vec()).collect();
        crate::parallel::evaluate_in_parallel(self, &xs, threads)
    }
    /// How to normalise objectives for the hypervolume: (ideal, nadir); the reference point is
    /// 1.1 in every normalised objective. `None` when not known in advance.
    fn normalisation(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        None
    }
    /// A dense sample of the true Pareto front, if known.
    fn pareto_front(&self) -> Option<Vec<Vec<f64>>> {
        None
    }
}

/// Checks a design vector's length and finiteness before a problem sees it.
pub(crate) fn check_vector(x: &[f64], n: usize) -> Result<(), String> {
    if x.len() != n {
        return Err(format!("expected {n} variables, got {}", x.len()));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(format!("variable {i} is {}", x[i]));
    }
    Ok(())
}

/// Scores from plain values, refusing non-finite results.
pub(crate) fn finite_scores(objectives: Vec<f64>, constraints: Vec<f64>) -> Evaluation {
    if objectives.iter().chain(&constraints).all(|v| v.is_finite()) {
        Ok(Scores { objectives, constraints })
    } else {
        Err("evaluation produced a non-finite value".into())
    }
}
