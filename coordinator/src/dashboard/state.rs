//! What the dashboard knows of the runs on the bus: a pure, bounded struct fed by samples (with
//! the time as an argument) and read as JSON views for the page. Everything from the bus is
//! parsed into typed messages and checked (sizes, counts, finite numbers, names of a safe
//! alphabet) before it is kept; a message that fails is dropped and counted, never shown.

use std::collections::{BTreeMap, VecDeque};

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use common::problems::ProblemSpec;
use protocol;

use protocol::keys;

use crate::tap::Sample;

/// Runs kept at once: beyond it the oldest ended run is forgotten, or the new run ignored.
pub const MAX_RUNS: usize = 32;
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
const MAX_COUNT: u64 = 1 << 53;

/// Where a run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Its coordinator token is there; no status yet.
    Announced,
    Running,
    Finished,
    /// It vanished from the bus before its last generation.
    Lost,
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

/// A worker row of a status, as the coordinator's bus sends it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerRow {
    pub name: String,
    pub leases: u64,
    pub candidates_leased: u64,
    pub results: u64,
    pub results_per_s: f64,
}

#[derive(Deserialize)]
struct RawWorkers {
    present: u64,
    workers: Vec<WorkerRow>,
    deaths: u64,
    untracked: u64,
}

#[derive(Deserialize)]
struct RawBus {
    leases: u64,
    results: u64,
    duplicates: u64,
    late: u64,
    requeued_deadline: u64,
    requeued_lost_worker: u64,
    requeued_router_lost: u64,
    requeued_returned_without: u64,
    requeued_stalled: u64,
    mismatches: u64,
    poisoned: u64,
    speculated: u64,
    refused: BTreeMap<String, u64>,
    workers: Option<RawWorkers>,
}

/// A status message (`suspension-opt/RUN/status`), as it comes.
#[derive(Deserialize)]
struct RawStatus {
    problem: String,
    generation: u64,
    generations: u64,
    evaluations: u64,
    evaluations_per_s: f64,
    hypervolume: f64,
    n_feasible: u64,
    workers: Option<u64>,
    elapsed_s: f64,
    finished: bool,
    #[serde(default)]
    stalled: bool,
    study: Option<String>,
    job: Option<u64>,
    jobs: Option<u64>,
    label: Option<String>,
    evaluation_budget: Option<u64>,
    failed: Option<u64>,
    seq: Option<u64>,
    bus: Option<RawBus>,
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

/// A status, checked.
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

/// A JSON message from the bus of at most `max` bytes, or why not (`what` names it).
fn bounded_json<T: serde::de::DeserializeOwned>(bytes: &[u8], max: usize, what: &str) -> Result<T, String> {
    if bytes.len() > max {
        return Err(format!("{what} of {} bytes", bytes.len()));
    }
    serde_json::from_slice(bytes).map_err(|e| format!("{what}: {e}"))
}

impl Status {
    pub fn parse(bytes: &[u8]) -> Result<Status, String> {
        let raw: RawStatus = bounded_json(bytes, MAX_STATUS_BYTES, "status")?;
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

fn check_bus(raw: RawBus) -> Result<BusView, String> {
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

/// One front member.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Its index in the whole front (the order of `front.csv`).
    pub i: u64,
    pub x: Vec<f64>,
    pub f: Vec<f64>,
    pub g: Vec<f64>,
}

/// A front message (`suspension-opt/RUN/front`), checked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Front {
    pub generation: u64,
    pub variables: Vec<String>,
    pub objectives: Vec<String>,
    pub constraints: Vec<String>,
    /// Members of the whole front (`points` may be an even selection of them).
    pub total: u64,
    pub points: Vec<Point>,
    pub history: Vec<[f64; 2]>,
    pub finished: bool,
    /// Index (in the whole front) of the chosen design, on the last front of a suspension run.
    pub chosen: Option<u64>,
    pub pick: Option<String>,
}

impl Front {
    pub fn parse(bytes: &[u8]) -> Result<Front, String> {
        let front: Front = bounded_json(bytes, MAX_FRONT_BYTES, "front")?;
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
        if front.chosen.is_some_and(|c| c >= front.total) || front.pick.as_deref().is_some_and(|p| !safe_text(p)) {
            return Err("front: bad chosen design".into());
        }
        count(front.generation)?;
        Ok(front)
    }
}

/// A run as the dashboard knows it.
#[derive(Debug)]
pub struct Run {
    pub phase: Phase,
    pub status: Option<Status>,
    pub front: Option<Front>,
    /// The run's problem, from its meta: what a clicked design is simulated with.
    pub problem: Option<ProblemSpec>,
    /// Hypervolume against evaluations.
    curve: BTreeMap<u64, f64>,
    /// (elapsed s, evaluations) of recent statuses, for the current rate.
    rate: VecDeque<(f64, u64)>,
    pub malformed: u64,
    /// Bumped on every change; `front_version` on every new front.
    pub version: u64,
    pub front_version: u64,
    first_seen_s: f64,
    pub meta_asked_s: Option<f64>,
    pub front_asked_s: Option<f64>,
    /// Its coordinator token vanished: nobody is left to ask.
    gone: bool,
}

impl Run {
    fn new(now_s: f64) -> Self {
        Run {
            phase: Phase::Announced,
            status: None,
            front: None,
            problem: None,
            curve: BTreeMap::new(),
            rate: VecDeque::new(),
            malformed: 0,
            version: 0,
            front_version: 0,
            first_seen_s: now_s,
            meta_asked_s: None,
            front_asked_s: None,
            gone: false,
        }
    }

