//! Optimisation problems a worker can evaluate: the suspension, and the standard benchmarks
//! (ZDT1-4, ZDT6, BNH, OSY) with their analytic Pareto fronts.
//!
//! A problem evaluates a batch of design vectors and returns, for each, objectives to minimise and
//! constraints `g <= 0`, or the reason it could not be evaluated.

use serde::{Deserialize, Serialize};

use crate::design::{DesignSpace, DesignSpaceConfig, SuspensionKind};
use crate::metrics::{ConstraintSpec, Metric};
use crate::simulate::{PreparedScenario, Scenario, check_integrator, simulate_batch};

/// Objectives and constraint values of one design.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub objectives: Vec<f64>,
    pub constraints: Vec<f64>,
}

/// The outcome of evaluating one design.
pub type Evaluation = Result<Scores, String>;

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
fn check_vector(x: &[f64], n: usize) -> Result<(), String> {
    if x.len() != n {
        return Err(format!("expected {n} variables, got {}", x.len()));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(format!("variable {i} is {}", x[i]));
    }
    Ok(())
}

/// Scores from plain values, refusing non-finite results.
fn finite_scores(objectives: Vec<f64>, constraints: Vec<f64>) -> Evaluation {
    if objectives.iter().chain(&constraints).all(|v| v.is_finite()) {
        Ok(Scores { objectives, constraints })
    } else {
        Err("evaluation produced a non-finite value".into())
    }
}

/// The standard benchmark problems.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Benchmark {
    Zdt1,
    Zdt2,
    Zdt3,
    Zdt4,
    Zdt6,
    Bnh,
    Osy,
}

impl Benchmark {
    pub const ALL: [Benchmark; 7] = [Self::Zdt1, Self::Zdt2, Self::Zdt3, Self::Zdt4, Self::Zdt6, Self::Bnh, Self::Osy];

    pub fn name(self) -> &'static str {
        match self {
            Self::Zdt1 => "zdt1",
            Self::Zdt2 => "zdt2",
            Self::Zdt3 => "zdt3",
            Self::Zdt4 => "zdt4",
            Self::Zdt6 => "zdt6",
            Self::Bnh => "bnh",
            Self::Osy => "osy",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }

    fn n_vars(self) -> usize {
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 => 30,
            Self::Zdt4 | Self::Zdt6 => 10,
            Self::Bnh => 2,
            Self::Osy => 6,
        }
    }

    /// Objectives and constraints (g <= 0) of one design vector.
    pub fn evaluate(self, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        use std::f64::consts::PI;
        let n = x.len() as f64;
        let tail = || x[1..].iter().sum::<f64>();
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 => {
                let f1 = x[0];
                let g = 1.0 + 9.0 * tail() / (n - 1.0);
                let r = f1 / g;
                let h = match self {
                    Self::Zdt1 => 1.0 - r.sqrt(),
                    Self::Zdt2 => 1.0 - r * r,
                    _ => 1.0 - r.sqrt() - r * libm::sin(10.0 * PI * f1),
                };
                (vec![f1, g * h], vec![])
            }
            Self::Zdt4 => {
                let f1 = x[0];
                let g = 1.0
                    + 10.0 * (n - 1.0)
                    + x[1..].iter().map(|xi| xi * xi - 10.0 * libm::cos(4.0 * PI * xi)).sum::<f64>();
                (vec![f1, g * (1.0 - (f1 / g).sqrt())], vec![])
            }
            Self::Zdt6 => {
                let f1 = 1.0 - libm::exp(-4.0 * x[0]) * libm::pow(libm::sin(6.0 * PI * x[0]), 6.0);
                let g = 1.0 + 9.0 * libm::pow(tail() / (n - 1.0), 0.25);
                (vec![f1, g * (1.0 - (f1 / g).powi(2))], vec![])
            }
            Self::Bnh => {
                let (a, b) = (x[0], x[1]);
                let f = vec![4.0 * a * a + 4.0 * b * b, (a - 5.0).powi(2) + (b - 5.0).powi(2)];
                // Constraints scaled to comparable magnitudes, as in pymoo (same feasible set).
                let g = vec![
                    ((a - 5.0).powi(2) + b * b - 25.0) / 25.0,
                    (7.7 - (a - 8.0).powi(2) - (b + 3.0).powi(2)) / 7.7,
                ];
                (f, g)
            }
            Self::Osy => {
                let f1 = -(25.0 * (x[0] - 2.0).powi(2)
                    + (x[1] - 2.0).powi(2)
                    + (x[2] - 1.0).powi(2)
                    + (x[3] - 4.0).powi(2)
                    + (x[4] - 1.0).powi(2));
                let f2 = x.iter().map(|v| v * v).sum();
                // Scaled as in pymoo, so that no constraint dominates the total violation.
                let g = vec![
                    -(x[0] + x[1] - 2.0) / 2.0,
                    -(6.0 - x[0] - x[1]) / 4.0,
                    -(2.0 - x[1] + x[0]) / 2.0,
                    -(2.0 - x[0] + 3.0 * x[1]) / 4.0,
                    -(4.0 - (x[2] - 3.0).powi(2) - x[3]) / 4.0,
                    -((x[4] - 3.0).powi(2) + x[5] - 4.0) / 4.0,
                ];
                (vec![f1, f2], g)
            }
        }
    }
}

