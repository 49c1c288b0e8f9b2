//! The two messages a run publishes for viewers, as types: the status
//! (`suspension-opt/RUN/status`) and the front (`suspension-opt/RUN/front`). The run loop builds
//! them ([`crate::study`], [`super::FrontContext`]) and the dashboard reads them
//! ([`crate::dashboard::messages`]) through these same structs, so the two ends cannot drift
//! apart. The JSON is the one the README documents for outside clients: field names are the wire
//! names, in the order they have always been sent. Reading a message here proves only its shape;
//! what its values may be (bounds, safe names) is the reader's to check.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::report::pick::Pick;

/// A status: the run loop's progress after a generation, with what the bus adds (`stalled`,
/// `bus`, `seq`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusMessage {
    /// The problem's id (`suspension-passive`, `zdt1`, ...).
    pub problem: String,
    pub generation: u64,
    pub generations: u64,
    pub evaluations: u64,
    /// Evaluations over the run's whole elapsed time.
    pub evaluations_per_s: f64,
    pub hypervolume: f64,
    pub n_feasible: u64,
    /// Workers serving the run (absent without a bus).
    pub workers: Option<u64>,
    pub elapsed_s: f64,
    pub finished: bool,
    /// The bus's watchdog found the generation without progress.
    #[serde(default)]
    pub stalled: bool,
    /// The study's id (32 hex digits): names the runs of one study, steers nothing.
    pub study: Option<String>,
    /// This run's place among the study's jobs, and their number.
    pub job: Option<u64>,
    pub jobs: Option<u64>,
    pub label: Option<String>,
    pub evaluation_budget: Option<u64>,
    /// Candidates whose evaluation failed.
    pub failed: Option<u64>,
    /// Bumped by the publisher on every status, so that a viewer can drop one overtaken by a
    /// newer one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<BusSection>,
}

/// The bus section of a status: the dispatcher's counters (those of `front.json`'s
/// `transport`), the refusals by reason, and the workers. The counters the first protocol had
/// are required; later ones default to 0, so a reader takes statuses of either.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BusSection {
    pub leases: u64,
    pub results: u64,
    pub duplicates: u64,
    pub late: u64,
    pub requeued_deadline: u64,
    pub requeued_lost_worker: u64,
    pub requeued_router_lost: u64,
    pub requeued_returned_without: u64,
    pub requeued_stalled: u64,
    #[serde(default)]
    pub stalls: u64,
    pub speculated: u64,
    pub mismatches: u64,
    pub poisoned: u64,
    #[serde(default)]
    pub copied_from_unproven: u64,
    #[serde(default)]
    pub dropped_pulls: u64,
    #[serde(default)]
    pub phantom_departures: u64,
    #[serde(default)]
    pub silent_departures: u64,
    #[serde(default)]
    pub verified: u64,
    #[serde(default)]
    pub disagreements: u64,
    #[serde(default)]
    pub caught_lying: u64,
    #[serde(default)]
    pub unconfirmed: u64,
    /// Messages refused, by reason.
    pub refused: BTreeMap<String, u64>,
    #[serde(default)]
    pub workers_seen: u64,
    /// The workers, once the bus has seen any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workers: Option<WorkersSection>,
}

/// The workers of a status.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorkersSection {
    /// Workers whose token is present.
    pub present: u64,
    /// The busiest of them (at most 64).
    pub workers: Vec<WorkerRow>,
    /// Workers whose token vanished while the coordinator had its router.
    pub deaths: u64,
    /// Tokens beyond what the coordinator tracks.
    pub untracked: u64,
}

/// One worker of a status.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerRow {
    pub name: String,
    pub leases: u64,
    pub candidates_leased: u64,
    pub results: u64,
    pub results_per_s: f64,
}

/// A front: the current non-dominated members (an even selection of at most 500), the
/// hypervolume history, and on the last one the chosen design.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontMessage {
    pub generation: u64,
    pub variables: Vec<String>,
    pub objectives: Vec<String>,
    pub constraints: Vec<String>,
    /// Members of the whole front (`points` may be an even selection of them).
    pub total: u64,
    pub points: Vec<FrontPoint>,
    /// (evaluations, hypervolume) samples, thinned evenly, the last one kept.
    pub history: Vec<[f64; 2]>,
    pub finished: bool,
    /// Index (in the whole front) of the chosen design, on the last front of a suspension run.
    pub chosen: Option<u64>,
    /// How the chosen design is picked, for suspension runs.
    pub pick: Option<Pick>,
}

/// One front member.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontPoint {
    /// Its index in the whole front (the order of `front.csv`).
    pub i: u64,
    pub x: Vec<f64>,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use serde_json::Value;

    use super::*;
    use dispatcher::BusCounters;

    /// `value` with every number replaced by a distinct one, recursively: a field that a
    /// round trip loses or moves shows as a difference.
    fn numbered(value: &mut Value, next: &mut u64) {
        match value {
            Value::Number(n) => {
                *next += 1;
                *n = (*next).into();
            }
            Value::Array(items) => items.iter_mut().for_each(|v| numbered(v, next)),
            Value::Object(map) => map.values_mut().for_each(|v| numbered(v, next)),
            _ => {}
        }
    }

    #[test]
    fn the_bus_section_reads_every_counter_the_dispatcher_sends() {
        let mut counters = BusCounters::default();
        counters.refused.insert("foreign", 1);
        counters.refused.insert("rate", 1);
        let mut sent = serde_json::to_value(&counters).unwrap();
        numbered(&mut sent, &mut 0);
        let read: BusSection = serde_json::from_value(sent.clone()).unwrap();
        assert_eq!(serde_json::to_value(&read).unwrap(), sent, "a counter of the dispatcher that the schema lacks");
    }
}