    fn ended(&self) -> bool {
        matches!(self.phase, Phase::Finished | Phase::Lost)
    }

    fn add_curve(&mut self, evaluations: u64, hypervolume: f64) {
        self.curve.insert(evaluations, hypervolume);
        if self.curve.len() > MAX_CURVE {
            let last = self.curve.last_key_value().map(|(k, _)| *k);
            let keep: Vec<u64> = self.curve.keys().copied().step_by(2).chain(last).collect();
            self.curve.retain(|k, _| keep.contains(k));
        }
    }

    /// Evaluations per second over the statuses of the last 5 s of the run's own clock.
    fn current_rate(&self) -> Option<f64> {
        let &(t1, e1) = self.rate.back()?;
        let &(t0, e0) = self.rate.iter().find(|(t, _)| t1 - t <= 5.0).filter(|(t, _)| *t < t1)?;
        Some(e1.saturating_sub(e0) as f64 / (t1 - t0))
    }

    fn apply_status(&mut self, status: Status) -> bool {
        if let (Some(new), Some(old)) = (status.seq, self.status.as_ref().and_then(|s| s.seq))
            && new <= old
        {
            return false; // overtaken by a newer one
        }
        self.add_curve(status.evaluations, status.hypervolume);
        if self.rate.back().is_none_or(|&(t, _)| status.elapsed_s > t) {
            self.rate.push_back((status.elapsed_s, status.evaluations));
            if self.rate.len() > 64 {
                self.rate.pop_front();
            }
        }
        self.phase = if status.finished { Phase::Finished } else { Phase::Running };
        self.status = Some(status);
        true
    }