/// Keeps the non-dominated points of a 2-objective set (sorted by f1).
fn non_dominated_2d(mut points: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut front: Vec<Vec<f64>> = Vec::new();
    for p in points {
        if front.last().is_none_or(|last| p[1] < last[1]) {
            front.push(p);
        }
    }
    front
}

fn linspace(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| a + (b - a) * i as f64 / (n - 1) as f64)
}

impl Problem for Benchmark {
    fn id(&self) -> String {
        self.name().to_string()
    }

    fn variable_names(&self) -> Vec<String> {
        (1..=self.n_vars()).map(|i| format!("x{i}")).collect()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 | Self::Zdt6 => vec![(0.0, 1.0); self.n_vars()],
            Self::Zdt4 => std::iter::once((0.0, 1.0)).chain(std::iter::repeat_n((-5.0, 5.0), 9)).collect(),
            Self::Bnh => vec![(0.0, 5.0), (0.0, 3.0)],
            Self::Osy => vec![(0.0, 10.0), (0.0, 10.0), (1.0, 5.0), (0.0, 6.0), (1.0, 5.0), (0.0, 10.0)],
        }
    }

    fn objective_names(&self) -> Vec<String> {
        vec!["f1".into(), "f2".into()]
    }

    fn constraint_names(&self) -> Vec<String> {
        let n = match self {
            Self::Bnh => 2,
            Self::Osy => 6,
            _ => 0,
        };
        (1..=n).map(|i| format!("g{i}")).collect()
    }

    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        xs.iter()
            .map(|x| {
                check_vector(x, self.n_vars())?;
                let (f, g) = self.evaluate(x);
                finite_scores(f, g)
            })
            .collect()
    }

    /// The conventions of optimizers.md section 3.1 (ZDT3 shifted by 1 in f2; BNH and OSY by the
    /// true front's ideal and nadir).
    fn normalisation(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        Some(match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt4 => (vec![0.0, 0.0], vec![1.0, 1.0]),
            Self::Zdt3 => (vec![0.0, -1.0], vec![1.0, 0.0]),
            Self::Zdt6 => (vec![0.0, 0.0], vec![1.0, 1.0]),
            Self::Bnh => (vec![0.0, 4.0], vec![136.0, 50.0]),
            Self::Osy => (vec![-274.0, 4.0], vec![-42.0, 76.0]),
        })
    }

    fn pareto_front(&self) -> Option<Vec<Vec<f64>>> {
        const N: usize = 100_001;
        Some(match self {
            Self::Zdt1 | Self::Zdt4 => linspace(0.0, 1.0, N).map(|f| vec![f, 1.0 - f.sqrt()]).collect(),
            Self::Zdt2 => linspace(0.0, 1.0, N).map(|f| vec![f, 1.0 - f * f]).collect(),
            Self::Zdt3 => non_dominated_2d(
                linspace(0.0, 1.0, N)
                    .map(|f| vec![f, 1.0 - f.sqrt() - f * libm::sin(10.0 * std::f64::consts::PI * f)])
                    .collect(),
            ),
            Self::Zdt6 => {
                let f_min = 0.280_775_319_1;
                linspace(f_min, 1.0, N).map(|f| vec![f, 1.0 - f * f]).collect()
            }
            Self::Bnh => {
                let mut x: Vec<[f64; 2]> = linspace(0.0, 3.0, 60_001).map(|v| [v, v]).collect();
                x.extend(linspace(3.0, 5.0, 40_001).skip(1).map(|v| [v, 3.0]));
                x.iter().map(|x| self.evaluate(x).0).collect()
            }
            Self::Osy => {
                // The five Pareto-optimal segments of Deb (2001).
                let m = 2000;
                let mut x: Vec<[f64; 6]> = Vec::new();
                x.extend(linspace(1.0, 5.0, m).map(|x3| [5.0, 1.0, x3, 0.0, 5.0, 0.0]));
                x.extend(linspace(1.0, 5.0, m).map(|x3| [5.0, 1.0, x3, 0.0, 1.0, 0.0]));
                x.extend(linspace(4.056, 5.0, m).map(|x1| [x1, (x1 - 2.0) / 3.0, 1.0, 0.0, 1.0, 0.0]));
                x.extend(linspace(1.0, 3.732, m).map(|x3| [0.0, 2.0, x3, 0.0, 1.0, 0.0]));
                x.extend(linspace(0.0, 1.0, m).map(|x1| [x1, 2.0 - x1, 1.0, 0.0, 1.0, 0.0]));
                non_dominated_2d(x.iter().map(|x| self.evaluate(x).0).collect())
            }
        })
    }
}

