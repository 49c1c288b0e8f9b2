//! NSGA-II (Deb, Pratap, Agarwal, Meyarivan 2002) as a pure ask/tell state machine: no I/O, no
//! async, no transport. All randomness is drawn from one seeded stream when candidates are asked
//! for, and results are put back by candidate id, so the arrival order of results cannot change a
//! run.

pub mod indicators;
pub mod operators;
pub mod random;
pub mod sorting;

use std::collections::{BTreeMap, HashSet, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use serde::{Deserialize, Serialize};

use common::problems::Evaluation;
use operators::{PolynomialMutation, SimulatedBinaryCrossover};
use random::RandomStream;
use sorting::{constrained_dominates, constrained_ranks, crowding_distances};

/// Settings of a run; see [`Nsga2Params::validate`] for what is refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Nsga2Params {
    /// Population size N (and offspring per generation).
    pub pop_size: usize,
    /// Generations, counting the initial population as generation 1 (pymoo's convention):
    /// `pop 100, generations 250` is 25,000 evaluations.
    pub generations: usize,
    /// Optional cap on evaluations: no generation is started that would exceed it.
    pub max_evaluations: Option<u64>,
    pub seed: u64,
    pub crossover: SimulatedBinaryCrossover,
    pub mutation: PolynomialMutation,
    /// Re-draw offspring identical to a parent or to another offspring (pymoo's default).
    pub eliminate_duplicates: bool,
    /// Generations bred ahead (0 = standard NSGA-II): the offspring of generation g + 1 are bred
    /// from the survivors of generation g - `pipeline`, so up to `pipeline + 1` generations are
    /// evaluated at once and workers never wait at a generation's end. Survival stays in order,
    /// so the run is as deterministic as the standard one.
    pub pipeline: usize,
}

/// The deepest pipeline allowed: more only breeds from older survivors for no gain in speed.
pub const MAX_PIPELINE: usize = 8;

impl Default for Nsga2Params {
    fn default() -> Self {
        Self {
            pop_size: 100,
            generations: 250,
            max_evaluations: None,
            seed: 1,
            crossover: SimulatedBinaryCrossover::default(),
            mutation: PolynomialMutation::default(),
            eliminate_duplicates: true,
            pipeline: 0,
        }
    }
}

impl Nsga2Params {
    /// Refuses settings NSGA-II cannot run with, naming the setting.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if self.pop_size < 4 {
            return Err(SettingsError::PopulationTooSmall(self.pop_size));
        }
        if self.generations == 0 {
            return Err(SettingsError::NoGenerations);
        }
        if self.max_evaluations.is_some_and(|m| m < self.pop_size as u64) {
            return Err(SettingsError::BudgetBelowPopulation);
        }
        if self.pipeline > MAX_PIPELINE {
            return Err(SettingsError::PipelineTooDeep(self.pipeline));
        }
        let probabilities = [
            ("crossover probability p_c", Some(self.crossover.probability)),
            ("crossover variable probability", Some(self.crossover.variable_probability)),
            ("mutation probability per offspring", Some(self.mutation.probability)),
            ("mutation probability p_m", self.mutation.variable_probability),
        ];
        for (name, p) in probabilities {
            if let Some(value) = p
                && !(0.0..=1.0).contains(&value)
            {
                return Err(SettingsError::Probability { name, value });
            }
        }
        for (name, value) in
            [("crossover index eta_c", self.crossover.eta), ("mutation index eta_m", self.mutation.eta)]
        {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SettingsError::Index { name, value });
            }
        }
        Ok(())
    }
}

/// Settings or a problem NSGA-II cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingsError {
    #[error("pop_size must be at least 4, got {0}")]
    PopulationTooSmall(usize),
    #[error("generations must be at least 1")]
    NoGenerations,
    #[error("max_evaluations must cover at least the initial population")]
    BudgetBelowPopulation,
    #[error("pipeline must be 0 (standard NSGA-II) to {MAX_PIPELINE}, got {0}")]
    PipelineTooDeep(usize),
    #[error("{name} must be within [0, 1], got {value}")]
    Probability { name: &'static str, value: f64 },
    #[error("{name} must be a finite number >= 0, got {value}")]
    Index { name: &'static str, value: f64 },
    #[error("variable {index}: lower bound {lower} must be below upper bound {upper}")]
    Bounds { index: usize, lower: f64, upper: f64 },
    #[error("a problem needs at least one variable and one objective")]
    EmptyProblem,
}

/// Identity of a candidate: its generation (1 = initial population) and its index in it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CandidateId {
    pub generation: u32,
    pub index: u32,
}

/// A design handed out for evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub id: CandidateId,
    pub x: Vec<f64>,
}