    fn apply_front(&mut self, front: Front) -> bool {
        if self.front.as_ref().is_some_and(|f| f.generation > front.generation || (f.finished && !front.finished)) {
            return false;
        }
        for [e, hv] in &front.history {
            if *e >= 0.0 && *e <= MAX_COUNT as f64 {
                self.add_curve(*e as u64, *hv);
            }
        }
        self.front = Some(front);
        self.front_version += 1;
        true
    }
}

/// The runs, and what was refused.
#[derive(Debug, Default)]
pub struct Board {
    pub runs: IndexMap<String, Run>,
    /// Messages refused (unreadable, out of bounds, unsafe names), over all runs.
    pub malformed: u64,
    /// Runs not kept because [`MAX_RUNS`] were and none had ended.
    pub runs_refused: u64,
    /// Bumped on every change.
    pub version: u64,
}

impl Board {
    /// The run `id`, made if there is room.
    fn run_mut(&mut self, now_s: f64, id: &str) -> Option<&mut Run> {
        if !self.runs.contains_key(id) {
            if self.runs.len() >= MAX_RUNS {
                let oldest_ended = self.runs.iter().filter(|(_, r)| r.ended()).map(|(k, _)| k.clone()).next();
                match oldest_ended {
                    Some(k) => {
                        self.runs.shift_remove(&k);
                    }
                    None => {
                        self.runs_refused += 1;
                        return None;
                    }
                }
            }
            self.runs.insert(id.to_string(), Run::new(now_s));
        }
        self.runs.get_mut(id)
    }

    fn changed(&mut self, id: &str) {
        self.version += 1;
        if let Some(r) = self.runs.get_mut(id) {
            r.version = self.version;
        }
    }

    fn refuse(&mut self, id: Option<&str>) {
        self.malformed += 1;
        if let Some(r) = id.and_then(|id| self.runs.get_mut(id)) {
            r.malformed += 1;
        }
        self.version += 1;
    }

    /// Takes one sample in at `now_s` (seconds on the dashboard's clock).
    pub fn apply(&mut self, now_s: f64, sample: Sample) {
        match sample {
            Sample::Announced { run, meta } => {
                if !protocol::valid_run_id(&run) {
                    return self.refuse(None);
                }
                let Some(r) = self.run_mut(now_s, &run) else { return };
                r.gone = false;
                if r.phase == Phase::Lost {
                    r.phase = if r.status.is_some() { Phase::Running } else { Phase::Announced };
                }
                self.changed(&run);
                if let Some(bytes) = meta {
                    self.apply_meta(&run, &bytes);
                }
            }
            Sample::Vanished { run } => {
                if let Some(r) = self.runs.get_mut(&run) {
                    r.gone = true;
                    if !r.ended() {
                        // Its last front says so too, should the last status have been dropped.
                        let finished = r.status.as_ref().is_some_and(|s| s.finished)
                            || r.front.as_ref().is_some_and(|f| f.finished);
                        r.phase = if finished { Phase::Finished } else { Phase::Lost };
                        self.changed(&run);
                    }
                }
            }
            Sample::Put { key, bytes, .. } => {
                let Some((run, leaf)) = keys::run_and_leaf(&key) else { return self.refuse(None) };
                let run = run.to_string();
                let applied = match leaf {
                    "status" => {
                        Status::parse(&bytes).map(|s| self.run_mut(now_s, &run).is_some_and(|r| r.apply_status(s)))
                    }
                    "front" => {
                        Front::parse(&bytes).map(|f| self.run_mut(now_s, &run).is_some_and(|r| r.apply_front(f)))
                    }
                    _ => return,
                };
                match applied {
                    Ok(true) => self.changed(&run),
                    Ok(false) => {}
                    Err(_) => self.refuse(Some(&run)),
                }
            }
        }
    }

    /// Takes a run's meta (the protocol's `Meta` message) in: its problem, if it is a problem this
    /// program can build within the budget and the meta is the run's own.
    pub fn apply_meta(&mut self, run: &str, bytes: &[u8]) {
        // Signed by the key the run id certifies, naming the run, its digest its problem's.
        let problem = match protocol::open_meta(run, bytes) {
            Ok(m) if m.problem.check_budget().is_ok() => m.problem,
            _ => return self.refuse(Some(run)),
        };
        if let Some(r) = self.runs.get_mut(run) {
            r.problem = Some(problem);
            self.changed(run);
        }
    }

