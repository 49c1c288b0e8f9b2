//! A simulated design as JSON: its objectives and constraints as the run scores them, and every
//! metric. `coordinator simulate` prints it; a study's `chosen.json` adds the pick and the design.

use indexmap::IndexMap;
use serde::Serialize;

use common::metrics::{ConstraintSpec, Metric};
use common::simulate::Response;

/// `{"objectives": {..}, "constraints": {..}, "metrics": {..}}` of one response, each by name.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DesignSummary {
    pub objectives: IndexMap<String, f64>,
    /// `value - limit` (<= 0 is feasible).
    pub constraints: IndexMap<String, f64>,
    pub metrics: IndexMap<String, f64>,
}

impl DesignSummary {
    pub fn new(response: &Response, objectives: &[Metric], constraints: &[ConstraintSpec]) -> Self {
        Self {
            objectives: objectives.iter().map(|m| (m.name().to_string(), m.value(response))).collect(),
            constraints: constraints.iter().map(|c| (c.name.clone(), c.value(response))).collect(),
            metrics: Metric::all().map(|m| (m.name().to_string(), m.value(response))).collect(),
        }
    }
}

/// `chosen.json`: how the design was picked, its variables, and its summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChosenDocument {
    pub pick: crate::report::pick::Pick,
    pub variables: IndexMap<String, f64>,
    #[serde(flatten)]
    pub summary: DesignSummary,
}
