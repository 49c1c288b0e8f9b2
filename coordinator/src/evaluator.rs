//! The evaluator seam: how a generation's candidates get their results. The run loop does not know
//! whether they are computed on this machine's threads or by workers across the bus.

use anyhow::Result;

use common::problems::{Evaluation, Problem};

use crate::optimizer::{Candidate, CandidateId};

/// Evaluates candidates of one generation, reporting each result as it is known, in any order.
pub trait Evaluator {
    fn evaluate(
        &mut self,
        problem: &dyn Problem,
        candidates: &[Candidate],
        report: &mut dyn FnMut(CandidateId, Evaluation),
    ) -> Result<()>;

    /// A line saying where evaluation happens (for logs and reports).
    fn describe(&self) -> String;
}

/// Evaluates on this process's threads: the batch is split into contiguous chunks, one per thread.
pub struct InProcessEvaluator {
    threads: usize,
}

impl InProcessEvaluator {
    /// `threads = 0` means one per available core.
    pub fn new(threads: usize) -> Self {
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        Self { threads }
    }
}

impl Evaluator for InProcessEvaluator {
    fn evaluate(
        &mut self,
        problem: &dyn Problem,
        candidates: &[Candidate],
        report: &mut dyn FnMut(CandidateId, Evaluation),
    ) -> Result<()> {
        // Chunks of whole SIMD lane groups keep every thread's simulator batches full.
        let lanes = common::simulate::LANES;
        let chunk = candidates
            .len()
            .div_ceil(self.threads)
            .div_ceil(lanes)
            .max(1)
            * lanes;
        let results: Vec<Vec<Evaluation>> = std::thread::scope(|scope| {
            let handles: Vec<_> = candidates
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(move || {
                        let xs: Vec<Vec<f64>> = part.iter().map(|c| c.x.clone()).collect();
                        problem.evaluate_batch(&xs)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| vec![Err("the evaluation panicked".to_string()); chunk])
                })
                .collect()
        });
        for (c, r) in candidates.iter().zip(results.into_iter().flatten()) {
            report(c.id, r);
        }
        Ok(())
    }

    fn describe(&self) -> String {
        format!("in-process, {} thread(s)", self.threads)
    }
}