    /// Runs whose meta, or front, the feed should ask for at `now_s` (every 5 s at most, while
    /// the run's coordinator is on the bus, finished or not).
    pub fn wanted(&mut self, now_s: f64) -> (Vec<String>, Vec<String>) {
        let due = |asked: Option<f64>| asked.is_none_or(|t| now_s - t >= 5.0);
        let (mut metas, mut fronts) = (Vec::new(), Vec::new());
        for (id, r) in self.runs.iter_mut().filter(|(_, r)| !r.gone) {
            if r.problem.is_none() && due(r.meta_asked_s) {
                r.meta_asked_s = Some(now_s);
                metas.push(id.clone());
            }
            if r.front.is_none() && due(r.front_asked_s) {
                r.front_asked_s = Some(now_s);
                fronts.push(id.clone());
            }
        }
        (metas, fronts)
    }

    /// The page's view of a run (its front only with `with_front`).
    pub fn run_view(&self, id: &str, with_front: bool) -> Option<Value> {
        let r = self.runs.get(id)?;
        let kind = match &r.problem {
            Some(ProblemSpec::Suspension(s)) => Some(s.kind.name()),
            _ => None,
        };
        let limits: Vec<Value> = match &r.problem {
            Some(ProblemSpec::Suspension(s)) => s
                .constraints
                .iter()
                .map(|c| json!({"name": c.name, "metric": c.metric.name(), "limit": c.limit}))
                .collect(),
            _ => Vec::new(),
        };
        let mut view = json!({
            "id": id,
            "phase": r.phase,
            "version": r.version,
            "front_version": r.front_version,
            "first_seen_s": r.first_seen_s,
            "malformed": r.malformed,
            "status": r.status,
            "rate": r.current_rate(),
            "curve": r.curve.iter().map(|(e, h)| [*e as f64, *h]).collect::<Vec<_>>(),
            "kind": kind,
            "simulable": kind.is_some() && r.front.is_some(),
            "limits": limits,
            "front_generation": r.front.as_ref().map(|f| f.generation),
        });
        if with_front {
            view["front"] = serde_json::to_value(&r.front).unwrap_or_default();
        }
        Some(view)
    }

    /// Point `index` of run `id`'s front (its position in the front message), with the run's problem.
    pub fn point(&self, id: &str, index: usize) -> Option<(&ProblemSpec, &Point)> {
        let r = self.runs.get(id)?;
        Some((r.problem.as_ref()?, r.front.as_ref()?.points.get(index)?))
    }

    /// Run `id`'s front as CSV (the header of `front.csv`, one row per member shown).
    pub fn front_csv(&self, id: &str) -> Option<String> {
        let front = self.runs.get(id)?.front.as_ref()?;
        let mut out = csv::Writer::from_writer(Vec::new());
        let header: Vec<&String> = front.variables.iter().chain(&front.objectives).chain(&front.constraints).collect();
        out.write_record(header).ok()?;
        for p in &front.points {
            out.write_record(p.x.iter().chain(&p.f).chain(&p.g).map(f64::to_string)).ok()?;
        }
        String::from_utf8(out.into_inner().ok()?).ok()
    }
}

#[cfg(test)]
#[allow(clippy::vec_init_then_push)]
mod tests {
    use super::*;

    const RUN: &str = "open.0123456789abcdef0123456789abcdef";

    fn status(generation: u64, finished: bool, seq: u64) -> Sample {
        let workers = json!({"present": 1, "deaths": 1, "untracked": 0,
            "workers": [{"name": "w0-12-abcd", "leases": 3, "candidates_leased": 60, "results": 60, "results_per_s": 12.5}]});
        let bus = json!({"leases": 3, "results": 60, "duplicates": 0, "late": 0, "requeued_deadline": 0,
            "requeued_lost_worker": 4, "requeued_router_lost": 0, "requeued_returned_without": 0,
            "requeued_stalled": 0, "stalls": 0, "speculated": 0, "mismatches": 0, "poisoned": 0,
            "refused": {"foreign": 2}, "workers_seen": 2, "workers": workers});
        let mut s = json!({
            "problem": "suspension-passive", "generation": generation, "generations": 10,
            "evaluations": generation * 20, "evaluations_per_s": 100.0, "hypervolume": 0.1 * generation as f64,
            "n_feasible": 20, "workers": 2, "elapsed_s": generation as f64 * 0.5, "finished": finished,
        });
        let more =
            json!({"stalled": false, "seq": seq, "label": "passive", "study": RUN, "job": 0, "jobs": 3, "bus": bus});
        s.as_object_mut().unwrap().extend(more.as_object().unwrap().clone());
        put("status", s.to_string().into_bytes())
    }

