//! What the dashboard believes of one message from the bus: its seal opened against the run id
//! (else it is dropped as unverified), then read through the run's own schema
//! ([`crate::live::messages`]) and checked (sizes, counts, finite numbers, names of a safe
//! alphabet) into what the page may be shown. Pure: bytes in, a checked message or the reason out.

use std::collections::BTreeMap;

use serde::Serialize;

use protocol::identity::Seal;

use crate::live::messages::{BusSection, FrontMessage, StatusMessage, WorkerRow};

/// Largest status message read, bytes.
pub const MAX_STATUS_BYTES: usize = 64 << 10;
/// Largest front message read, bytes.
pub const MAX_FRONT_BYTES: usize = 256 << 10;
/// Front members kept per run.
pub const MAX_POINTS: usize = 1000;
/// Variables, objectives or constraints of a front.
pub const MAX_NAMES: usize = 256;
/// Hypervolume samples kept per run (thinned beyond it, the last kept).
pub const MAX_CURVE: usize = 512;
/// Workers listed per run.
pub const MAX_WORKERS: usize = 64;
/// Refusal reasons and failure kinds kept per run.
pub const MAX_REASONS: usize = 32;
/// Longest text kept from the bus (names, labels), bytes.
pub const MAX_TEXT: usize = 64;
/// Largest count or generation believed.
pub const MAX_COUNT: u64 = 1 << 53;

/// Why a message was not taken in.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// Its seal is missing or does not prove that the run's coordinator sent it.
    Unverified,
    /// It is not a message of the schema, or a value is out of bounds.
    Malformed(String),
}

/// Whether `bytes` on `key_expr` carry `attachment` as the seal of run `run`'s coordinator.
pub fn sealed_by_run(run: &str, key_expr: &str, bytes: &[u8], attachment: Option<&[u8]>) -> bool {
    attachment.and_then(Seal::from_bytes).is_some_and(|seal| seal.opens(run, key_expr, bytes))
}

/// Text from the bus that may be shown: 1 to [`MAX_TEXT`] bytes of letters, digits and ` ._-<=+`,
/// starting with a letter or digit (so that no spreadsheet reads it as a formula).
pub fn safe_text(text: &str) -> bool {
    (1..=MAX_TEXT).contains(&text.len())
        && text.bytes().next().is_some_and(|b| b.is_ascii_alphanumeric())
        && text.bytes().all(|b| b.is_ascii_alphanumeric() || b" ._-<=+".contains(&b))
}

fn count(v: u64) -> Result<u64, String> {
    if v <= MAX_COUNT { Ok(v) } else { Err(format!("count {v} out of range")) }
}

fn finite(v: f64, what: &str) -> Result<f64, String> {
    if v.is_finite() { Ok(v) } else { Err(format!("{what} is not finite")) }
}

fn non_negative(v: f64, what: &str) -> Result<f64, String> {
    if v.is_finite() && v >= 0.0 { Ok(v) } else { Err(format!("{what} = {v} is not a non-negative number")) }
}

fn text(t: &str, what: &str) -> Result<String, String> {
    if safe_text(t) { Ok(t.to_string()) } else { Err(format!("{what} is not a safe name")) }
}

/// A JSON message from the bus of at most `max` bytes, or why not (`what` names it).
fn bounded_json<T: serde::de::DeserializeOwned>(bytes: &[u8], max: usize, what: &str) -> Result<T, String> {
    if bytes.len() > max {
        return Err(format!("{what} of {} bytes", bytes.len()));
    }
    serde_json::from_slice(bytes).map_err(|e| format!("{what}: {e}"))
}

/// The bus's counters of a run, checked.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BusView {
    pub leases: u64,
    pub results: u64,
    pub duplicates: u64,
    pub late: u64,
    pub mismatches: u64,
    pub poisoned: u64,
    pub speculated: u64,
    /// Re-queued candidates by cause.
    pub requeued: BTreeMap<&'static str, u64>,
    pub refused: BTreeMap<String, u64>,
    pub refused_total: u64,
    pub workers_present: Option<u64>,
    pub workers: Vec<WorkerRow>,
    pub deaths: Option<u64>,
}

/// A status, checked: what the page is shown of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Status {
    pub problem: String,
    pub generation: u64,
    pub generations: u64,
    pub evaluations: u64,
    pub evaluation_budget: Option<u64>,
    pub evaluations_per_s_mean: f64,
    pub hypervolume: f64,
    pub n_feasible: u64,
    pub workers: Option<u64>,
    pub elapsed_s: f64,
    pub finished: bool,
    pub stalled: bool,
    pub study: Option<String>,
    pub job: Option<u64>,
    pub jobs: Option<u64>,
    pub label: Option<String>,
    pub failed: u64,
    #[serde(skip)]
    pub seq: Option<u64>,
    pub bus: Option<BusView>,
}

impl Status {
    /// A status of run `run` from its bytes on `key_expr` and their attachment.
    pub fn open(run: &str, key_expr: &str, bytes: &[u8], attachment: Option<&[u8]>) -> Result<Status, Refusal> {
        if bytes.is_empty() || bytes.len() > MAX_STATUS_BYTES {
            return Err(Refusal::Malformed(format!("status of {} bytes", bytes.len())));
        }
        if !sealed_by_run(run, key_expr, bytes, attachment) {
            return Err(Refusal::Unverified);
        }
        Status::parse(bytes).map_err(Refusal::Malformed)
    }