/// An evaluated member of the population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Individual {
    pub x: Vec<f64>,
    pub objectives: Vec<f64>,
    pub constraints: Vec<f64>,
    /// Total constraint violation, sum of max(0, g); infinite when the evaluation failed.
    pub violation: f64,
    /// Why the evaluation failed, if it did.
    pub failure: Option<String>,
    pub rank: usize,
    pub crowding: f64,
}

impl Individual {
    fn from_evaluation(x: Vec<f64>, evaluation: Evaluation, n_obj: usize, n_con: usize) -> Self {
        let checked = evaluation.and_then(|s| {
            if s.objectives.len() != n_obj || s.constraints.len() != n_con {
                Err(format!(
                    "expected {n_obj} objectives and {n_con} constraints, got {} and {}",
                    s.objectives.len(),
                    s.constraints.len()
                ))
            } else if !s.objectives.iter().chain(&s.constraints).all(|v| v.is_finite()) {
                Err("evaluation returned a non-finite value".into())
            } else {
                Ok(s)
            }
        });
        match checked {
            Ok(s) => {
                let violation = s.constraints.iter().map(|g| g.max(0.0)).sum();
                Self {
                    x,
                    objectives: s.objectives,
                    constraints: s.constraints,
                    violation,
                    failure: None,
                    rank: 0,
                    crowding: 0.0,
                }
            }
            // A failed candidate is the worst of the infeasible: it survives only if nothing else can.
            Err(reason) => Self {
                x,
                objectives: vec![f64::INFINITY; n_obj],
                constraints: vec![f64::INFINITY; n_con],
                violation: f64::INFINITY,
                failure: Some(reason),
                rank: 0,
                crowding: 0.0,
            },
        }
    }

    pub fn is_feasible(&self) -> bool {
        self.violation <= 0.0
    }
}

/// Why a result was not taken.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TellError {
    #[error("candidate {0:?} is not of a generation being evaluated (the oldest is {1})")]
    WrongGeneration(CandidateId, u32),
    #[error("candidate {0:?} does not exist")]
    UnknownCandidate(CandidateId),
    #[error("candidate {0:?} already has a result")]
    AlreadyTold(CandidateId),
}

/// The optimizer's complete state (serialisable, for checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nsga2 {
    params: Nsga2Params,
    bounds: Vec<(f64, f64)>,
    n_objectives: usize,
    n_constraints: usize,
    rng: RandomStream,
    /// The last generation made (1 = initial population).
    made: u32,
    /// The survivors so far (empty before generation 1 is told).
    population: Vec<Individual>,
    /// Generations made and not yet survived, oldest first (one, unless pipelined).
    in_flight: VecDeque<InFlight>,
    evaluations: u64,
    /// Failed evaluations by reason.
    failures: BTreeMap<String, u64>,
}

/// A generation's candidates and their results as they come in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct InFlight {
    generation: u32,
    pending: Vec<Vec<f64>>,
    results: Vec<Option<Individual>>,
    /// How many of `results` are still `None`.
    missing: usize,
}

impl InFlight {
    fn new(generation: u32, pending: Vec<Vec<f64>>) -> Self {
        let n = pending.len();
        Self { generation, pending, results: vec![None; n], missing: n }
    }
}

impl Nsga2 {
    pub fn new(
        params: Nsga2Params,
        bounds: Vec<(f64, f64)>,
        n_objectives: usize,
        n_constraints: usize,
    ) -> Result<Self, SettingsError> {
        params.validate()?;
        for (index, &(lower, upper)) in bounds.iter().enumerate() {
            if !(lower.is_finite() && upper.is_finite() && lower < upper) {
                return Err(SettingsError::Bounds { index, lower, upper });
            }
        }
        if bounds.is_empty() || n_objectives == 0 {
            return Err(SettingsError::EmptyProblem);
        }
        let mut rng = RandomStream::new(params.seed);
        let pending: Vec<Vec<f64>> =
            (0..params.pop_size).map(|_| bounds.iter().map(|&(lo, hi)| rng.uniform(lo, hi)).collect()).collect();
        Ok(Self {
            params,
            bounds,
            n_objectives,
            n_constraints,
            rng,
            made: 1,
            population: Vec::new(),
            in_flight: VecDeque::from([InFlight::new(1, pending)]),
            evaluations: 0,
            failures: BTreeMap::new(),
        })
    }

