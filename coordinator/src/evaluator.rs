//! The evaluator seam: how a generation's candidates get their results. The run loop does not know
//! whether they are computed on this machine's threads ([`DirectEvaluator`], `--direct`) or by
//! workers across the bus ([`crate::bus::ZenohEvaluator`]).

use std::collections::VecDeque;
use std::sync::Arc;

use anyhow::Result;

use common::problems::{Evaluation, Problem};

use crate::optimizer::{Candidate, CandidateId};

/// Evaluates candidates handed out a generation at a time (several at once when the run is
/// pipelined); results come back one at a time, in any order.
pub trait Evaluator {
    /// Hands out candidates of `generation` to evaluate. Results of generations before `oldest`
    /// are no longer wanted (they survived): whatever is still out for them can be dropped.
    fn submit(&mut self, generation: u32, candidates: &[Candidate], oldest: u32) -> Result<()>;

    /// Waits for the result of a candidate handed out and not yet returned.
    fn next_result(&mut self) -> Result<(CandidateId, Evaluation)>;

    /// Evaluates candidates of one generation, reporting each result as it is known.
    fn evaluate(&mut self, candidates: &[Candidate], report: &mut dyn FnMut(CandidateId, Evaluation)) -> Result<()> {
        let Some(first) = candidates.first() else { return Ok(()) };
        let generation = first.id.generation;
        anyhow::ensure!(
            candidates.iter().all(|c| c.id.generation == generation),
            "candidates of several generations in one batch"
        );
        self.submit(generation, candidates, generation)?;
        for _ in candidates {
            let (id, evaluation) = self.next_result()?;
            report(id, evaluation);
        }
        Ok(())
    }

    /// A line saying where evaluation happens (for logs and reports).
    fn describe(&self) -> String;

    /// The run is over: let anything serving it know.
    fn finish(&mut self) {}

    /// Workers serving the run, where that is a meaningful number.
    fn workers(&self) -> Option<usize> {
        None
    }

    /// Makes the run's progress visible to others (the bus publishes it on the run's status key).
    fn publish_status(&self, _status: &serde_json::Value) {}

    /// Makes the run's current front visible to others (the bus: on the run's front key).
    fn publish_front(&self, _front: &serde_json::Value) {}

    /// What the evaluator counted during the run (for `front.json`), if anything.
    fn report(&self) -> Option<serde_json::Value> {
        None
    }
}

/// Evaluates on this process's threads, with the engine the workers use
/// ([`Problem::evaluate_candidates`], by default `common::parallel::evaluate_in_parallel`). Batches too cheap to be worth a thread (benchmark problems) stay on
/// the calling thread.
pub struct DirectEvaluator {
    problem: Arc<dyn Problem>,
    threads: usize,
    /// Smoothed wall time of one evaluation, s (None until measured).
    seconds_per_evaluation: Option<f64>,
    /// Results computed and not yet taken.
    ready: VecDeque<(CandidateId, Evaluation)>,
}

/// Below this much work per extra thread, starting the thread costs more than it saves.
const MIN_SECONDS_PER_THREAD: f64 = 200e-6;

impl DirectEvaluator {
    /// `threads = 0` means one per available core.
    pub fn new(problem: Arc<dyn Problem>, threads: usize) -> Self {
        let threads = if threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { threads };
        Self { problem, threads, seconds_per_evaluation: None, ready: VecDeque::new() }
    }

    /// Threads worth using for `n` evaluations, from the measured cost of earlier ones.
    fn threads_for(&self, n: usize) -> usize {
        match self.seconds_per_evaluation {
            None => self.threads.min(n.max(1)),
            Some(t) => ((n as f64 * t / MIN_SECONDS_PER_THREAD) as usize).clamp(1, self.threads),
        }
    }
}

impl Evaluator for DirectEvaluator {
    fn submit(&mut self, _generation: u32, candidates: &[Candidate], _oldest: u32) -> Result<()> {
        let start = std::time::Instant::now();
        let threads = self.threads_for(candidates.len());
        let designs: Vec<common::problems::Candidate<'_>> = candidates
            .iter()
            .map(|c| common::problems::Candidate { generation: c.id.generation, index: c.id.index, x: &c.x })
            .collect();
        let results = self.problem.evaluate_candidates(&designs, threads);
        if !candidates.is_empty() {
            let per_evaluation = start.elapsed().as_secs_f64() * threads as f64 / candidates.len() as f64;
            self.seconds_per_evaluation =
                Some(self.seconds_per_evaluation.map_or(per_evaluation, |t| 0.7 * t + 0.3 * per_evaluation));
        }
        self.ready.extend(candidates.iter().map(|c| c.id).zip(results));
        Ok(())
    }

    fn next_result(&mut self) -> Result<(CandidateId, Evaluation)> {
        self.ready.pop_front().ok_or_else(|| anyhow::anyhow!("a result was awaited but no candidate is out"))
    }

    fn describe(&self) -> String {
        format!("direct, {} thread(s)", self.threads)
    }
}
