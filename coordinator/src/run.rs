//! The run loop: ask the optimizer, evaluate, tell, record the history; what a run leaves behind.
//! (Its files are written by [`crate::report::files`].)

use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use common::problems::Problem;

use crate::evaluator::Evaluator;
use crate::indicators::{NORMALISED_REFERENCE, hypervolume, normalise};
use crate::optimizer::{Candidate, Individual, Nsga2, Nsga2Params};

/// One line of `history.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    pub generation: u32,
    pub evaluations: u64,
    /// Hypervolume of the feasible non-dominated set in normalised objectives (reference 1.1).
    pub hypervolume: f64,
    pub n_feasible: usize,
    pub elapsed_s: f64,
}

/// How objectives are normalised for the hypervolume: the problem's own, or (when it has none)
/// the ideal and nadir of the first generation's feasible designs, fixed for the whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HvNormalisation {
    pub ideal: Vec<f64>,
    pub nadir: Vec<f64>,
}

impl HvNormalisation {
    fn from_population(population: &[Individual]) -> Option<Self> {
        let feasible: Vec<&Individual> = population.iter().filter(|p| p.is_feasible()).collect();
        let n_obj = feasible.first()?.objectives.len();
        let ideal: Vec<f64> =
            (0..n_obj).map(|k| feasible.iter().map(|p| p.objectives[k]).fold(f64::INFINITY, f64::min)).collect();
        let nadir: Vec<f64> = (0..n_obj)
            .map(|k| {
                let hi = feasible.iter().map(|p| p.objectives[k]).fold(f64::NEG_INFINITY, f64::max);
                if hi > ideal[k] { hi } else { ideal[k] + 1.0 }
            })
            .collect();
        Some(Self { ideal, nadir })
    }

    pub fn hypervolume(&self, front: &[Vec<f64>]) -> f64 {
        let reference = vec![NORMALISED_REFERENCE; self.ideal.len()];
        hypervolume(&normalise(front, &self.ideal, &self.nadir), &reference)
    }
}

/// The state of a run between generations: everything needed to continue it exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub optimizer: Nsga2,
    pub history: Vec<HistoryRow>,
    pub normalisation: Option<HvNormalisation>,
    /// Wall time spent before a resume, s.
    pub elapsed_before_s: f64,
}

impl RunState {
    pub fn new(problem: &dyn Problem, params: Nsga2Params) -> Result<Self> {
        let optimizer =
            Nsga2::new(params, problem.bounds(), problem.objective_names().len(), problem.constraint_names().len())?;
        let normalisation = problem.normalisation().map(|(ideal, nadir)| HvNormalisation { ideal, nadir });
        Ok(Self { optimizer, history: Vec::new(), normalisation, elapsed_before_s: 0.0 })
    }
}

/// Hands the evaluator the candidates of generations made since the last call.
fn submit_new(optimizer: &Nsga2, evaluator: &mut dyn Evaluator, submitted: &mut u32) -> Result<()> {
    // Called once per result: asking (which copies every candidate in flight) waits for news.
    if optimizer.generations_in_flight().all(|g| g <= *submitted) {
        return Ok(());
    }
    let oldest = optimizer.generation();
    let candidates = optimizer.ask();
    for generation in optimizer.generations_in_flight().filter(|g| *g > *submitted).collect::<Vec<_>>() {
        let of_generation: Vec<Candidate> =
            candidates.iter().filter(|c| c.id.generation == generation).cloned().collect();
        if !of_generation.is_empty() {
            evaluator.submit(generation, &of_generation, oldest)?;
        }
        *submitted = generation;
    }
    Ok(())
}

/// The history row of a generation that just survived. Its evaluations count that generation
/// and those before it (not the later ones a pipelined run has partly evaluated), so the history
/// is the same whatever the order results came in.
fn record_generation(state: &mut RunState, generation: u32, start: Instant) {
    if state.normalisation.is_none() {
        state.normalisation = HvNormalisation::from_population(state.optimizer.population());
    }
    let front: Vec<Vec<f64>> = state.optimizer.front().iter().map(|p| p.objectives.clone()).collect();
    let row = HistoryRow {
        generation,
        evaluations: generation as u64 * state.optimizer.params().pop_size as u64,
        hypervolume: state.normalisation.as_ref().map_or(0.0, |n| n.hypervolume(&front)),
        n_feasible: state.optimizer.population().iter().filter(|p| p.is_feasible()).count(),
        elapsed_s: state.elapsed_before_s + start.elapsed().as_secs_f64(),
    };
    state.history.push(row);
}

/// What a finished (or stopped) run leaves behind.
pub struct RunOutcome {
    pub optimizer: Nsga2,
    pub history: Vec<HistoryRow>,
    pub normalisation: Option<HvNormalisation>,
    /// What the evaluator counted (the bus's leases, late and duplicate results, refusals).
    pub transport: Option<serde_json::Value>,
    /// True when the run was stopped before its last generation.
    pub stopped: bool,
}

impl RunOutcome {
    /// Objective vectors of the final non-dominated feasible set.
    pub fn front_objectives(&self) -> Vec<Vec<f64>> {
        self.optimizer.front().iter().map(|p| p.objectives.clone()).collect()
    }
}

/// Runs NSGA-II on `problem` to the end, calling `progress` after every generation.
pub fn optimise(
    problem: &dyn Problem,
    params: Nsga2Params,
    evaluator: &mut dyn Evaluator,
    progress: &mut dyn FnMut(&HistoryRow),
) -> Result<RunOutcome> {
    let state = RunState::new(problem, params)?;
    optimise_from(state, evaluator, &mut |s, _| {
        progress(s.history.last().expect("a generation was recorded"));
        Ok(true)
    })
}

/// Runs from `state` until the last generation, or until `after_generation` returns false
/// (it sees the state and the evaluator after every generation: for progress, status,
/// checkpoints and stopping).
pub fn optimise_from(
    mut state: RunState,
    evaluator: &mut dyn Evaluator,
    after_generation: &mut dyn FnMut(&RunState, &dyn Evaluator) -> Result<bool>,
) -> Result<RunOutcome> {
    let start = Instant::now();
    let mut stopped = false;
    // The newest generation handed to the evaluator (none after a resume: all again).
    let mut submitted = 0;
    while !state.optimizer.is_finished() {
        // Survival runs in generation order: a later generation complete before the oldest (or
        // one restored complete from a checkpoint) survives once the oldest has.
        let oldest = state.optimizer.generation();
        let survived = if state.optimizer.advance_ready() {
            true
        } else {
            submit_new(&state.optimizer, evaluator, &mut submitted)?;
            let (id, evaluation) = evaluator.next_result()?;
            state
                .optimizer
                .tell(id, evaluation)
                .map_err(|e| anyhow::anyhow!("the evaluator returned a result the optimizer refused: {e}"))?
        };
        if survived {
            record_generation(&mut state, oldest, start);
            if !after_generation(&state, &*evaluator)? && !state.optimizer.is_finished() {
                stopped = true;
                break;
            }
        }
    }
    evaluator.finish();
    let transport = evaluator.report();
    let RunState { optimizer, history, normalisation, .. } = state;
    Ok(RunOutcome { optimizer, history, normalisation, transport, stopped })
}