    /// A status from its bytes, checked (its seal is [`Status::open`]'s).
    pub fn parse(bytes: &[u8]) -> Result<Status, String> {
        let raw: StatusMessage = bounded_json(bytes, MAX_STATUS_BYTES, "status")?;
        let bus = raw.bus.map(check_bus).transpose()?;
        let generation = count(raw.generation)?;
        let generations = count(raw.generations)?;
        if generation > generations {
            return Err(format!("generation {generation} of {generations}"));
        }
        Ok(Status {
            problem: text(&raw.problem, "problem")?,
            generation,
            generations,
            evaluations: count(raw.evaluations)?,
            evaluation_budget: raw.evaluation_budget.map(count).transpose()?,
            evaluations_per_s_mean: non_negative(raw.evaluations_per_s, "evaluations_per_s")?,
            hypervolume: finite(raw.hypervolume, "hypervolume")?,
            n_feasible: count(raw.n_feasible)?,
            workers: raw.workers.map(count).transpose()?,
            elapsed_s: non_negative(raw.elapsed_s, "elapsed_s")?,
            finished: raw.finished,
            stalled: raw.stalled,
            study: raw.study.filter(|s| crate::live::valid_study_id(s)),
            job: raw.job.map(count).transpose()?,
            jobs: raw.jobs.map(count).transpose()?,
            label: raw.label.map(|l| text(&l, "label")).transpose()?,
            failed: raw.failed.map(count).transpose()?.unwrap_or(0),
            seq: raw.seq,
            bus,
        })
    }
}

fn check_bus(raw: BusSection) -> Result<BusView, String> {
    if raw.refused.len() > MAX_REASONS {
        return Err("too many refusal reasons".into());
    }
    let mut refused = BTreeMap::new();
    for (reason, n) in raw.refused {
        refused.insert(text(&reason, "refusal reason")?, count(n)?);
    }
    let requeued: BTreeMap<&'static str, u64> = [
        ("deadline", raw.requeued_deadline),
        ("lost worker", raw.requeued_lost_worker),
        ("router lost", raw.requeued_router_lost),
        ("returned without", raw.requeued_returned_without),
        ("stalled", raw.requeued_stalled),
    ]
    .into_iter()
    .map(|(k, v)| count(v).map(|v| (k, v)))
    .collect::<Result<_, _>>()?;
    let (workers_present, workers, deaths) = match raw.workers {
        Some(w) => {
            if w.workers.len() > MAX_WORKERS {
                return Err(format!("{} workers listed", w.workers.len()));
            }
            let mut rows = Vec::with_capacity(w.workers.len());
            for row in w.workers {
                if !protocol::valid_worker_name(&row.name) {
                    return Err("a worker name that is not one".into());
                }
                rows.push(WorkerRow {
                    leases: count(row.leases)?,
                    candidates_leased: count(row.candidates_leased)?,
                    results: count(row.results)?,
                    results_per_s: non_negative(row.results_per_s, "results_per_s")?,
                    name: row.name,
                });
            }
            count(w.untracked)?;
            (Some(count(w.present)?), rows, Some(count(w.deaths)?))
        }
        None => (None, Vec::new(), None),
    };
    Ok(BusView {
        leases: count(raw.leases)?,
        results: count(raw.results)?,
        duplicates: count(raw.duplicates)?,
        late: count(raw.late)?,
        mismatches: count(raw.mismatches)?,
        poisoned: count(raw.poisoned)?,
        speculated: count(raw.speculated)?,
        requeued,
        refused_total: refused.values().fold(0u64, |a, b| a.saturating_add(*b)),
        refused,
        workers_present,
        workers,
        deaths,
    })
}

/// A front of run `run` from its bytes on `key_expr` and their attachment.
pub fn open_front(run: &str, key_expr: &str, bytes: &[u8], attachment: Option<&[u8]>) -> Result<FrontMessage, Refusal> {
    if bytes.is_empty() || bytes.len() > MAX_FRONT_BYTES {
        return Err(Refusal::Malformed(format!("front of {} bytes", bytes.len())));
    }
    if !sealed_by_run(run, key_expr, bytes, attachment) {
        return Err(Refusal::Unverified);
    }
    parse_front(bytes).map_err(Refusal::Malformed)
}

/// A front from its bytes, checked (its seal is [`open_front`]'s).
pub fn parse_front(bytes: &[u8]) -> Result<FrontMessage, String> {
    let front: FrontMessage = bounded_json(bytes, MAX_FRONT_BYTES, "front")?;
    let names = [&front.variables, &front.objectives, &front.constraints];
    if names.iter().any(|n| n.len() > MAX_NAMES) || front.objectives.is_empty() {
        return Err("front: bad number of names".into());
    }
    if let Some(bad) = names.iter().flat_map(|n| n.iter()).find(|n| !safe_text(n)) {
        return Err(format!("front: a name of {} bytes that is not safe", bad.len()));
    }
    if front.points.len() > MAX_POINTS || front.points.len() as u64 > front.total {
        return Err(format!("front: {} points of {}", front.points.len(), front.total));
    }
    for p in &front.points {
        let lengths = (p.x.len(), p.f.len(), p.g.len());
        if lengths != (front.variables.len(), front.objectives.len(), front.constraints.len()) {
            return Err("front: a point of the wrong shape".into());
        }
        if p.i >= front.total || !p.x.iter().chain(&p.f).chain(&p.g).all(|v| v.is_finite()) {
            return Err("front: a point out of range".into());
        }
    }
    if front.history.len() > MAX_CURVE || !front.history.iter().flatten().all(|v| v.is_finite()) {
        return Err("front: bad history".into());
    }
    if front.chosen.is_some_and(|c| c >= front.total) {
        return Err("front: bad chosen design".into());
    }
    count(front.generation)?;
    Ok(front)
}
