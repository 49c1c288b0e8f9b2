//! NSGA-II's contracts: the properties of dominance, sorting, crowding and the operators; results
//! told in any order give the same run; failures and bad settings are handled, not fatal.

use proptest::prelude::*;

use common::problems::{Benchmark, Evaluation, Problem, Scores};
use coordinator::optimizer::operators::{PolynomialMutation, SimulatedBinaryCrossover};
use coordinator::optimizer::random::RandomStream;
use coordinator::optimizer::sorting::{
    constrained_dominates, constrained_ranks, crowding_distances, dominates, non_dominated_ranks, prune_by_crowding,
};
use coordinator::optimizer::{Nsga2, Nsga2Params};

fn points(max_len: usize, n_obj: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    // Small integer grids make ties and duplicates common, where sorting bugs live.
    prop::collection::vec(prop::collection::vec((0..8i32).prop_map(f64::from), n_obj), 1..max_len)
}

proptest! {
    #[test]
    fn dominance_is_a_strict_partial_order(a in prop::collection::vec(0.0..4.0f64, 3), b in prop::collection::vec(0.0..4.0f64, 3), c in prop::collection::vec(0.0..4.0f64, 3)) {
        prop_assert!(!dominates(&a, &a));
        prop_assert!(!(dominates(&a, &b) && dominates(&b, &a)));
        if dominates(&a, &b) && dominates(&b, &c) {
            prop_assert!(dominates(&a, &c));
        }
    }

    #[test]
    fn constrained_dominance_is_a_strict_partial_order(
        a in prop::collection::vec(0.0..4.0f64, 2), b in prop::collection::vec(0.0..4.0f64, 2), c in prop::collection::vec(0.0..4.0f64, 2),
        va in prop_oneof![Just(0.0), 0.0..2.0f64], vb in prop_oneof![Just(0.0), 0.0..2.0f64], vc in prop_oneof![Just(0.0), 0.0..2.0f64],
    ) {
        prop_assert!(!constrained_dominates(&a, va, &a, va));
        prop_assert!(!(constrained_dominates(&a, va, &b, vb) && constrained_dominates(&b, vb, &a, va)));
        if constrained_dominates(&a, va, &b, vb) && constrained_dominates(&b, vb, &c, vc) {
            prop_assert!(constrained_dominates(&a, va, &c, vc));
        }
    }

    #[test]
    fn fronts_partition_and_no_later_front_dominates_an_earlier_one(pts in points(60, 2), pts3 in points(40, 3), violations in prop::collection::vec(prop_oneof![3 => Just(0.0), 1 => (1..4i32).prop_map(f64::from)], 60)) {
        for set in [&pts, &pts3] {
            let rows: Vec<&[f64]> = set.iter().map(Vec::as_slice).collect();
            let v = &violations[..rows.len()];
            let ranks = constrained_ranks(&rows, v);
            prop_assert_eq!(ranks.len(), rows.len());
            let n_fronts = ranks.iter().max().unwrap() + 1;
            for r in 0..n_fronts {
                prop_assert!(ranks.contains(&r), "front {} is empty", r);
            }
            for i in 0..rows.len() {
                for j in 0..rows.len() {
                    if constrained_dominates(rows[i], v[i], rows[j], v[j]) {
                        prop_assert!(ranks[i] < ranks[j], "{:?} dominates {:?} but ranks {} >= {}", rows[i], rows[j], ranks[i], ranks[j]);
                    }
                }
                // every member of a later front is dominated by someone one front earlier
                if ranks[i] > 0 {
                    prop_assert!((0..rows.len()).any(|j| ranks[j] == ranks[i] - 1 && constrained_dominates(rows[j], v[j], rows[i], v[i])));
                }
            }
            let plain = non_dominated_ranks(&rows);
            prop_assert_eq!(plain.iter().filter(|&&r| r == 0).count() > 0, true);
        }
    }

    #[test]
    fn boundary_points_have_infinite_crowding(pts in points(40, 2)) {
        let rows: Vec<&[f64]> = pts.iter().map(Vec::as_slice).collect();
        let cd = crowding_distances(&rows);
        for obj in 0..2 {
            let lo = rows.iter().map(|p| p[obj]).fold(f64::INFINITY, f64::min);
            let hi = rows.iter().map(|p| p[obj]).fold(f64::NEG_INFINITY, f64::max);
            // at least one member at each extreme of each objective is a boundary point
            prop_assert!(rows.iter().zip(&cd).any(|(p, d)| p[obj] == lo && d.is_infinite()));
            prop_assert!(rows.iter().zip(&cd).any(|(p, d)| p[obj] == hi && d.is_infinite()));
        }
        prop_assert!(cd.iter().all(|d| *d >= 0.0));
        let keep = rows.len().div_ceil(2);
        let kept = prune_by_crowding(&rows, keep);
        prop_assert_eq!(kept.len(), keep);
    }

    #[test]
    fn children_stay_in_bounds(seed in any::<u64>(), eta_c in 0.0..40.0f64, eta_m in 0.0..40.0f64, a in prop::collection::vec(0.0..1.0f64, 5), b in prop::collection::vec(0.0..1.0f64, 5)) {
        let bounds = vec![(-1.0, 2.0), (0.0, 1e-9), (5.0, 6.0), (-3.0, -2.0), (0.0, 1.0)];
        let scale = |x: &[f64]| -> Vec<f64> { x.iter().zip(&bounds).map(|(u, (lo, hi))| lo + u * (hi - lo)).collect() };
        let (pa, pb) = (scale(&a), scale(&b));
        let mut rng = RandomStream::new(seed);
        let sbx = SimulatedBinaryCrossover { eta: eta_c, probability: 1.0, variable_probability: 1.0 };
        let pm = PolynomialMutation { eta: eta_m, probability: 1.0, variable_probability: Some(1.0) };
        let (mut c1, mut c2) = sbx.cross(&pa, &pb, &bounds, &mut rng);
        pm.mutate(&mut c1, &bounds, &mut rng);
        pm.mutate(&mut c2, &bounds, &mut rng);
        for child in [c1, c2] {
            for (v, (lo, hi)) in child.iter().zip(&bounds) {
                prop_assert!(v.is_finite() && lo <= v && v <= hi, "{} outside [{}, {}]", v, lo, hi);
            }
        }
    }
}