    fn put(leaf: &str, bytes: Vec<u8>) -> Sample {
        Sample::Put { key: format!("suspension-opt/{RUN}/{leaf}"), bytes, attachment: None }
    }

    fn front(generation: u64, n: u64) -> Value {
        json!({
            "generation": generation, "variables": ["k_s", "c_s"], "objectives": ["max_seat_acc", "max_roll"],
            "constraints": ["tyre_deflection"], "total": n,
            "points": (0..n).map(|i| json!({"i": i, "x": [1.0, 2.0], "f": [i as f64, 1.0 / (1.0 + i as f64)], "g": [-0.1]})).collect::<Vec<_>>(),
            "history": [[20.0, 0.1]], "finished": false, "chosen": null, "pick": null,
        })
    }

    #[test]
    fn statuses_and_fronts_make_a_run_that_finishes_and_stays() {
        let mut b = Board::default();
        b.apply(0.0, Sample::Announced { run: RUN.into(), meta: None });
        assert_eq!(b.runs[RUN].phase, Phase::Announced);
        b.apply(1.0, status(1, false, 1));
        b.apply(1.5, status(3, false, 3));
        b.apply(1.6, status(2, false, 2)); // overtaken: ignored
        let r = &b.runs[RUN];
        assert_eq!((r.phase, r.status.as_ref().unwrap().generation), (Phase::Running, 3));
        assert_eq!(r.current_rate(), Some(40.0 / 1.0));
        let bus = r.status.as_ref().unwrap().bus.as_ref().unwrap();
        assert_eq!((bus.refused_total, bus.deaths, bus.workers.len()), (2, Some(1), 1));
        b.apply(2.0, put("front", front(3, 5).to_string().into_bytes()));
        assert_eq!(b.runs[RUN].front.as_ref().unwrap().points.len(), 5);
        assert_eq!(b.runs[RUN].front_version, 1);
        b.apply(3.0, status(10, true, 4));
        b.apply(3.1, Sample::Vanished { run: RUN.into() });
        assert_eq!(b.runs[RUN].phase, Phase::Finished, "a finished run that leaves stays finished");
        let csv = b.front_csv(RUN).unwrap();
        assert_eq!(csv.lines().count(), 6);
        assert!(csv.starts_with("k_s,c_s,max_seat_acc,max_roll,tyre_deflection\n"));
        let view = b.run_view(RUN, true).unwrap();
        assert_eq!(view["phase"], "finished");
        assert_eq!(view["front"]["points"].as_array().unwrap().len(), 5);
    }

    #[test]
    fn a_run_that_vanishes_before_its_end_is_lost_and_comes_back_with_its_token() {
        let mut b = Board::default();
        b.apply(0.0, status(2, false, 1));
        b.apply(1.0, Sample::Vanished { run: RUN.into() });
        assert_eq!(b.runs[RUN].phase, Phase::Lost);
        b.apply(2.0, Sample::Announced { run: RUN.into(), meta: None });
        assert_eq!(b.runs[RUN].phase, Phase::Running);
    }

