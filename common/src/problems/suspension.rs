//! The paper's problem: a suspension kind over a design space, scored by named metrics, on one
//! road or (robust design) on several roads at once.

use serde::{Deserialize, Serialize};

use super::{Evaluation, Problem, finite_scores};
use crate::design::{DesignSpace, SuspensionKind};
use crate::metrics::{ConstraintSpec, Metric, max_or_nan};
use crate::simulate::{PreparedScenario, simulate_batch};

/// The paper's problem: a suspension kind over a design space, scored by named metrics, on one
/// road or (robust design) on several.
pub struct SuspensionProblem {
    space: DesignSpace,
    scenario: PreparedScenario,
    objectives: Vec<Metric>,
    constraints: Vec<ConstraintSpec>,
    /// More roads every design is scored on.
    extra_scenarios: Vec<PreparedScenario>,
    /// How objectives over the roads combine (constraints always take the worst road).
    aggregate: Aggregate,
}

impl SuspensionProblem {
    /// A problem scored by `objectives` (at least one) and `constraints` on `scenario` and, for
    /// robust design, on `extra_scenarios` too.
    pub fn new(
        space: DesignSpace,
        scenario: PreparedScenario,
        objectives: Vec<Metric>,
        constraints: Vec<ConstraintSpec>,
        extra_scenarios: Vec<PreparedScenario>,
        aggregate: Aggregate,
    ) -> Result<Self, super::ProblemError> {
        if objectives.is_empty() {
            return Err(super::ProblemError::NoObjectives);
        }
        Ok(Self { space, scenario, objectives, constraints, extra_scenarios, aggregate })
    }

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

    pub fn space(&self) -> &DesignSpace {
        &self.space
    }

    pub fn scenario(&self) -> &PreparedScenario {
        &self.scenario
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
            Aggregate::Worst => max_or_nan(values),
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

impl std::str::FromStr for Aggregate {
    type Err = UnknownAggregate;
    fn from_str(name: &str) -> Result<Self, UnknownAggregate> {
        match name {
            "worst" => Ok(Self::Worst),
            "mean" => Ok(Self::Mean),
            _ => Err(UnknownAggregate(name.to_string())),
        }
    }
}

/// An aggregate that is neither `worst` nor `mean`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown aggregate `{0}` (expected worst or mean)")]
pub struct UnknownAggregate(pub String);

/// Extra roads a design is scored on, besides the scenario's own; constraints must hold on all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Robust {
    pub roads: Vec<crate::road::RoadProfile>,
    pub aggregate: Aggregate,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::Scenario;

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

    #[test]
    fn a_design_the_exact_path_cannot_discretise_fails_with_a_reason_and_its_batch_goes_on() {
        use crate::design::{DesignSpaceConfig, SuspensionKind::Passive};
        use crate::simulate::{Integrator, SimSettings};
        // Springs up to 1e300 N/m: the top of the range overflows the matrix exponential.
        let mut config = DesignSpaceConfig::default();
        config.bounds.insert("k_front".into(), [13_000.0, 1e300]);
        let space = DesignSpace::new(Passive, &config).unwrap();
        let exact = Scenario {
            sim: SimSettings { integrator: Integrator::Exact, ..SimSettings::default() },
            ..Scenario::default()
        };
        let paper = SuspensionProblem::paper(Passive, exact.prepare().unwrap());
        let p = SuspensionProblem::new(
            space,
            exact.prepare().unwrap(),
            paper.objectives.clone(),
            paper.constraints.clone(),
            vec![],
            Aggregate::Worst,
        )
        .unwrap();
        let mut good: Vec<f64> = p.bounds().iter().map(|(l, u)| 0.5 * (l + u)).collect();
        good[0] = 20_000.0;
        let mut absurd = good.clone();
        absurd[0] = 1e300;
        let r = p.evaluate_batch(&[good.clone(), absurd, good]);
        assert!(r[0].is_ok() && r[0] == r[2], "{r:?}");
        assert_eq!(r[1].as_ref().unwrap_err(), "the simulation did not stay finite");
    }
}