/// Runs a problem to the end, telling results in the order `order` gives for each batch of
/// candidates asked for (all generations in flight: several when pipelined).
fn run_with_order(problem: &dyn Problem, params: Nsga2Params, order: impl Fn(usize, u32) -> Vec<usize>) -> Nsga2 {
    let mut opt = Nsga2::new(params, problem.bounds(), 2, problem.constraint_names().len()).unwrap();
    while !opt.is_finished() {
        // Later generations complete before the oldest survive once it has.
        if opt.advance_ready() {
            continue;
        }
        let candidates = opt.ask();
        let xs: Vec<Vec<f64>> = candidates.iter().map(|c| c.x.clone()).collect();
        let results = problem.evaluate_batch(&xs);
        for i in order(candidates.len(), opt.generation()) {
            opt.tell(candidates[i].id, results[i].clone()).unwrap();
        }
    }
    opt
}

#[test]
fn a_pipelined_run_is_the_same_whatever_the_order_of_results_across_generations() {
    for pipeline in [1, 2, 4] {
        let params = Nsga2Params { pop_size: 24, generations: 20, seed: 3, pipeline, ..Nsga2Params::default() };
        let in_order = run_with_order(&Benchmark::Zdt1, params.clone(), |n, _| (0..n).collect());
        // Newest generation first: later generations complete before the oldest.
        let reversed = run_with_order(&Benchmark::Zdt1, params.clone(), |n, _| (0..n).rev().collect());
        let shuffled =
            run_with_order(&Benchmark::Zdt1, params.clone(), |n, g| RandomStream::new(g as u64 * 17).permutation(n));
        assert_eq!(in_order, reversed, "pipeline {pipeline}");
        assert_eq!(in_order, shuffled, "pipeline {pipeline}");
        assert_eq!(in_order.evaluations(), 24 * 20, "every generation evaluated once");
        let standard = run_with_order(&Benchmark::Zdt1, Nsga2Params { pipeline: 0, ..params }, |n, _| (0..n).collect());
        assert_ne!(in_order.population(), standard.population(), "pipeline {pipeline} breeds from older survivors");
    }
}

