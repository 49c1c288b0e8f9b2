//! What a run shows live viewers (the dashboard, any Zenoh client) besides its status: the
//! current front as one bounded JSON message, published at most once a second and only when it
//! changed, and always at the run's end. Pure apart from the caller's clock: the time is an
//! argument. Nothing here feeds back into the run.
//!
//! - [`messages`]: the status and front messages as types, shared with the dashboard.

pub mod messages;

use std::hash::{Hash, Hasher};

use serde_json::Value;

use common::problems::Problem;

use crate::optimizer::{Individual, Nsga2Params};
use crate::report::pick::Pick;
use crate::run::RunState;
use messages::{FrontMessage, FrontPoint};

/// A study's id, which names the runs of one study for viewers (it steers nothing): 32 lowercase
/// hex digits.
pub fn valid_study_id(study: &str) -> bool {
    study.len() == 32 && study.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Most front members in one message (a larger front is thinned evenly; `total` tells).
pub const MAX_FRONT_POINTS: usize = 500;
/// Most hypervolume samples in one message (the history is thinned evenly, the last one kept).
pub const MAX_HISTORY_POINTS: usize = 256;
/// Largest front message, bytes: under Zenoh's batch and the protocol's receive limit.
pub const MAX_FRONT_BYTES: usize = 192 << 10;
/// No two fronts are published closer together than this, s.
pub const FRONT_PERIOD_S: f64 = 1.0;

/// Evaluations a run will make at most: every generation, unless `max_evaluations` stops it
/// before a generation that would exceed it.
pub fn evaluation_budget(params: &Nsga2Params) -> u64 {
    let pop = params.pop_size.max(1) as u64;
    let all = pop * params.generations as u64;
    params.max_evaluations.map_or(all, |m| all.min(m / pop * pop))
}

/// Decides when a front is published: when it changed, at most once per period, and on the last
/// generation whatever the period.
#[derive(Debug, Default)]
pub struct FrontThrottle {
    last_sent_s: Option<f64>,
    sent_digest: Option<u64>,
}

impl FrontThrottle {
    /// Whether the front with `digest` is to be published at `now_s` (then it counts as sent).
    pub fn should_send(&mut self, now_s: f64, digest: u64, last: bool) -> bool {
        if self.sent_digest == Some(digest) {
            return false;
        }
        let due = self.last_sent_s.is_none_or(|t| now_s - t >= FRONT_PERIOD_S);
        if due || last {
            self.last_sent_s = Some(now_s);
            self.sent_digest = Some(digest);
        }
        due || last
    }
}

/// The front in the order of `front.csv` (first objective, then the rest, then the variables),
/// so indices (and the chosen design's) agree with the files.
pub fn sort_front(front: &mut [&Individual]) {
    front.sort_by(|a, b| {
        a.objectives
            .iter()
            .zip(&b.objectives)
            .map(|(x, y)| x.total_cmp(y))
            .chain(a.x.iter().zip(&b.x).map(|(x, y)| x.total_cmp(y)))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
}

/// A digest of a front's bits (it names a front; it steers nothing).
pub fn front_digest(front: &[&Individual]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for p in front {
        for v in p.x.iter().chain(&p.objectives).chain(&p.constraints) {
            v.to_bits().hash(&mut h);
        }
    }
    front.len().hash(&mut h);
    h.finish()
}

/// Indices of at most `max` of `n` items, evenly spread, the first and last included.
pub fn thin(n: usize, max: usize) -> Vec<usize> {
    match max {
        _ if n <= max => return (0..n).collect(),
        0 => return Vec::new(),
        1 => return vec![n - 1],
        _ => {}
    }
    let mut out: Vec<usize> = (0..max).map(|k| k * (n - 1) / (max - 1)).collect();
    out.dedup();
    out
}

/// What a job is, for its front messages.
pub struct FrontContext {
    pub variables: Vec<String>,
    pub objectives: Vec<String>,
    pub constraints: Vec<String>,
    /// How the chosen design is picked, for suspension jobs (the report picks only for those).
    pub pick: Option<Pick>,
}

impl FrontContext {
    pub fn new(problem: &dyn Problem, pick: Option<Pick>) -> Self {
        Self {
            variables: problem.variable_names(),
            objectives: problem.objective_names(),
            constraints: problem.constraint_names(),
            pick,
        }
    }

    /// The front message of `state`'s current front: `finished` marks the last one.
    pub fn message(&self, state: &RunState, front: &[&Individual], finished: bool) -> FrontMessage {
        let objectives: Vec<Vec<f64>> = front.iter().map(|p| p.objectives.clone()).collect();
        let chosen = match self.pick {
            Some(how) if finished && self.objectives.len() >= 2 => crate::report::pick::pick(&objectives, how),
            _ => None,
        };
        let history = &state.history;
        let hv: Vec<[f64; 2]> = thin(history.len(), MAX_HISTORY_POINTS)
            .into_iter()
            .map(|i| [history[i].evaluations as f64, history[i].hypervolume])
            .collect();
        let mut max_points = MAX_FRONT_POINTS;
        loop {
            let points = thin(front.len(), max_points)
                .into_iter()
                .map(|i| FrontPoint {
                    i: i as u64,
                    x: front[i].x.clone(),
                    f: front[i].objectives.clone(),
                    g: front[i].constraints.clone(),
                })
                .collect();
            let message = FrontMessage {
                generation: u64::from(state.optimizer.generation()),
                variables: self.variables.clone(),
                objectives: self.objectives.clone(),
                constraints: self.constraints.clone(),
                total: front.len() as u64,
                points,
                history: hv.clone(),
                finished,
                chosen: chosen.map(|c| c as u64),
                pick: self.pick,
            };
            // Many variables: fewer points, so that the message stays within the limit.
            if max_points <= 8 || serde_json::to_vec(&message).map_or(0, |b| b.len()) <= MAX_FRONT_BYTES {
                return message;
            }
            max_points /= 2;
        }
    }
}

/// Publishes a job's front through `publish` after each generation, as [`FrontThrottle`] allows.
pub struct FrontPublisher {
    context: FrontContext,
    throttle: FrontThrottle,
}

impl FrontPublisher {
    pub fn new(context: FrontContext) -> Self {
        Self { context, throttle: FrontThrottle::default() }
    }

    /// Called after every generation at `now_s`; `last` when no generation follows.
    pub fn after_generation(&mut self, now_s: f64, state: &RunState, last: bool, publish: &mut dyn FnMut(&Value)) {
        let mut front = state.optimizer.front();
        sort_front(&mut front);
        if self.throttle.should_send(now_s, front_digest(&front), last) {
            let message = self.context.message(state, &front, last);
            publish(&serde_json::to_value(&message).expect("a front message is JSON"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_front_goes_out_when_changed_at_most_once_a_second_and_always_at_the_end() {
        let mut t = FrontThrottle::default();
        assert!(t.should_send(0.0, 1, false), "the first front");
        assert!(!t.should_send(0.5, 2, false), "too soon");
        assert!(!t.should_send(1.2, 1, false), "unchanged");
        assert!(t.should_send(1.3, 2, false), "changed, a second later");
        assert!(!t.should_send(1.4, 3, false), "too soon again");
        assert!(t.should_send(1.5, 3, true), "the last front, however soon");
        assert!(!t.should_send(9.0, 3, true), "the same front is not sent twice");
    }

    #[test]
    fn thinning_keeps_the_ends_and_the_bound() {
        assert_eq!(thin(3, 10), vec![0, 1, 2]);
        assert_eq!(thin(0, 10), Vec::<usize>::new());
        let t = thin(1000, 7);
        assert_eq!(t.len(), 7);
        assert_eq!((t[0], t[6]), (0, 999));
        assert!(t.windows(2).all(|w| w[0] < w[1]));
    }
}
