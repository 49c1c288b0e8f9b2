//! `coordinator bench --part pipeline`: what breeding generations ahead (`--pipeline N`) costs in
//! quality at equal evaluations. Each problem runs with five seeds in the default mode and
//! pipelined, on this process's threads (the front does not depend on where evaluation happens);
//! the table gives the mean hypervolume of the pipelined final fronts as a fraction of the
//! default mode's, and the worst seed's ratio.

use std::sync::Arc;

use anyhow::Result;

use common::problems::{Benchmark, Problem, ProblemSpec};

use coordinator::evaluator::DirectEvaluator;
use coordinator::indicators::{NORMALISED_REFERENCE, hypervolume, normalise};
use coordinator::optimizer::Nsga2Params;
use coordinator::run::optimise;

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
const PIPELINES: [usize; 3] = [1, 2, 4];

/// A problem of the table: its spec, population and generations.
struct Case {
    name: &'static str,
    spec: ProblemSpec,
    pop_size: usize,
    generations: usize,
}

fn cases() -> Vec<Case> {
    // The budget of the README's quality table (pop 100, 250 generations).
    let benchmark = |name, b| Case { name, spec: ProblemSpec::Benchmark(b), pop_size: 100, generations: 250 };
    vec![
        benchmark("ZDT1", Benchmark::Zdt1),
        benchmark("ZDT2", Benchmark::Zdt2),
        benchmark("ZDT3", Benchmark::Zdt3),
        benchmark("BNH", Benchmark::Bnh),
        Case { name: "passive suspension", spec: super::bench::paper_passive(), pop_size: 100, generations: 50 },
    ]
}

/// The final feasible front of one run.
fn front(
    problem: &Arc<dyn Problem>,
    pop_size: usize,
    generations: usize,
    seed: u64,
    pipeline: usize,
) -> Result<Vec<Vec<f64>>> {
    let params = Nsga2Params { pop_size, generations, seed, pipeline, ..Nsga2Params::default() };
    let mut evaluator = DirectEvaluator::new(problem.clone(), 0);
    Ok(optimise(problem.as_ref(), params, &mut evaluator, &mut |_| {})?.front_objectives())
}

pub(super) fn bench_pipeline() -> Result<()> {
    println!(
        "pipeline quality: hypervolume of the final front with --pipeline N as a fraction of the default mode's, \
         same evaluations: mean over seeds {SEEDS:?} (worst seed)"
    );
    let header: Vec<String> = PIPELINES.iter().map(|p| format!("--pipeline {p}")).collect();
    println!("| problem | evaluations | {} |", header.join(" | "));
    println!("|---|---|{}", "---|".repeat(PIPELINES.len()));
    for case in cases() {
        let problem: Arc<dyn Problem> = Arc::from(case.spec.build()?);
        // Every front of the case, the default mode's first for each seed.
        let mut fronts: Vec<Vec<Vec<Vec<f64>>>> = Vec::new();
        for &seed in &SEEDS {
            let mut of_seed = vec![front(&problem, case.pop_size, case.generations, seed, 0)?];
            for &p in &PIPELINES {
                of_seed.push(front(&problem, case.pop_size, case.generations, seed, p)?);
            }
            fronts.push(of_seed);
        }
        // One normalisation for all runs of a case: the problem's own, else the range of every
        // front found.
        let (ideal, nadir) = problem.normalisation().unwrap_or_else(|| {
            let all: Vec<&Vec<f64>> = fronts.iter().flatten().flatten().collect();
            let n = all.first().map_or(0, |p| p.len());
            let lo = (0..n).map(|k| all.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min)).collect();
            let hi = (0..n).map(|k| all.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max)).collect();
            (lo, hi)
        });
        let reference = vec![NORMALISED_REFERENCE; ideal.len()];
        let hv = |f: &[Vec<f64>]| hypervolume(&normalise(f, &ideal, &nadir), &reference);
        let mut cells = Vec::new();
        for m in 1..=PIPELINES.len() {
            let (pipelined, standard): (Vec<f64>, Vec<f64>) =
                fronts.iter().map(|of_seed| (hv(&of_seed[m]), hv(&of_seed[0]))).unzip();
            let mean = pipelined.iter().sum::<f64>() / standard.iter().sum::<f64>().max(1e-300);
            let worst = pipelined.iter().zip(&standard).map(|(p, s)| p / s.max(1e-300)).fold(f64::INFINITY, f64::min);
            cells.push(format!("{mean:.4} ({worst:.4})"));
        }
        println!("| {} | {} | {} |", case.name, case.pop_size * case.generations, cells.join(" | "));
    }
    Ok(())
}