/// The paper's problem: a suspension kind over a design space, scored by named metrics, on one
/// road or (robust design) on several.
pub struct SuspensionProblem {
    pub space: DesignSpace,
    pub scenario: PreparedScenario,
    pub objectives: Vec<Metric>,
    pub constraints: Vec<ConstraintSpec>,
    /// More roads every design is scored on.
    pub extra_scenarios: Vec<PreparedScenario>,
    /// How objectives over the roads combine (constraints always take the worst road).
    pub aggregate: Aggregate,
}

impl SuspensionProblem {
    /// The paper's objectives (peak seat acceleration, peak roll) and constraints.
    pub fn paper(kind: SuspensionKind, scenario: PreparedScenario) -> Self {
        Self {
            space: DesignSpace::paper(kind),
            scenario,
            objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL],
            constraints: ConstraintSpec::paper(),
            extra_scenarios: vec![],
            aggregate: Aggregate::Worst,
        }
    }
}

impl Problem for SuspensionProblem {
    fn id(&self) -> String {
        format!("suspension-{}", self.space.kind())
    }

    fn variable_names(&self) -> Vec<String> {
        self.space.names().into_iter().map(String::from).collect()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        self.space.variables().iter().map(|v| (v.lower, v.upper)).collect()
    }

    fn objective_names(&self) -> Vec<String> {
        self.objectives.iter().map(|m| m.name().to_string()).collect()
    }

    fn constraint_names(&self) -> Vec<String> {
        self.constraints.iter().map(|c| c.name.clone()).collect()
    }

    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        let checked: Vec<Result<(), String>> =
            xs.iter().map(|x| self.space.validate(x).map_err(|e| e.to_string())).collect();
        let designs: Vec<_> =
            xs.iter().zip(&checked).filter(|(_, ok)| ok.is_ok()).map(|(x, _)| self.space.decode(x)).collect();
        // One batch per road; then each design's scores combine over the roads.
        let per_road: Vec<Vec<crate::simulate::Response>> = std::iter::once(&self.scenario)
            .chain(&self.extra_scenarios)
            .map(|scenario| simulate_batch(scenario, self.space.kind(), &designs))
            .collect();
        let n_roads = per_road.len() as f64;
        let combine = |values: &mut dyn Iterator<Item = f64>, aggregate: Aggregate| match aggregate {
            // NaN-propagating: a road on which the simulation failed fails the design.
            Aggregate::Worst => crate::metrics::max_or_nan(values),
            Aggregate::Mean => values.sum::<f64>() / n_roads,
        };
        let mut next = 0;
        checked
            .into_iter()
            .map(|ok| {
                ok?;
                let d = next;
                next += 1;
                let f = self
                    .objectives
                    .iter()
                    .map(|m| combine(&mut per_road.iter().map(|r| m.value(&r[d])), self.aggregate))
                    .collect();
                let g = self
                    .constraints
                    .iter()
                    .map(|c| combine(&mut per_road.iter().map(|r| c.value(&r[d])), Aggregate::Worst))
                    .collect();
                finite_scores(f, g).map_err(|_| "the simulation did not stay finite".to_string())
            })
            .collect()
    }
}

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

/// How a design's scores over several roads become one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Aggregate {
    /// The worst road decides each objective.
    #[default]
    Worst,
    /// The mean over the roads.
    Mean,
}

