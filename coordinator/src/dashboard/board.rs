//! What the dashboard knows of the runs on the bus: a pure, bounded struct fed by samples (with
//! the time as an argument). A status or front is believed only when its seal opens against the
//! run id, and a meta only when it opens ([`protocol::open_meta`]); what does not is dropped and
//! counted. Places on the board go by [`super::places`]. What the page is shown is
//! [`super::views`]'.

use std::collections::{BTreeMap, VecDeque};

use indexmap::IndexMap;
use serde::Serialize;

use common::problems::ProblemSpec;
use protocol::keys;

use super::messages::{self, MAX_COUNT, MAX_CURVE, Refusal, Status};
use super::places::{self, Admission, Hold, Newcomer, Standing};
use crate::live::messages::FrontMessage;
use crate::tap::Sample;

pub use super::places::MAX_RUNS;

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

/// A run as the dashboard knows it.
#[derive(Debug)]
pub struct Run {
    pub phase: Phase,
    pub status: Option<Status>,
    pub front: Option<FrontMessage>,
    /// The run's problem, from its meta: what a clicked design is simulated with.
    pub problem: Option<ProblemSpec>,
    /// Hypervolume against evaluations.
    pub(super) curve: BTreeMap<u64, f64>,
    /// (elapsed s, evaluations) of recent statuses, for the current rate.
    rate: VecDeque<(f64, u64)>,
    pub malformed: u64,
    /// Its messages whose seal did not open (forgeries, or not the run's own).
    pub unverified: u64,
    /// Bumped on every change; `front_version` on every new front.
    pub version: u64,
    pub front_version: u64,
    pub(super) first_seen_s: f64,
    /// When a status or front of it last verified (never: `None`), and when it last did anything
    /// that counts for its place.
    verified_s: Option<f64>,
    active_s: f64,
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
            unverified: 0,
            version: 0,
            front_version: 0,
            first_seen_s: now_s,
            verified_s: None,
            active_s: now_s,
            meta_asked_s: None,
            front_asked_s: None,
            gone: false,
        }
    }

    fn ended(&self) -> bool {
        matches!(self.phase, Phase::Finished | Phase::Lost)
    }

    /// How strongly it holds its place at `now_s`.
    pub fn hold(&self, now_s: f64) -> Hold {
        Hold::of(self.verified_s, self.ended(), now_s)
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
    pub(super) fn current_rate(&self) -> Option<f64> {
        let &(t1, e1) = self.rate.back()?;
        let &(t0, e0) = self.rate.iter().find(|(t, _)| t1 - t <= 5.0).filter(|(t, _)| *t < t1)?;
        Some(e1.saturating_sub(e0) as f64 / (t1 - t0))
    }

    fn apply_status(&mut self, status: Status) -> bool {
        if let (Some(new), Some(old)) = (status.seq, self.status.as_ref().and_then(|s| s.seq))
            && new <= old
        {
            return false; // overtaken by a newer one, or replayed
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

    fn apply_front(&mut self, front: FrontMessage) -> bool {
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

/// A message of a run, verified and checked (a status is the larger: boxed).
enum Verified {
    Status(Box<Status>),
    Front(FrontMessage),
}

/// The runs, and what was refused.
#[derive(Debug, Default)]
pub struct Board {
    pub runs: IndexMap<String, Run>,
    /// Messages refused (unreadable, out of bounds, unsafe names), over all runs.
    pub malformed: u64,
    /// Messages whose seal did not open, and metas that did not, over all runs.
    pub unverified: u64,
    /// Runs not kept because [`MAX_RUNS`] were and none owed its place (see [`super::places`]).
    pub runs_refused: u64,
    /// Bumped on every change.
    pub version: u64,
}

impl Board {
    /// The run `id`, given a place if the rules of [`super::places`] owe it one (`verified`: it
    /// brings a verified message, not just a token).
    fn run_mut(&mut self, now_s: f64, id: &str, verified: bool) -> Option<&mut Run> {
        if !self.runs.contains_key(id) {
            let standings: Vec<Standing> = self
                .runs
                .iter()
                .map(|(k, r)| Standing {
                    owner: protocol::identity::owner_of(k).unwrap_or_default(),
                    hold: r.hold(now_s),
                    last_active_s: r.active_s,
                })
                .collect();
            let newcomer = Newcomer { owner: protocol::identity::owner_of(id).unwrap_or_default(), verified };
            match places::admit(&standings, newcomer) {
                Admission::Free => {}
                Admission::Evict(i) => {
                    self.runs.shift_remove_index(i);
                }
                Admission::Refused => {
                    self.runs_refused += 1;
                    self.version += 1;
                    return None;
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

    fn refuse(&mut self, id: Option<&str>, why: Refusal) {
        let run = id.and_then(|id| self.runs.get_mut(id));
        match why {
            Refusal::Unverified => {
                self.unverified += 1;
                if let Some(r) = run {
                    r.unverified += 1;
                }
            }
            Refusal::Malformed(_) => {
                self.malformed += 1;
                if let Some(r) = run {
                    r.malformed += 1;
                }
            }
        }
        self.version += 1;
    }

    /// Takes one sample in at `now_s` (seconds on the dashboard's clock).
    pub fn apply(&mut self, now_s: f64, sample: Sample) {
        match sample {
            Sample::Announced { run, meta } => {
                if !protocol::valid_run_id(&run) {
                    return self.refuse(None, Refusal::Malformed("not a run id".into()));
                }
                let Some(r) = self.run_mut(now_s, &run, false) else { return };
                r.gone = false;
                r.active_s = r.active_s.max(now_s);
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
            Sample::Put { key, bytes, attachment } => {
                let Some((run, leaf)) = keys::run_and_leaf(&key) else {
                    return self.refuse(None, Refusal::Malformed("not a run's key".into()));
                };
                let run = run.to_string();
                let attachment = attachment.as_deref();
                let message = match leaf {
                    "status" => Status::open(&run, &key, &bytes, attachment).map(|s| Verified::Status(Box::new(s))),
                    "front" => messages::open_front(&run, &key, &bytes, attachment).map(Verified::Front),
                    _ => return,
                };
                let message = match message {
                    Ok(m) => m,
                    Err(why) => return self.refuse(Some(&run), why),
                };
                let Some(r) = self.run_mut(now_s, &run, true) else { return };
                r.verified_s = Some(now_s);
                r.active_s = now_s;
                let applied = match message {
                    Verified::Status(s) => r.apply_status(*s),
                    Verified::Front(f) => r.apply_front(f),
                };
                if applied {
                    self.changed(&run);
                }
            }
        }
    }

    /// Takes a run's meta (the protocol's `Meta` message) in: its problem, if the meta opens
    /// (signed by the key the run id certifies, naming the run, its digest its problem's) and is a
    /// problem this program can build within the budget.
    pub fn apply_meta(&mut self, run: &str, bytes: &[u8]) {
        let meta = match protocol::open_meta(run, bytes) {
            Ok(m) => m,
            Err(_) => return self.refuse(Some(run), Refusal::Unverified),
        };
        if let Err(e) = meta.problem.check_budget() {
            return self.refuse(Some(run), Refusal::Malformed(e.to_string()));
        }
        if let Some(r) = self.runs.get_mut(run) {
            r.problem = Some(meta.problem);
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
}

#[cfg(test)]
pub(super) mod tests {
    use serde_json::{Value, json};

    use protocol::identity::{Identity, Seal, run_id};

    use super::*;
    use crate::dashboard::messages::MAX_STATUS_BYTES;

    /// A run's key pair and id (owner `open`), from a seed.
    pub struct TestRun {
        pub identity: Identity,
        pub id: String,
    }

    impl TestRun {
        pub fn new(seed: u8, owner: &str) -> Self {
            let identity = Identity::from_seed(&[seed; 32]);
            let id = run_id(owner, &identity.public());
            Self { identity, id }
        }

        /// A put on the run's `leaf` key, sealed by `signer` (the run itself, or a forger).
        pub fn put_signed_by(&self, signer: &Identity, leaf: &str, bytes: Vec<u8>) -> Sample {
            let key = format!("suspension-opt/{}/{leaf}", self.id);
            let seal = Seal::new(signer, &key, &bytes).to_bytes();
            Sample::Put { key, bytes, attachment: Some(seal) }
        }

        pub fn put(&self, leaf: &str, bytes: Vec<u8>) -> Sample {
            self.put_signed_by(&self.identity, leaf, bytes)
        }

        pub fn status(&self, generation: u64, finished: bool, seq: u64) -> Sample {
            self.put("status", status_json(generation, finished, seq).to_string().into_bytes())
        }
    }

    pub fn status_json(generation: u64, finished: bool, seq: u64) -> Value {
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
        let more = json!({"stalled": false, "seq": seq, "label": "passive", "study": "0123456789abcdef0123456789abcdef",
            "job": 0, "jobs": 3, "bus": bus});
        s.as_object_mut().unwrap().extend(more.as_object().unwrap().clone());
        s
    }

    pub fn front_json(generation: u64, n: u64) -> Value {
        json!({
            "generation": generation, "variables": ["k_s", "c_s"], "objectives": ["max_seat_acc", "max_roll"],
            "constraints": ["tyre_deflection"], "total": n,
            "points": (0..n).map(|i| json!({"i": i, "x": [1.0, 2.0], "f": [i as f64, 1.0 / (1.0 + i as f64)], "g": [-0.1]})).collect::<Vec<_>>(),
            "history": [[20.0, 0.1]], "finished": false, "chosen": null, "pick": null,
        })
    }

    fn announced(run: &TestRun) -> Sample {
        Sample::Announced { run: run.id.clone(), meta: None }
    }

    #[test]
    fn statuses_and_fronts_make_a_run_that_finishes_and_stays() {
        let run = TestRun::new(1, "open");
        let id = run.id.as_str();
        let mut b = Board::default();
        b.apply(0.0, announced(&run));
        assert_eq!(b.runs[id].phase, Phase::Announced);
        b.apply(1.0, run.status(1, false, 1));
        b.apply(1.5, run.status(3, false, 3));
        b.apply(1.6, run.status(2, false, 2)); // overtaken: ignored
        let r = &b.runs[id];
        assert_eq!((r.phase, r.status.as_ref().unwrap().generation), (Phase::Running, 3));
        assert_eq!(r.current_rate(), Some(40.0 / 1.0));
        let bus = r.status.as_ref().unwrap().bus.as_ref().unwrap();
        assert_eq!((bus.refused_total, bus.deaths, bus.workers.len()), (2, Some(1), 1));
        b.apply(2.0, run.put("front", front_json(3, 5).to_string().into_bytes()));
        assert_eq!(b.runs[id].front.as_ref().unwrap().points.len(), 5);
        assert_eq!(b.runs[id].front_version, 1);
        b.apply(3.0, run.status(10, true, 4));
        b.apply(3.1, Sample::Vanished { run: run.id.clone() });
        assert_eq!(b.runs[id].phase, Phase::Finished, "a finished run that leaves stays finished");
        assert_eq!((b.malformed, b.unverified), (0, 0));
    }

    #[test]
    fn a_run_that_vanishes_before_its_end_is_lost_and_comes_back_with_its_token() {
        let run = TestRun::new(1, "open");
        let mut b = Board::default();
        b.apply(0.0, run.status(2, false, 1));
        b.apply(1.0, Sample::Vanished { run: run.id.clone() });
        assert_eq!(b.runs[&run.id].phase, Phase::Lost);
        b.apply(2.0, announced(&run));
        assert_eq!(b.runs[&run.id].phase, Phase::Running);
    }

    #[test]
    fn a_forged_status_or_front_is_dropped_counted_and_never_shown_as_the_runs() {
        let run = TestRun::new(1, "alice");
        let forger = Identity::from_seed(&[66; 32]);
        let mut b = Board::default();
        b.apply(0.0, run.status(2, false, 5));
        let real = b.runs[&run.id].status.clone();
        // What a coordinator credential (or anyone on an open router) can put on the run's keys.
        let mut lie = status_json(9, true, 99);
        lie["hypervolume"] = json!(123.0);
        let lie = lie.to_string().into_bytes();
        let key = format!("suspension-opt/{}/status", run.id);
        b.apply(1.0, run.put_signed_by(&forger, "status", lie.clone()));
        b.apply(1.0, Sample::Put { key: key.clone(), bytes: lie.clone(), attachment: None });
        b.apply(1.0, Sample::Put { key: key.clone(), bytes: lie.clone(), attachment: Some(vec![7; 96]) });
        // The run's own seal, lifted from another message (its front) onto this one.
        let front = front_json(1, 2).to_string().into_bytes();
        let Sample::Put { attachment: lifted, .. } = run.put("front", front.clone()) else { unreachable!() };
        b.apply(1.0, Sample::Put { key: key.clone(), bytes: lie.clone(), attachment: lifted.clone() });
        b.apply(1.0, Sample::Put { key: key.clone(), bytes: front.clone(), attachment: lifted });
        b.apply(1.0, run.put_signed_by(&forger, "front", front));
        assert_eq!((b.unverified, b.runs[&run.id].unverified, b.malformed), (6, 6, 0));
        assert_eq!(b.runs[&run.id].status, real, "the forgeries changed nothing");
        assert!(b.runs[&run.id].front.is_none());
        // A replay of the run's own older status is dropped by its sequence number.
        b.apply(2.0, run.status(1, false, 4));
        assert_eq!(b.runs[&run.id].status, real);
        // Forgeries for a run not on the board make no run.
        let other = TestRun::new(2, "alice");
        b.apply(3.0, other.put_signed_by(&forger, "status", lie));
        assert!(!b.runs.contains_key(&other.id));
        assert_eq!(b.unverified, 7);
    }

    #[test]
    fn a_meta_that_does_not_open_is_dropped_and_counted() {
        let run = TestRun::new(1, "open");
        let mut b = Board::default();
        b.apply(0.0, Sample::Announced { run: run.id.clone(), meta: Some(b"not a meta".to_vec()) });
        assert!(b.runs[&run.id].problem.is_none());
        assert_eq!(b.runs[&run.id].unverified, 1);
    }

    #[test]
    fn malformed_and_hostile_messages_are_counted_never_kept() {
        let run = TestRun::new(1, "open");
        let id = run.id.as_str();
        let mut b = Board::default();
        b.apply(0.0, run.status(1, false, 1));
        let good = b.runs[id].status.clone();
        let mut hostile = vec![b"not json".to_vec(), vec![b'{'; MAX_STATUS_BYTES + 1]];
        for (field, value) in [
            ("problem", json!("<img src=x onerror=alert(1)>")),
            ("generation", json!(11)),
            ("hypervolume", json!("NaN")),
            ("evaluations", json!(-1)),
            ("elapsed_s", json!(-3.0)),
            ("label", json!("=HYPERLINK(1)")),
        ] {
            let mut v = status_json(1, false, 9);
            v[field] = value;
            hostile.push(v.to_string().into_bytes());
        }
        let mut v = status_json(1, false, 9);
        v["bus"]["workers"]["workers"][0]["name"] = json!("<script>");
        hostile.push(v.to_string().into_bytes());
        let n = hostile.len() as u64;
        for h in hostile {
            b.apply(1.0, run.put("status", h));
        }
        let mut f = front_json(1, 3);
        f["variables"][0] = json!("\"><svg onload=alert(1)>");
        b.apply(1.0, run.put("front", f.to_string().into_bytes()));
        let mut f = front_json(1, 3);
        f["points"][1]["x"] = json!([1.0]);
        b.apply(1.0, run.put("front", f.to_string().into_bytes()));
        let mut f = front_json(1, 3);
        f["total"] = json!(2);
        b.apply(1.0, run.put("front", f.to_string().into_bytes()));
        let mut f = front_json(1, 3);
        f["pick"] = json!("=cmd|' /C calc'!A0");
        b.apply(1.0, run.put("front", f.to_string().into_bytes()));
        assert_eq!((b.malformed, b.unverified), (n + 4, 0), "sealed by the run, and still refused");
        assert_eq!(b.runs[id].malformed, n + 4);
        assert_eq!(b.runs[id].status, good, "nothing of them kept");
        assert!(b.runs[id].front.is_none());
        b.apply(1.0, Sample::Put { key: "suspension-opt/not-a-run/status".into(), bytes: vec![], attachment: None });
        assert_eq!(b.malformed, n + 5);
        assert_eq!(b.runs.len(), 1);
    }

    #[test]
    fn a_runs_meta_and_front_are_asked_for_every_5_s_while_its_coordinator_is_there() {
        let run = TestRun::new(1, "open");
        let id = run.id.clone();
        let mut b = Board::default();
        b.apply(0.0, announced(&run));
        assert_eq!(b.wanted(0.0), (vec![id.clone()], vec![id.clone()]));
        assert_eq!(b.wanted(1.0), (vec![], vec![]), "not again so soon");
        b.apply(2.0, run.put("front", front_json(1, 2).to_string().into_bytes()));
        b.apply(4.0, run.status(10, true, 1));
        assert_eq!(b.wanted(6.0), (vec![id.clone()], vec![]), "a finished run is still asked for its meta");
        b.apply(7.0, Sample::Vanished { run: id });
        assert_eq!(b.wanted(20.0), (vec![], vec![]), "nobody left to ask");
    }

    #[test]
    fn forty_fake_runs_do_not_push_a_real_run_off_the_board() {
        let real = TestRun::new(1, "open");
        let fakes: Vec<TestRun> = (0..40).map(|i| TestRun::new(100 + i, "open")).collect();
        let mut b = Board::default();
        b.apply(0.0, announced(&real));
        b.apply(0.5, real.status(1, false, 1));
        // Forty tokens, then forty runs that each publish verified statuses of their own.
        for (i, fake) in fakes.iter().enumerate() {
            b.apply(1.0 + i as f64 * 0.01, announced(fake));
        }
        assert!(b.runs.contains_key(&real.id));
        assert_eq!(b.runs.len(), MAX_RUNS);
        for (i, fake) in fakes.iter().enumerate() {
            b.apply(2.0 + i as f64 * 0.01, fake.status(1, false, 1));
        }
        assert!(b.runs.contains_key(&real.id), "the real run keeps its place");
        assert_eq!(b.runs.len(), MAX_RUNS);
        assert!(b.runs.values().all(|r| r.hold(3.0) == Hold::Active), "the tokens alone gave way");
        assert_eq!(b.runs_refused, 40 - 31, "tokens gave way to tokens; verified runs beyond the places are refused");
        // The real run goes on being shown.
        b.apply(4.0, real.status(2, false, 2));
        assert_eq!(b.runs[&real.id].status.as_ref().unwrap().generation, 2);
    }

    #[test]
    fn a_real_run_that_comes_after_forty_announced_fakes_gets_a_place() {
        let real = TestRun::new(1, "open");
        let mut b = Board::default();
        for i in 0..40 {
            b.apply(i as f64 * 0.01, announced(&TestRun::new(100 + i, "open")));
        }
        b.apply(1.0, announced(&real));
        assert!(b.runs.contains_key(&real.id), "a token takes the place of the least recently active token");
        for i in 0..40 {
            b.apply(2.0 + i as f64 * 0.01, announced(&TestRun::new(150 + i, "open")));
        }
        assert!(!b.runs.contains_key(&real.id), "and gives its own up to newer tokens");
        b.apply(1.5, real.status(1, false, 1));
        assert!(b.runs.contains_key(&real.id), "its verified status takes a place held by a token only");
        assert_eq!(b.runs.len(), MAX_RUNS);
    }

    #[test]
    fn an_owner_flooding_the_board_with_verified_runs_yields_places_to_another_owner() {
        let mut b = Board::default();
        for i in 0..40 {
            b.apply(i as f64 * 0.01, TestRun::new(100 + i, "mallory").status(1, false, 1));
        }
        let alice = TestRun::new(1, "alice");
        b.apply(1.0, alice.status(1, false, 1));
        assert!(b.runs.contains_key(&alice.id));
        assert_eq!(b.runs.len(), MAX_RUNS);
    }

    #[test]
    fn ended_runs_make_room_for_verified_newcomers() {
        let mut b = Board::default();
        let runs: Vec<TestRun> = (0..MAX_RUNS as u8).map(|i| TestRun::new(10 + i, "open")).collect();
        for r in &runs {
            b.apply(0.0, r.status(1, false, 1));
        }
        let late = TestRun::new(1, "open");
        b.apply(1.0, late.status(1, false, 1));
        assert!(!b.runs.contains_key(&late.id), "every place is held by an active run");
        b.apply(1.0, Sample::Vanished { run: runs[5].id.clone() });
        b.apply(1.0, late.status(1, false, 2));
        assert!(b.runs.contains_key(&late.id) && !b.runs.contains_key(&runs[5].id));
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
