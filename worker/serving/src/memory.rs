//! The bounded memory of runs a worker does not join (again): finished runs for good; runs it
//! could not serve, that answered no probe, or that gave it no work, for a while that doubles each
//! time (an impostor can make a real run look refused or silent, so nothing but a finished run is
//! avoided for ever).

use std::collections::{HashMap, HashSet, VecDeque};
use std::time::Duration;

use crate::Now;

#[derive(Default)]
pub(crate) struct RunMemory {
    finished: HashSet<String>,
    finished_order: VecDeque<String>,
    /// Run: (avoided until, how long the last avoidance was).
    avoided: HashMap<String, (Now, Duration)>,
    cap: usize,
}

impl RunMemory {
    pub(crate) fn new(cap: usize) -> Self {
        Self { cap: cap.max(1), ..Self::default() }
    }

    pub(crate) fn excludes(&self, run: &str, now: Now) -> bool {
        self.finished.contains(run) || self.avoided.get(run).is_some_and(|(until, _)| now < *until)
    }

    pub(crate) fn finish(&mut self, run: &str) {
        if self.finished.insert(run.to_string()) {
            self.finished_order.push_back(run.to_string());
            while self.finished_order.len() > self.cap {
                if let Some(old) = self.finished_order.pop_front() {
                    self.finished.remove(&old);
                }
            }
        }
    }

    /// Avoids `run` for `first`, or twice as long as the last time, up to `longest`.
    pub(crate) fn avoid(&mut self, run: &str, now: Now, first: Duration, longest: Duration) {
        if self.avoided.len() >= self.cap && !self.avoided.contains_key(run) {
            self.avoided.retain(|_, (until, _)| now < *until);
            if self.avoided.len() >= self.cap
                && let Some(soonest) = self.avoided.iter().min_by_key(|(_, (until, _))| *until).map(|(r, _)| r.clone())
            {
                self.avoided.remove(&soonest);
            }
        }
        let span = self.avoided.get(run).map_or(first, |(_, last)| (*last * 2).max(first)).min(longest);
        self.avoided.insert(run.to_string(), (now + span, span));
    }

    pub(crate) fn len(&self) -> usize {
        self.finished.len() + self.avoided.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avoidance_doubles_up_to_its_bound_and_the_memory_stays_bounded() {
        let mut m = RunMemory::new(8);
        let (s, long) = (Duration::from_secs(10), Duration::from_secs(35));
        let t0 = Duration::from_secs(100);
        m.avoid("r", t0, s, long);
        assert!(m.excludes("r", t0 + Duration::from_secs(9)) && !m.excludes("r", t0 + s));
        m.avoid("r", t0 + s, s, long);
        assert!(m.excludes("r", t0 + s + Duration::from_secs(19)), "twice as long");
        m.avoid("r", t0 + s * 3, s, long);
        assert!(!m.excludes("r", t0 + s * 3 + long), "never longer than the bound");
        m.finish("done");
        assert!(m.excludes("done", Duration::from_secs(1 << 40)), "a finished run for good");
        for i in 0..100 {
            m.avoid(&format!("x{i}"), t0, s, long);
            m.finish(&format!("f{i}"));
        }
        assert!(m.len() <= 16);
    }
}