/// Extra roads a design is scored on, besides the scenario's own; constraints must hold on all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Robust {
    pub roads: Vec<crate::road::RoadProfile>,
    pub aggregate: Aggregate,
}

/// A problem as data: what the coordinator sends to workers so they can build the same problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ProblemSpec {
    /// A benchmark by name (`zdt1`, `osy`, ...).
    Benchmark(String),
    /// The suspension problem.
    Suspension(Box<SuspensionSpec>),
    /// A problem for testing deployments (see [`Diagnostic`]).
    Diagnostic(Diagnostic),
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
    /// Variables of the diagnostic problem, and its CPU time per evaluation, microseconds.
    pub const MAX_DIAGNOSTIC_VARS: usize = 10_000;
    pub const MAX_DIAGNOSTIC_BUSY_US: f64 = 1e6;
}

impl ProblemSpec {
    /// Refuses a problem whose cost is beyond [`budget`], naming the limit.
    pub fn check_budget(&self) -> Result<(), String> {
        match self {
            ProblemSpec::Benchmark(_) => Ok(()),
            ProblemSpec::Diagnostic(d) => {
                if d.n_vars > budget::MAX_DIAGNOSTIC_VARS {
                    return Err(format!("{} diagnostic variables is over {}", d.n_vars, budget::MAX_DIAGNOSTIC_VARS));
                }
                if !(d.busy_us.is_finite() && (0.0..=budget::MAX_DIAGNOSTIC_BUSY_US).contains(&d.busy_us)) {
                    return Err(format!("diagnostic busy time {} us is not within 0..=1e6", d.busy_us));
                }
                Ok(())
            }
            ProblemSpec::Suspension(spec) => {
                let sim = &spec.scenario.sim;
                let steps = sim.t_end_s / sim.dt_s;
                if !(steps.is_finite() && steps <= budget::MAX_STEPS) {
                    return Err(format!("t_end / dt = {steps} steps is over {}", budget::MAX_STEPS));
                }
                let roads: Vec<&crate::road::RoadProfile> = std::iter::once(&spec.scenario.road)
                    .chain(spec.robust.iter().flat_map(|r| r.roads.iter()))
                    .collect();
                if roads.len() > budget::MAX_ROADS {
                    return Err(format!("{} roads is over {}", roads.len(), budget::MAX_ROADS));
                }
                if steps * roads.len() as f64 > budget::MAX_TOTAL_STEPS {
                    return Err(format!(
                        "{} steps over all roads is over {}",
                        steps * roads.len() as f64,
                        budget::MAX_TOTAL_STEPS
                    ));
                }
                for road in roads {
                    if road.left.len().max(road.right.len()) > budget::MAX_BUMPS {
                        return Err(format!("a road with more than {} bumps per track", budget::MAX_BUMPS));
                    }
                    if let Some(r) = &road.random
                        && r.harmonics as f64 * 2.0 * steps > budget::MAX_HARMONIC_SAMPLES
                    {
                        return Err(format!("{} harmonics over {steps} steps is too costly to sample", r.harmonics));
                    }
                }
                if spec.objectives.len() > budget::MAX_OBJECTIVES || spec.constraints.len() > budget::MAX_OBJECTIVES {
                    return Err(format!("more than {} objectives or constraints", budget::MAX_OBJECTIVES));
                }
                Ok(())
            }
        }
    }

    pub fn build(&self) -> Result<Box<dyn Problem>, String> {
        self.check_budget()?;
        match self {
            ProblemSpec::Benchmark(name) => Benchmark::from_name(name)
                .map(|b| Box::new(b) as Box<dyn Problem>)
                .ok_or_else(|| format!("unknown benchmark `{name}`")),
            ProblemSpec::Suspension(spec) => {
                let SuspensionSpec { kind, scenario, design_space, objectives, constraints, robust } = spec.as_ref();
                check_integrator(*kind, scenario.sim.integrator)?;
                if objectives.is_empty() {
                    return Err("the suspension problem needs at least one objective".into());
                }
                let comfort = objectives.iter().chain(constraints.iter().map(|c| &c.metric)).any(|m| m.needs_comfort());
                let prepare = |road: &crate::road::RoadProfile| {
                    let mut prepared = Scenario { road: road.clone(), ..scenario.clone() }.prepare()?;
                    prepared.comfort = comfort;
                    Ok::<_, String>(prepared)
                };
                let extra = match robust {
                    Some(r) => r.roads.iter().map(prepare).collect::<Result<Vec<_>, _>>()?,
                    None => vec![],
                };
                Ok(Box::new(SuspensionProblem {
                    space: DesignSpace::new(*kind, design_space).map_err(|e| e.to_string())?,
                    scenario: prepare(&scenario.road)?,
                    objectives: objectives.clone(),
                    constraints: constraints.clone(),
                    extra_scenarios: extra,
                    aggregate: robust.as_ref().map(|r| r.aggregate).unwrap_or_default(),
                }))
            }
            ProblemSpec::Diagnostic(d) => {
                if d.n_vars < 2 {
                    return Err("the diagnostic problem needs at least 2 variables".into());
                }
                Ok(Box::new(d.clone()))
            }
        }
    }
}