    pub fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }

    pub fn params(&self) -> &Nsga2Params {
        &self.params
    }

    /// The oldest generation being evaluated (1 = initial population); the last one once the
    /// run is finished.
    pub fn generation(&self) -> u32 {
        self.in_flight.front().map_or(self.made, |g| g.generation)
    }

    /// The generations being evaluated, oldest first (more than one only when pipelined).
    pub fn generations_in_flight(&self) -> impl Iterator<Item = u32> + '_ {
        self.in_flight.iter().map(|g| g.generation)
    }

    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    pub fn failures(&self) -> &BTreeMap<String, u64> {
        &self.failures
    }

    /// The current survivors, with rank and crowding distance.
    pub fn population(&self) -> &[Individual] {
        &self.population
    }

    /// True once the last generation has been told, or the evaluation budget is spent.
    pub fn is_finished(&self) -> bool {
        self.in_flight.is_empty()
    }

    /// The candidates of the generations being evaluated that still lack a result, oldest
    /// generation first.
    pub fn ask(&self) -> Vec<Candidate> {
        self.in_flight
            .iter()
            .flat_map(|g| {
                g.pending.iter().zip(&g.results).enumerate().filter(|(_, (_, r))| r.is_none()).map(|(i, (x, _))| {
                    Candidate { id: CandidateId { generation: g.generation, index: i as u32 }, x: x.clone() }
                })
            })
            .collect()
    }

    /// Takes the result of one candidate. When the oldest generation is complete, survival runs
    /// and the next generation's candidates are made; returns true then. (A later generation
    /// completed before it waits for [`Nsga2::advance_ready`].)
    pub fn tell(&mut self, id: CandidateId, evaluation: Evaluation) -> Result<bool, TellError> {
        let oldest = self.generation();
        let (n_objectives, n_constraints) = (self.n_objectives, self.n_constraints);
        let g = self
            .in_flight
            .iter_mut()
            .find(|g| g.generation == id.generation)
            .ok_or(TellError::WrongGeneration(id, oldest))?;
        let slot = g.results.get_mut(id.index as usize).ok_or(TellError::UnknownCandidate(id))?;
        if slot.is_some() {
            return Err(TellError::AlreadyTold(id));
        }
        let individual = Individual::from_evaluation(
            std::mem::take(&mut g.pending[id.index as usize]),
            evaluation,
            n_objectives,
            n_constraints,
        );
        if let Some(reason) = &individual.failure {
            *self.failures.entry(reason.clone()).or_default() += 1;
        }
        *slot = Some(individual);
        g.missing -= 1;
        self.evaluations += 1;
        Ok(self.advance_ready())
    }

    /// Runs survival of the oldest generation if all its results are in, and makes the
    /// generations that its survivors breed; returns whether it did.
    pub fn advance_ready(&mut self) -> bool {
        if self.in_flight.front().is_none_or(|g| g.missing > 0) {
            return false;
        }
        let done = self.in_flight.pop_front().expect("checked above");
        let mut merged = std::mem::take(&mut self.population);
        merged.extend(done.results.into_iter().map(|r| r.expect("all results present")));
        self.population = survive(merged, self.params.pop_size);
        // Survivors of generation g breed generation g + 1 + pipeline (the first survivors breed
        // every generation up to that): each generation is bred once, in order, from one stream.
        let last_wanted = (done.generation as usize + 1 + self.params.pipeline).min(self.params.generations);
        while (self.made as usize) < last_wanted && self.budget_allows_another() {
            self.made += 1;
            let offspring = self.make_offspring();
            self.in_flight.push_back(InFlight::new(self.made, offspring));
        }
        true
    }

    /// The evaluation budget covers one more generation than those made.
    fn budget_allows_another(&self) -> bool {
        self.params.max_evaluations.is_none_or(|m| (self.made as u64 + 1) * self.params.pop_size as u64 <= m)
    }

    fn make_offspring(&mut self) -> Vec<Vec<f64>> {
        let n = self.params.pop_size;
        let (population, rng, bounds, params) = (&self.population, &mut self.rng, &self.bounds, &self.params);
        // Offspring already made, and the parents, by a 64-bit digest of their bits.
        let mut seen: HashSet<u64, BuildHasherDefault<FastHasher>> = if params.eliminate_duplicates {
            population.iter().map(|p| digest(&p.x)).collect()
        } else {
            HashSet::default()
        };
        let mut offspring = Vec::with_capacity(n);
        // pymoo gives up re-drawing duplicates after 100 rounds; so do we, keeping what we have.
        for _round in 0..100 {
            // Tournament pairs come from shuffles of the population, so everyone competes equally often.
            let needed = 4 * n.div_ceil(2);
            let len = population.len();
            let contestants: Vec<usize> = std::iter::repeat_with(|| rng.permutation(len))
                .take(needed.div_ceil(len))
                .flatten()
                .take(needed)
                .collect();
            for pair in contestants.chunks_exact(4) {
                let a = tournament(population, pair[0], pair[1], rng);
                let b = tournament(population, pair[2], pair[3], rng);
                let (mut c1, mut c2) = params.crossover.cross(&population[a].x, &population[b].x, bounds, rng);
                params.mutation.mutate(&mut c1, bounds, rng);
                params.mutation.mutate(&mut c2, bounds, rng);
                for child in [c1, c2] {
                    if offspring.len() < n && (!params.eliminate_duplicates || seen.insert(digest(&child))) {
                        offspring.push(child);
                    }
                }
                if offspring.len() == n {
                    return offspring;
                }
            }
        }
        // Still short after every retry: accept duplicates rather than stall.
        while offspring.len() < n {
            offspring.push(self.population[offspring.len() % self.population.len()].x.clone());
        }
        offspring
    }

    /// The non-dominated feasible members of the population.
    pub fn front(&self) -> Vec<&Individual> {
        self.population.iter().filter(|p| p.rank == 0 && p.is_feasible()).collect()
    }
}