    #[test]
    fn malformed_and_hostile_messages_are_counted_never_kept() {
        let mut b = Board::default();
        b.apply(0.0, status(1, false, 1));
        let good = b.runs[RUN].status.clone();
        let mut hostile = Vec::new();
        hostile.push(b"not json".to_vec());
        hostile.push(vec![b'{'; MAX_STATUS_BYTES + 1]);
        for (field, value) in [
            ("problem", json!("<img src=x onerror=alert(1)>")),
            ("generation", json!(11)),
            ("hypervolume", json!("NaN")),
            ("evaluations", json!(-1)),
            ("elapsed_s", json!(-3.0)),
            ("label", json!("=HYPERLINK(1)")),
        ] {
            let Sample::Put { bytes, .. } = status(1, false, 9) else { unreachable!() };
            let mut v: Value = serde_json::from_slice(&bytes).unwrap();
            v[field] = value;
            hostile.push(v.to_string().into_bytes());
        }
        let Sample::Put { bytes, .. } = status(1, false, 9) else { unreachable!() };
        let mut v: Value = serde_json::from_slice(&bytes).unwrap();
        v["bus"]["workers"]["workers"][0]["name"] = json!("<script>");
        hostile.push(v.to_string().into_bytes());
        let n = hostile.len() as u64;
        for h in hostile {
            b.apply(1.0, put("status", h));
        }
        let mut f = front(1, 3);
        f["variables"][0] = json!("\"><svg onload=alert(1)>");
        b.apply(1.0, put("front", f.to_string().into_bytes()));
        let mut f = front(1, 3);
        f["points"][1]["x"] = json!([1.0]);
        b.apply(1.0, put("front", f.to_string().into_bytes()));
        let mut f = front(1, 3);
        f["total"] = json!(2);
        b.apply(1.0, put("front", f.to_string().into_bytes()));
        assert_eq!(b.malformed, n + 3);
        assert_eq!(b.runs[RUN].malformed, n + 3);
        assert_eq!(b.runs[RUN].status, good, "nothing of them kept");
        assert!(b.runs[RUN].front.is_none());
        b.apply(1.0, Sample::Put { key: "suspension-opt/not-a-run/status".into(), bytes: vec![], attachment: None });
        assert_eq!(b.malformed, n + 4);
        assert_eq!(b.runs.len(), 1);
    }

    #[test]
    fn a_runs_meta_and_front_are_asked_for_every_5_s_while_its_coordinator_is_there() {
        let mut b = Board::default();
        b.apply(0.0, Sample::Announced { run: RUN.into(), meta: None });
        assert_eq!(b.wanted(0.0), (vec![RUN.to_string()], vec![RUN.to_string()]));
        assert_eq!(b.wanted(1.0), (vec![], vec![]), "not again so soon");
        b.apply(2.0, put("front", front(1, 2).to_string().into_bytes()));
        b.apply(4.0, status(10, true, 1));
        assert_eq!(b.wanted(6.0), (vec![RUN.to_string()], vec![]), "a finished run is still asked for its meta");
        b.apply(7.0, Sample::Vanished { run: RUN.into() });
        assert_eq!(b.wanted(20.0), (vec![], vec![]), "nobody left to ask");
    }

    #[test]
    fn runs_are_bounded_and_ended_ones_make_room() {
        let mut b = Board::default();
        let id = |i: usize| format!("open.{i:032x}");
        for i in 0..MAX_RUNS {
            b.apply(0.0, Sample::Announced { run: id(i), meta: None });
        }
        b.apply(0.0, Sample::Announced { run: id(1000), meta: None });
        assert_eq!((b.runs.len(), b.runs_refused), (MAX_RUNS, 1));
        b.apply(1.0, Sample::Vanished { run: id(5) });
        b.apply(1.0, Sample::Announced { run: id(1000), meta: None });
        assert_eq!(b.runs.len(), MAX_RUNS);
        assert!(b.runs.contains_key(&id(1000)) && !b.runs.contains_key(&id(5)));
    }

    #[test]
    fn the_hypervolume_curve_is_bounded_and_keeps_its_last_point() {
        let mut r = Run::new(0.0);
        for e in 0..5000 {
            r.add_curve(e, e as f64);
        }
        assert!(r.curve.len() <= MAX_CURVE);
        assert_eq!(r.curve.last_key_value(), Some((&4999, &4999.0)));
    }
}