/// A cheap two-objective problem (f1 = x1, f2 = 1 - x1 + x2 on [0, 1]^n) for measuring and
/// testing deployments: it can burn a fixed CPU time per evaluation, and it can abort the
/// evaluating process on chosen designs, to show what the system does with a design that kills
/// its workers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Diagnostic {
    pub n_vars: usize,
    /// CPU time burnt per evaluation, microseconds.
    pub busy_us: f64,
    /// Abort the evaluating process when x1 is below this value.
    pub abort_below: Option<f64>,
}

impl Default for Diagnostic {
    fn default() -> Self {
        Self { n_vars: 2, busy_us: 0.0, abort_below: None }
    }
}

impl Problem for Diagnostic {
    fn id(&self) -> String {
        "diagnostic".into()
    }

    fn variable_names(&self) -> Vec<String> {
        (1..=self.n_vars).map(|i| format!("x{i}")).collect()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); self.n_vars]
    }

    fn objective_names(&self) -> Vec<String> {
        vec!["f1".into(), "f2".into()]
    }

    fn constraint_names(&self) -> Vec<String> {
        vec![]
    }

    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        xs.iter()
            .map(|x| {
                check_vector(x, self.n_vars)?;
                if self.abort_below.is_some_and(|limit| x[0] < limit) {
                    std::process::abort();
                }
                if self.busy_us > 0.0 {
                    let until = std::time::Instant::now() + std::time::Duration::from_secs_f64(self.busy_us * 1e-6);
                    while std::time::Instant::now() < until {
                        std::hint::spin_loop();
                    }
                }
                finite_scores(vec![x[0], 1.0 - x[0] + x[1]], vec![])
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::Scenario;

    #[test]
    fn benchmark_fronts_lie_on_their_problems() {
        // a point of each front is reachable: evaluate the known optimal x and compare
        let x: Vec<f64> = std::iter::once(0.25).chain(std::iter::repeat_n(0.0, 29)).collect();
        assert_eq!(Benchmark::Zdt1.evaluate(&x).0, vec![0.25, 0.5]);
        let (f, g) = Benchmark::Osy.evaluate(&[5.0, 1.0, 5.0, 0.0, 5.0, 0.0]);
        assert_eq!(f, vec![-274.0, 76.0]);
        assert!(g.iter().all(|&g| g <= 1e-12), "{g:?}");
        let front = Benchmark::Osy.pareto_front().unwrap();
        assert!(front.len() > 9_000);
        let (f1_min, f2_max) = (front[0][0], front[0][1]);
        assert!((f1_min + 274.0).abs() < 1e-9 && (f2_max - 76.0).abs() < 1e-9);
        let last = front.last().unwrap();
        assert!((last[0] + 42.0).abs() < 1e-9 && (last[1] - 4.0).abs() < 1e-9, "{last:?}");
    }

    #[test]
    fn suspension_problem_refuses_bad_vectors_and_scores_good_ones() {
        let p = SuspensionProblem::paper(SuspensionKind::Passive, Scenario::default().prepare().unwrap());
        let good: Vec<f64> = p.bounds().iter().map(|(l, u)| 0.5 * (l + u)).collect();
        let mut nan = good.clone();
        nan[2] = f64::NAN;
        let mut out_of_bounds = good.clone();
        out_of_bounds[0] = 1.0;
        let r = p.evaluate_batch(&[good.clone(), nan, out_of_bounds, vec![1.0], good]);
        assert!(r[0].is_ok() && r[4].is_ok());
        assert_eq!(r[0], r[4]);
        assert!(r[1].as_ref().unwrap_err().contains("must be finite"));
        assert!(r[2].as_ref().unwrap_err().contains("below its lower bound"));
        assert!(r[3].as_ref().unwrap_err().contains("expected 8"));
    }
}