#[test]
fn a_pipelined_run_keeps_up_to_depth_plus_one_generations_in_flight_and_breeds_them_in_order() {
    let params = Nsga2Params { pop_size: 8, generations: 6, seed: 1, pipeline: 2, ..Nsga2Params::default() };
    let mut opt = Nsga2::new(params, Benchmark::Zdt1.bounds(), 2, 0).unwrap();
    let evaluate = |x: &[f64]| Benchmark::Zdt1.evaluate_batch(&[x.to_vec()]).remove(0);
    let mut seen = Vec::new();
    while !opt.is_finished() {
        let flying: Vec<u32> = opt.generations_in_flight().collect();
        seen.push(flying.clone());
        assert!(flying.len() <= 3 && flying.windows(2).all(|w| w[1] == w[0] + 1), "{flying:?}");
        // Results of the newest generation first, then the oldest's: survival waits for the oldest.
        let mut candidates = opt.ask();
        candidates.sort_by_key(|c| std::cmp::Reverse(c.id.generation));
        for c in candidates {
            opt.tell(c.id, evaluate(&c.x)).unwrap();
        }
        while opt.advance_ready() {}
    }
    assert_eq!(seen, vec![vec![1], vec![2, 3, 4], vec![5, 6]]);
}

#[test]
fn a_pipelined_run_checkpointed_mid_flight_continues_to_the_same_front() {
    let params = Nsga2Params { pop_size: 20, generations: 15, seed: 5, pipeline: 2, ..Nsga2Params::default() };
    let uninterrupted = run_with_order(&Benchmark::Zdt2, params.clone(), |n, _| (0..n).collect());
    let mut opt = Nsga2::new(params, Benchmark::Zdt2.bounds(), 2, 0).unwrap();
    let mut step = 0;
    while !opt.is_finished() {
        if opt.advance_ready() {
            continue;
        }
        let candidates = opt.ask();
        let results = Benchmark::Zdt2.evaluate_batch(&candidates.iter().map(|c| c.x.clone()).collect::<Vec<_>>());
        for (c, r) in candidates.iter().zip(results) {
            opt.tell(c.id, r).unwrap();
            step += 1;
            // Every 37 results (mid-generation, generations partly told), through bytes and back.
            if step % 37 == 0 {
                let config = bincode::config::standard();
                let bytes = bincode::serde::encode_to_vec(&opt, config).unwrap();
                opt = bincode::serde::decode_from_slice(&bytes, config).unwrap().0;
            }
        }
    }
    assert_eq!(opt, uninterrupted);
}

#[test]
fn a_pipeline_deeper_than_the_limit_is_refused_by_name() {
    let params = Nsga2Params { pipeline: coordinator::optimizer::MAX_PIPELINE + 1, ..Nsga2Params::default() };
    let e = Nsga2::new(params, Benchmark::Zdt1.bounds(), 2, 0).unwrap_err().to_string();
    assert!(e.contains("pipeline must be 0 (standard NSGA-II) to 8, got 9"), "{e}");
}

#[test]
fn results_told_in_any_order_give_the_same_run() {
    let params = Nsga2Params { pop_size: 40, generations: 30, seed: 7, ..Nsga2Params::default() };
    let in_order = run_with_order(&Benchmark::Osy, params.clone(), |n, _| (0..n).collect());
    let reversed = run_with_order(&Benchmark::Osy, params.clone(), |n, _| (0..n).rev().collect());
    let shuffled =
        run_with_order(&Benchmark::Osy, params.clone(), |n, g| RandomStream::new(g as u64 * 31).permutation(n));
    assert_eq!(in_order, reversed);
    assert_eq!(in_order, shuffled);
    let other_seed = run_with_order(&Benchmark::Osy, Nsga2Params { seed: 8, ..params }, |n, _| (0..n).collect());
    assert_ne!(in_order.population(), other_seed.population());
}

#[test]
fn tell_refuses_unknown_duplicate_and_stale_results() {
    let mut opt =
        Nsga2::new(Nsga2Params { pop_size: 4, generations: 2, ..Nsga2Params::default() }, vec![(0.0, 1.0); 2], 2, 0)
            .unwrap();
    let c = opt.ask();
    let ok: Evaluation = Ok(Scores { objectives: vec![0.0, 1.0], constraints: vec![] });
    assert!(opt.tell(c[0].id, ok.clone()).is_ok());
    assert!(opt.tell(c[0].id, ok.clone()).unwrap_err().to_string().contains("already has a result"));
    let mut unknown = c[0].id;
    unknown.index = 99;
    assert!(opt.tell(unknown, ok.clone()).unwrap_err().to_string().contains("does not exist"));
    for cand in &c[1..] {
        opt.tell(cand.id, ok.clone()).unwrap();
    }
    assert_eq!(opt.generation(), 2);
    assert!(opt.tell(c[1].id, ok).unwrap_err().to_string().contains("not of a generation being evaluated"));
}

