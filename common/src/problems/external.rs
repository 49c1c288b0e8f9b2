//! A problem defined by its interface, not its code: named variables with bounds, named
//! objectives and constraints (`g <= 0` feasible), evaluated by a model registered under the
//! problem's name (an external program, a Python function) where the problem is built.
//!
//! This module is pure: it says what a model must look like ([`Model`], [`ModelSource`]) and
//! checks what a model returns ([`scores_from_values`], [`scores_from_named`]); the models that run
//! programs live with the worker, which may do I/O.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{Candidate, Evaluation, Problem, Scores};

/// What an external problem may declare: a coordinator never announces more, a worker refuses a
/// run that does.
pub mod limits {
    /// Longest model, variable, objective or constraint name, bytes.
    pub const MAX_NAME_BYTES: usize = 64;
    /// Most variables.
    pub const MAX_VARIABLES: usize = 1024;
    /// Most objectives, and most constraints.
    pub const MAX_OBJECTIVES: usize = 32;
}

/// One variable and its bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalVariable {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
}

/// An external problem as data: the model's name and the names it reads and writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalSpec {
    /// The model, as registered where the problem is evaluated (`--model NAME=...`).
    pub name: String,
    pub variables: Vec<ExternalVariable>,
    /// Minimised.
    pub objectives: Vec<String>,
    /// Feasible when `<= 0`; empty for an unconstrained problem.
    #[serde(default)]
    pub constraints: Vec<String>,
}

/// The names a model was registered with, checked against a run's before it serves it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelInterface {
    pub variables: Vec<String>,
    pub objectives: Vec<String>,
    pub constraints: Vec<String>,
}

/// Something that evaluates candidates of an external problem. It never panics on what the model
/// does: a candidate it cannot score is an `Err` with a short reason (results are counted by it).
pub trait Model: Send + Sync {
    /// The names the model was registered with; `None` for a model that takes a run's names as
    /// they come and reads its results by name (an external program), so that a wrong name fails
    /// only the candidates, each with its reason.
    fn interface(&self) -> Option<&ModelInterface>;

