//! NSGA-II quality against pymoo 0.6.2's measured numbers (optimizers.md, section 3.2):
//! pop 100, 250 generations (25,000 evaluations), hypervolume of the final feasible front divided
//! by that of the dense true front, with the note's normalisations and reference point 1.1.

use common::problems::{Benchmark, Problem};
use coordinator::evaluator::DirectEvaluator;
use coordinator::indicators::igd;
use coordinator::optimizer::Nsga2Params;
use coordinator::run::{HvNormalisation, optimise};

/// Final-front HV / true-front HV for one seed, and the IGD in raw objectives.
fn run(problem: Benchmark, seed: u64) -> (f64, f64) {
    let params = Nsga2Params { pop_size: 100, generations: 250, seed, ..Nsga2Params::default() };
    let outcome =
        optimise(&problem, params, &mut DirectEvaluator::new(std::sync::Arc::new(problem), 1), &mut |_| {}).unwrap();
    assert_eq!(outcome.optimizer.evaluations(), 25_000);
    let (ideal, nadir) = problem.normalisation().unwrap();
    let norm = HvNormalisation { ideal, nadir };
    let true_front = problem.pareto_front().unwrap();
    let front = outcome.front_objectives();
    (norm.hypervolume(&front) / norm.hypervolume(&true_front), igd(&front, &true_front))
}

fn mean_ratio(problem: Benchmark, seeds: std::ops::RangeInclusive<u64>) -> f64 {
    let ratios: Vec<f64> = seeds.map(|s| run(problem, s).0).collect();
    eprintln!("{}: HV/HV* per seed {ratios:?}", problem.name());
    ratios.iter().sum::<f64>() / ratios.len() as f64
}

#[test]
fn matches_or_beats_pymoo_on_zdt1_zdt2_zdt3_and_bnh() {
    for (problem, pymoo) in
        [(Benchmark::Zdt1, 0.9921), (Benchmark::Zdt2, 0.9870), (Benchmark::Zdt3, 0.9953), (Benchmark::Bnh, 0.9945)]
    {
        let ours = mean_ratio(problem, 1..=5);
        assert!(ours >= pymoo, "{}: mean HV/HV* {ours:.5} < pymoo's {pymoo}", problem.name());
    }
}

/// OSY is bimodal for NSGA-II: a run either keeps the x5 = 5 branch of the front or loses it.
/// pymoo 0.6.2's 0.9936 is its mean over seeds 1-5, which all happened to keep it; over seeds
/// 1-20, measured here with pymoo 0.6.2 and the same scoring, its mean is 0.9624 (median 0.9851).
/// A 5-seed mean only says which side five coin flips fell on, so this compares 20 seeds.
#[test]
fn beats_pymoo_on_osy_over_twenty_seeds() {
    let ours = mean_ratio(Benchmark::Osy, 1..=20);
    assert!(ours >= 0.9624, "OSY: mean HV/HV* over 20 seeds {ours:.5} < pymoo's 0.9624");
}

#[test]
fn igd_on_zdt_is_at_pymoo_level() {
    // pymoo: IGD 0.00467 (ZDT1), 0.00483 (ZDT2), 0.00506 (ZDT3) against 100-point fronts; ours is
    // measured against the dense front, which can only lower it.
    for (problem, pymoo) in [(Benchmark::Zdt1, 0.00467), (Benchmark::Zdt2, 0.00483), (Benchmark::Zdt3, 0.00506)] {
        let igds: Vec<f64> = (1..=5).map(|s| run(problem, s).1).collect();
        let mean = igds.iter().sum::<f64>() / 5.0;
        assert!(mean <= 1.1 * pymoo, "{}: IGD {mean} vs pymoo {pymoo}", problem.name());
    }
}

#[test]
fn zdt4_and_zdt6_converge_to_their_fronts() {
    // No pymoo bar in the note; a converged run is within a few per cent of the true front.
    for problem in [Benchmark::Zdt4, Benchmark::Zdt6] {
        let ratio = mean_ratio(problem, 1..=3);
        assert!(ratio > 0.95, "{}: HV/HV* {ratio}", problem.name());
    }
}