/// A problem whose evaluations fail in every way they can: errors, NaN, infinity, wrong length.
struct Unreliable;

impl Problem for Unreliable {
    fn id(&self) -> String {
        "unreliable".into()
    }
    fn variable_names(&self) -> Vec<String> {
        vec!["x1".into(), "x2".into()]
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); 2]
    }
    fn objective_names(&self) -> Vec<String> {
        vec!["f1".into(), "f2".into()]
    }
    fn constraint_names(&self) -> Vec<String> {
        vec!["g1".into()]
    }
    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        xs.iter()
            .map(|x| {
                let f = vec![x[0], 1.0 - x[0] + x[1]];
                match (x[1] * 10.0) as u32 {
                    0 => Err("simulator crashed".into()),
                    1 => Ok(Scores { objectives: vec![f64::NAN, 1.0], constraints: vec![0.0] }),
                    2 => Ok(Scores { objectives: f, constraints: vec![f64::INFINITY] }),
                    3 => Ok(Scores { objectives: vec![1.0], constraints: vec![0.0] }),
                    _ => Ok(Scores { objectives: f, constraints: vec![x[1] - 0.9] }),
                }
            })
            .collect()
    }
}

#[test]
fn failed_evaluations_are_infeasible_counted_and_never_fatal() {
    let params = Nsga2Params { pop_size: 40, generations: 20, seed: 3, ..Nsga2Params::default() };
    let opt = run_with_order(&Unreliable, params, |n, _| (0..n).collect());
    assert!(opt.is_finished());
    let failures = opt.failures();
    let count = |needle: &str| failures.iter().filter(|(k, _)| k.contains(needle)).map(|(_, v)| v).sum::<u64>();
    assert!(count("simulator crashed") > 0, "{failures:?}");
    assert!(count("non-finite") > 0, "{failures:?}");
    assert!(count("expected 2 objectives") > 0, "{failures:?}");
    // the survivors are the real, feasible designs
    assert!(
        opt.front()
            .iter()
            .all(|p| p.failure.is_none() && p.is_feasible() && p.objectives.iter().all(|f| f.is_finite()))
    );
    assert!(!opt.front().is_empty());
}

#[test]
fn bad_settings_are_refused_naming_the_parameter() {
    let bounds = vec![(0.0, 1.0); 3];
    let refuse = |p: Nsga2Params, b: Vec<(f64, f64)>| Nsga2::new(p, b, 2, 0).unwrap_err().to_string();
    let d = Nsga2Params::default;
    assert!(refuse(Nsga2Params { pop_size: 3, ..d() }, bounds.clone()).contains("pop_size must be at least 4"));
    assert!(refuse(Nsga2Params { generations: 0, ..d() }, bounds.clone()).contains("generations"));
    let mut p = d();
    p.crossover.probability = 1.5;
    assert!(refuse(p, bounds.clone()).contains("crossover probability p_c"));
    let mut p = d();
    p.mutation.variable_probability = Some(-0.1);
    assert!(refuse(p, bounds.clone()).contains("mutation probability p_m"));
    let mut p = d();
    p.crossover.eta = -1.0;
    assert!(refuse(p, bounds.clone()).contains("eta_c"));
    let mut p = d();
    p.mutation.eta = f64::NAN;
    assert!(refuse(p, bounds.clone()).contains("eta_m"));
    assert!(
        refuse(d(), vec![(0.0, 1.0), (2.0, 2.0)]).contains("variable 1: lower bound 2 must be below upper bound 2")
    );
}

#[test]
fn the_evaluation_budget_counts_the_initial_population_as_generation_one() {
    let run = |generations, max_evaluations| {
        let p = Nsga2Params { pop_size: 10, generations, max_evaluations, ..Nsga2Params::default() };
        run_with_order(&Benchmark::Zdt1, p, |n, _| (0..n).collect()).evaluations()
    };
    assert_eq!(run(250, None), 2_500);
    assert_eq!(run(1, None), 10);
    assert_eq!(run(250, Some(95)), 90);
}