    /// Evaluates `candidates` (values in the order of `spec.variables`) on up to `threads` threads;
    /// results in the same order, objectives and constraints in the order of `spec`'s names.
    fn evaluate(&self, spec: &ExternalSpec, candidates: &[Candidate<'_>], threads: usize) -> Vec<Evaluation>;
}

/// Where models are looked up by name when a problem is built.
pub trait ModelSource: Send + Sync {
    fn model(&self, name: &str) -> Option<Arc<dyn Model>>;
}

/// No model at all: what the built-in problems need.
pub struct NoModels;

impl ModelSource for NoModels {
    fn model(&self, _name: &str) -> Option<Arc<dyn Model>> {
        None
    }
}

/// What is wrong with an external problem's spec, or with building it here.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExternalError {
    #[error("model name {0} is not 1 to 64 bytes of [A-Za-z0-9_.-]")]
    BadModelName(String),
    #[error("{what} name {name} is not 1 to 64 bytes of [A-Za-z0-9_] starting with a letter or _")]
    BadName { what: &'static str, name: String },
    #[error("the name {0} is given twice (variables, objectives and constraints need distinct names)")]
    Duplicate(String),
    #[error("variable {name}: the range {lower}:{upper} is empty or not finite (need lower < upper, both finite)")]
    BadRange { name: String, lower: f64, upper: f64 },
    #[error("an external problem needs at least one variable and one objective")]
    Empty,
    #[error("{count} {what} is over the protocol's {max}")]
    TooMany { what: &'static str, count: usize, max: usize },
    #[error("no model named {} here (register one: --model {}=PROGRAM)", shown(.0), .0)]
    NoSuchModel(String),
    #[error("model {}: its {what} are {registered:?}, the problem's are {wanted:?}", shown(.model))]
    NamesDiffer { model: String, what: &'static str, registered: Vec<String>, wanted: Vec<String> },
}

/// A name from anywhere, quoted and cut for an error message.
fn shown(name: &str) -> String {
    let cut: String = name.chars().take(40).collect();
    if cut.len() < name.len() { format!("{cut:?}... ({} bytes)", name.len()) } else { format!("{cut:?}") }
}

/// A model's name: `[A-Za-z0-9_.-]`, 1 to 64 bytes.
pub fn valid_model_name(name: &str) -> bool {
    (1..=limits::MAX_NAME_BYTES).contains(&name.len())
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'.' || b == b'-')
}

/// A variable, objective or constraint name: an identifier (it becomes `SO_VAR_<name>`, a CSV
/// column, a JSON key), 1 to 64 bytes.
pub fn valid_value_name(name: &str) -> bool {
    let mut bytes = name.bytes();
    (1..=limits::MAX_NAME_BYTES).contains(&name.len())
        && bytes.next().is_some_and(|b| b.is_ascii_alphabetic() || b == b'_')
        && bytes.all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

impl ExternalSpec {
    /// Checks every name, count and bound, naming the first that is wrong.
    pub fn validate(&self) -> Result<(), ExternalError> {
        if !valid_model_name(&self.name) {
            return Err(ExternalError::BadModelName(shown(&self.name)));
        }
        for (what, count, max) in [
            ("variables", self.variables.len(), limits::MAX_VARIABLES),
            ("objectives", self.objectives.len(), limits::MAX_OBJECTIVES),
            ("constraints", self.constraints.len(), limits::MAX_OBJECTIVES),
        ] {
            if count > max {
                return Err(ExternalError::TooMany { what, count, max });
            }
        }
        if self.variables.is_empty() || self.objectives.is_empty() {
            return Err(ExternalError::Empty);
        }
        let mut seen = BTreeSet::new();
        let named = self.variables.iter().map(|v| ("variable", v.name.as_str())).chain(
            self.objectives
                .iter()
                .map(|o| ("objective", o.as_str()))
                .chain(self.constraints.iter().map(|c| ("constraint", c.as_str()))),
        );
        for (what, name) in named {
            if !valid_value_name(name) {
                return Err(ExternalError::BadName { what, name: shown(name) });
            }
            if !seen.insert(name) {
                return Err(ExternalError::Duplicate(shown(name)));
            }
        }
        for v in &self.variables {
            if !(v.lower.is_finite() && v.upper.is_finite() && v.lower < v.upper && (v.upper - v.lower).is_finite()) {
                return Err(ExternalError::BadRange { name: shown(&v.name), lower: v.lower, upper: v.upper });
            }
        }
        Ok(())
    }

    pub fn variable_names(&self) -> Vec<String> {
        self.variables.iter().map(|v| v.name.clone()).collect()
    }

    /// Checks that `model` reads and writes this problem's names.
    pub fn check_model(&self, model: &dyn Model) -> Result<(), ExternalError> {
        let Some(interface) = model.interface() else { return Ok(()) };
        let differ = |what, registered: &[String], wanted: Vec<String>| {
            if registered == wanted.as_slice() {
                Ok(())
            } else {
                Err(ExternalError::NamesDiffer {
                    model: self.name.clone(),
                    what,
                    registered: registered.to_vec(),
                    wanted,
                })
            }
        };
        differ("variables", &interface.variables, self.variable_names())?;
        differ("objectives", &interface.objectives, self.objectives.clone())?;
        differ("constraints", &interface.constraints, self.constraints.clone())
    }

    /// The problem, with the model registered under its name in `models`.
    pub fn build_with(&self, models: &dyn ModelSource) -> Result<ExternalProblem, ExternalError> {
        self.validate()?;
        let model = models.model(&self.name).ok_or_else(|| ExternalError::NoSuchModel(self.name.clone()))?;
        self.check_model(model.as_ref())?;
        Ok(ExternalProblem { spec: self.clone(), model })
    }
}

/// An external problem with the model that evaluates it.
pub struct ExternalProblem {
    spec: ExternalSpec,
    model: Arc<dyn Model>,
}

impl ExternalProblem {
    pub fn spec(&self) -> &ExternalSpec {
        &self.spec
    }
}

impl Problem for ExternalProblem {
    fn id(&self) -> String {
        self.spec.name.clone()
    }

    fn variable_names(&self) -> Vec<String> {
        self.spec.variable_names()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        self.spec.variables.iter().map(|v| (v.lower, v.upper)).collect()
    }

    fn objective_names(&self) -> Vec<String> {
        self.spec.objectives.clone()
    }

    fn constraint_names(&self) -> Vec<String> {
        self.spec.constraints.clone()
    }

    /// Candidates known only by their vectors: generation and index 0.
    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        let candidates: Vec<Candidate<'_>> = xs.iter().map(|x| Candidate { generation: 0, index: 0, x }).collect();
        self.evaluate_candidates(&candidates, 1)
    }

    /// The model schedules its own evaluations (processes, a pool of interpreters): it gets the
    /// whole batch and the threads; vectors of the wrong length or not finite never reach it.
    fn evaluate_candidates(&self, candidates: &[Candidate<'_>], threads: usize) -> Vec<Evaluation> {
        let n = self.spec.variables.len();
        let checked: Vec<Result<(), String>> = candidates.iter().map(|c| super::check_vector(c.x, n)).collect();
        let good: Vec<Candidate<'_>> =
            candidates.iter().zip(&checked).filter(|(_, ok)| ok.is_ok()).map(|(c, _)| *c).collect();
        let mut results = self.model.evaluate(&self.spec, &good, threads.max(1)).into_iter();
        checked
            .into_iter()
            .map(|ok| match ok {
                Ok(()) => results.next().unwrap_or_else(|| Err("the model returned too few results".into())),
                Err(reason) => Err(reason),
            })
            .collect()
    }
}

/// Scores from values in the order of `spec`'s names (a Python function's arrays): the counts must
/// match and every value be finite.
pub fn scores_from_values(spec: &ExternalSpec, objectives: &[f64], constraints: &[f64]) -> Evaluation {
    for (what, got, want) in
        [("objectives", objectives, spec.objectives.len()), ("constraints", constraints, spec.constraints.len())]
    {
        if got.len() != want {
            return Err(format!("the model returned {} {what}, the problem has {want}", got.len()));
        }
    }
    let names = spec.objectives.iter().zip(objectives).chain(spec.constraints.iter().zip(constraints));
    for (name, value) in names {
        if !value.is_finite() {
            return Err(format!("the model's {name} is not finite ({value})"));
        }
    }
    Ok(Scores { objectives: objectives.to_vec(), constraints: constraints.to_vec() })
}

/// Scores from values by name (a program's `results.json`): every name of `spec` present, no
/// other name, every value finite.
pub fn scores_from_named(
    spec: &ExternalSpec,
    objectives: &BTreeMap<String, f64>,
    constraints: &BTreeMap<String, f64>,
) -> Evaluation {
    let pick = |names: &[String], given: &BTreeMap<String, f64>, what: &str| -> Result<Vec<f64>, String> {
        if let Some(unknown) = given.keys().find(|k| !names.contains(k)) {
            return Err(format!("unknown {what} {}", shown(unknown)));
        }
        names.iter().map(|n| given.get(n).copied().ok_or_else(|| format!("missing {what} {}", shown(n)))).collect()
    };
    let f = pick(&spec.objectives, objectives, "objective")?;
    let g = pick(&spec.constraints, constraints, "constraint")?;
    scores_from_values(spec, &f, &g)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn spec() -> ExternalSpec {
        let v = |name: &str, lower, upper| ExternalVariable { name: name.into(), lower, upper };
        ExternalSpec {
            name: "quarter_car".into(),
            variables: vec![v("k", 10e3, 40e3), v("c", 500.0, 4000.0)],
            objectives: vec!["comfort".into(), "travel".into()],
            constraints: vec!["g1".into()],
        }
    }

    /// A model that scores x as (x0, x1) with g = x0 - x1, declaring `interface`.
    struct Echo(Option<ModelInterface>);

    impl Model for Echo {
        fn interface(&self) -> Option<&ModelInterface> {
            self.0.as_ref()
        }
        fn evaluate(&self, spec: &ExternalSpec, candidates: &[Candidate<'_>], _threads: usize) -> Vec<Evaluation> {
            candidates.iter().map(|c| scores_from_values(spec, &[c.x[0], c.x[1]], &[c.x[0] - c.x[1]])).collect()
        }
    }

    struct One(Arc<dyn Model>);

    impl ModelSource for One {
        fn model(&self, name: &str) -> Option<Arc<dyn Model>> {
            (name == "quarter_car").then(|| self.0.clone())
        }
    }

    /// A change that makes a spec bad, and what the error must say.
    type BadCase = (Box<dyn Fn(&mut ExternalSpec)>, &'static str);

    #[test]
    fn a_good_spec_passes_and_every_bad_one_is_named() {
        assert_eq!(spec().validate(), Ok(()));
        let cases: Vec<BadCase> = vec![
            (Box::new(|s| s.variables[1].lower = 4000.0), "variable \"c\": the range 4000:4000 is empty"),
            (Box::new(|s| s.variables[0].upper = f64::INFINITY), "variable \"k\": the range"),
            (Box::new(|s| s.variables[1].name = "k".into()), "the name \"k\" is given twice"),
            (Box::new(|s| s.constraints = vec!["comfort".into()]), "the name \"comfort\" is given twice"),
            (Box::new(|s| s.objectives[0] = "1abc".into()), "objective name \"1abc\""),
            (Box::new(|s| s.variables[0].name = "a b".into()), "variable name \"a b\""),
            (Box::new(|s| s.name = "x/y".into()), "model name \"x/y\""),
            (Box::new(|s| s.name = String::new()), "model name \"\""),
            (Box::new(|s| s.objectives.clear()), "at least one variable and one objective"),
            (
                Box::new(|s| {
                    s.variables =
                        (0..1025).map(|i| ExternalVariable { name: format!("x{i}"), lower: 0.0, upper: 1.0 }).collect()
                }),
                "1025 variables is over the protocol's 1024",
            ),
            (Box::new(|s| s.constraints = (0..33).map(|i| format!("g{i}")).collect()), "33 constraints"),
            (Box::new(|s| s.objectives[1] = "y".repeat(65)), "..."),
        ];
        for (change, needle) in cases {
            let mut s = spec();
            change(&mut s);
            let err = s.validate().expect_err(needle).to_string();
            assert!(err.contains(needle), "{err:?} lacks {needle:?}");
        }
    }

    #[test]
    fn a_model_is_found_by_name_and_refused_when_its_names_differ() {
        let open = One(Arc::new(Echo(None)));
        let problem = spec().build_with(&open).expect("a model without an interface takes the run's names");
        assert_eq!(problem.variable_names(), ["k", "c"]);
        assert_eq!(problem.bounds(), [(10e3, 40e3), (500.0, 4000.0)]);
        assert!(matches!(spec().build_with(&NoModels), Err(ExternalError::NoSuchModel(n)) if n == "quarter_car"));
        let mut other = spec();
        other.name = "half_car".into();
        assert!(matches!(other.build_with(&open), Err(ExternalError::NoSuchModel(_))));
        let declared = |constraints: &[&str]| ModelInterface {
            variables: vec!["k".into(), "c".into()],
            objectives: vec!["comfort".into(), "travel".into()],
            constraints: constraints.iter().map(|c| c.to_string()).collect(),
        };
        assert!(spec().build_with(&One(Arc::new(Echo(Some(declared(&["g1"])))))).is_ok());
        let err = spec().build_with(&One(Arc::new(Echo(Some(declared(&[])))))).err().expect("names differ");
        assert!(matches!(&err, ExternalError::NamesDiffer { what: "constraints", .. }), "{err}");
        assert!(err.to_string().contains("its constraints are [], the problem's are [\"g1\"]"), "{err}");
    }

    #[test]
    fn bad_vectors_never_reach_the_model_and_results_keep_their_order() {
        let problem = spec().build_with(&One(Arc::new(Echo(None)))).unwrap();
        let xs = [vec![2.0, 1.0], vec![1.0], vec![f64::NAN, 1.0], vec![3.0, 5.0]];
        let candidates: Vec<Candidate<'_>> =
            xs.iter().enumerate().map(|(i, x)| Candidate { generation: 1, index: i as u32, x }).collect();
        let results = problem.evaluate_candidates(&candidates, 4);
        assert_eq!(results[0], Ok(Scores { objectives: vec![2.0, 1.0], constraints: vec![1.0] }));
        assert_eq!(results[1], Err("expected 2 variables, got 1".into()));
        assert!(results[2].as_ref().is_err_and(|e| e.contains("NaN")));
        assert_eq!(results[3], Ok(Scores { objectives: vec![3.0, 5.0], constraints: vec![-2.0] }));
    }

    #[test]
    fn scores_are_checked_by_count_finiteness_and_name() {
        let s = spec();
        assert!(scores_from_values(&s, &[1.0, 2.0], &[0.0]).is_ok());
        assert_eq!(
            scores_from_values(&s, &[1.0], &[0.0]).unwrap_err(),
            "the model returned 1 objectives, the problem has 2"
        );
        assert!(scores_from_values(&s, &[1.0, f64::INFINITY], &[0.0]).unwrap_err().contains("travel is not finite"));
        let map = |pairs: &[(&str, f64)]| pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect::<BTreeMap<_, _>>();
        let (f, g) = (map(&[("comfort", 1.0), ("travel", 2.0)]), map(&[("g1", -0.5)]));
        assert_eq!(scores_from_named(&s, &f, &g), Ok(Scores { objectives: vec![1.0, 2.0], constraints: vec![-0.5] }));
        assert_eq!(scores_from_named(&s, &f, &map(&[])).unwrap_err(), "missing constraint \"g1\"");
        let typo = map(&[("comfort", 1.0), ("travel", 2.0), ("comfrot", 1.0)]);
        assert_eq!(scores_from_named(&s, &typo, &g).unwrap_err(), "unknown objective \"comfrot\"");
        let nan = map(&[("comfort", f64::NAN), ("travel", 2.0)]);
        assert!(scores_from_named(&s, &nan, &g).unwrap_err().contains("comfort is not finite"));
    }
}
