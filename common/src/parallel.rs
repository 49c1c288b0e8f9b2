//! Evaluating a batch of designs on several threads: the one engine behind `--direct` and every
//! worker. The batch is split into contiguous chunks of whole SIMD lane groups, one per thread, so
//! every thread's simulator batches are full; results come back in the batch's order. A chunk
//! whose evaluation panics fails only its own designs, each with a reason; a batch small enough
//! for one chunk runs on the calling thread under the same guard.

use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::problems::{Evaluation, Problem};
use crate::simulate::LANES;

/// The reason a design of a panicking chunk fails with.
pub const PANICKED: &str = "the evaluation panicked";

/// Evaluates `xs` on up to `threads` threads (at least one), on this thread when one suffices.
pub fn evaluate_in_parallel<P: Problem + ?Sized>(problem: &P, xs: &[Vec<f64>], threads: usize) -> Vec<Evaluation> {
    let chunk = xs.len().div_ceil(threads.max(1)).div_ceil(LANES).max(1) * LANES;
    if chunk >= xs.len() {
        return guarded(problem, xs);
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = xs.chunks(chunk).map(|part| scope.spawn(move || guarded(problem, part))).collect();
        handles
            .into_iter()
            .zip(xs.chunks(chunk))
            .flat_map(|(handle, part)| handle.join().unwrap_or_else(|_| failed(part.len())))
            .collect()
    })
}

/// `problem`'s evaluation of `xs`, or every design failed if it panics (or returns a result count
/// that is not the batch's).
fn guarded<P: Problem + ?Sized>(problem: &P, xs: &[Vec<f64>]) -> Vec<Evaluation> {
    // Nothing observed after a panic: the problem's batch is thrown away whole.
    match catch_unwind(AssertUnwindSafe(|| problem.evaluate_batch(xs))) {
        Ok(results) if results.len() == xs.len() => results,
        Ok(results) => vec![Err(format!("{} results for {} designs", results.len(), xs.len())); xs.len()],
        Err(_) => failed(xs.len()),
    }
}

fn failed(n: usize) -> Vec<Evaluation> {
    vec![Err(PANICKED.to_string()); n]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problems::{Benchmark, Scores};

    /// Panics on designs whose first variable is negative.
    struct Fragile;

    impl Problem for Fragile {
        fn id(&self) -> String {
            "fragile".into()
        }
        fn variable_names(&self) -> Vec<String> {
            vec!["x".into()]
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            vec![(-1.0, 1.0)]
        }
        fn objective_names(&self) -> Vec<String> {
            vec!["f".into()]
        }
        fn constraint_names(&self) -> Vec<String> {
            vec![]
        }
        fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
            xs.iter()
                .map(|x| {
                    assert!(x[0] >= 0.0, "negative");
                    Ok(Scores { objectives: vec![x[0]], constraints: vec![] })
                })
                .collect()
        }
    }

    #[test]
    fn results_keep_the_batch_order_whatever_the_threads() {
        let xs: Vec<Vec<f64>> = (0..37).map(|i| (0..30).map(|j| ((i * 7 + j) % 11) as f64 / 11.0).collect()).collect();
        let one = evaluate_in_parallel(&Benchmark::Zdt1, &xs, 1);
        for threads in [2, 3, 8, 64] {
            assert_eq!(evaluate_in_parallel(&Benchmark::Zdt1, &xs, threads), one, "{threads} threads");
        }
    }

    #[test]
    fn a_panicking_chunk_fails_only_its_own_designs() {
        // Two chunks of 8: the panic is in the second.
        let xs: Vec<Vec<f64>> = (0..16).map(|i| vec![if i == 12 { -0.5 } else { 0.5 }]).collect();
        let results = evaluate_in_parallel(&Fragile, &xs, 2);
        assert_eq!(results.len(), 16);
        assert!(results[..8].iter().all(|r| r.is_ok()));
        assert!(results[8..].iter().all(|r| r.as_ref().is_err_and(|e| e.contains("panicked"))));
    }

    #[test]
    fn a_panic_in_a_batch_of_one_chunk_fails_its_designs_and_returns() {
        // Three designs on one thread, and on eight: both one chunk, on the calling thread.
        let xs = vec![vec![0.5], vec![-0.5], vec![0.25]];
        for threads in [1, 8] {
            let results = evaluate_in_parallel(&Fragile, &xs, threads);
            assert_eq!(results, vec![Err(PANICKED.to_string()); 3], "{threads} threads");
        }
        let fine = evaluate_in_parallel(&Fragile, &[vec![0.5]], 1);
        assert_eq!(fine, vec![Ok(Scores { objectives: vec![0.5], constraints: vec![] })]);
    }
}