/// Binary tournament between a and b: constrained domination, then crowding, then a coin.
fn tournament(population: &[Individual], a: usize, b: usize, rng: &mut RandomStream) -> usize {
    let (p, q) = (&population[a], &population[b]);
    if p.violation > 0.0 || q.violation > 0.0 {
        if p.violation != q.violation {
            return if p.violation < q.violation { a } else { b };
        }
    } else if constrained_dominates(&p.objectives, p.violation, &q.objectives, q.violation) {
        return a;
    } else if constrained_dominates(&q.objectives, q.violation, &p.objectives, p.violation) {
        return b;
    }
    if p.crowding != q.crowding {
        return if p.crowding > q.crowding { a } else { b };
    }
    if rng.chance(0.5) { a } else { b }
}

/// A 64-bit digest of a design vector's exact bits (splitmix64 finalizer per word). Two designs
/// with one digest are taken as duplicates: a false match, at odds of about 2^-64, only re-draws an
/// offspring.
fn digest(x: &[f64]) -> u64 {
    x.iter().fold(0x9e37_79b9_7f4a_7c15u64, |h, v| {
        let mut z = (h ^ v.to_bits()).wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    })
}

/// A pass-through hasher: the digests are already well mixed.
#[derive(Default)]
struct FastHasher(u64);

impl Hasher for FastHasher {
    fn write(&mut self, _: &[u8]) {
        unreachable!("only u64 digests are hashed")
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = v;
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// Elitist survival: ranks a set under constrained domination and keeps whole fronts while they
/// fit; the front that does not fit is pruned by crowding distance ([`sorting::prune_by_crowding`]).
pub fn survive(mut merged: Vec<Individual>, n: usize) -> Vec<Individual> {
    assign_rank_and_crowding(&mut merged);
    let n_fronts = merged.iter().map(|p| p.rank + 1).max().unwrap_or(0);
    let mut keep = vec![false; merged.len()];
    let mut kept = 0;
    for rank in 0..n_fronts {
        let front: Vec<usize> = (0..merged.len()).filter(|&i| merged[i].rank == rank).collect();
        if kept + front.len() <= n {
            front.iter().for_each(|&i| keep[i] = true);
            kept += front.len();
        } else {
            let points: Vec<&[f64]> = front.iter().map(|&i| merged[i].objectives.as_slice()).collect();
            for j in sorting::prune_by_crowding(&points, n - kept) {
                keep[front[j]] = true;
            }
            break;
        }
        if kept == n {
            break;
        }
    }
    merged.into_iter().zip(keep).filter(|(_, k)| *k).map(|(p, _)| p).collect()
}

/// Sets `rank` (constrained domination) and `crowding` (within each front) of every member.
pub fn assign_rank_and_crowding(members: &mut [Individual]) {
    let objectives: Vec<&[f64]> = members.iter().map(|p| p.objectives.as_slice()).collect();
    let violations: Vec<f64> = members.iter().map(|p| p.violation).collect();
    let ranks = constrained_ranks(&objectives, &violations);
    let n_fronts = ranks.iter().max().map_or(0, |r| r + 1);
    let mut fronts: Vec<Vec<usize>> = vec![Vec::new(); n_fronts];
    for (i, &r) in ranks.iter().enumerate() {
        fronts[r].push(i);
    }
    let mut crowding = vec![0.0; members.len()];
    for front in &fronts {
        let points: Vec<&[f64]> = front.iter().map(|&i| objectives[i]).collect();
        for (&i, d) in front.iter().zip(crowding_distances(&points)) {
            crowding[i] = d;
        }
    }
    for (i, p) in members.iter_mut().enumerate() {
        p.rank = ranks[i];
        p.crowding = crowding[i];
    }
}
