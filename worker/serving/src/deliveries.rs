//! Results on their way back, and how many leases a worker keeps at hand: pure bookkeeping the
//! serving policy drives.

use std::collections::VecDeque;

use protocol::{LeaseId, ResultBatch};

/// How many leases a worker keeps at hand (the one it evaluates and those queued behind it):
/// enough that the next lease arrives before the current one is done, so the worker never waits
/// a round trip for work. Measured: the quickest pull answered with a lease (a round trip from
/// above) and the last lease's evaluation time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Prefetch {
    max_at_hand: usize,
    quickest_pull: Option<f64>,
    last_compute: Option<f64>,
}

impl Prefetch {
    pub(crate) fn new(max_at_hand: usize) -> Self {
        Self { max_at_hand: max_at_hand.max(2), quickest_pull: None, last_compute: None }
    }

    pub(crate) fn pull_answered_with_lease(&mut self, seconds: f64) {
        self.quickest_pull = Some(self.quickest_pull.map_or(seconds, |q| q.min(seconds)));
    }

    pub(crate) fn lease_evaluated(&mut self, seconds: f64) {
        self.last_compute = Some(seconds);
    }

    /// One lease evaluating, and as many queued as its round trip takes evaluation times
    /// (at least one, so the next pull overlaps the evaluation).
    pub(crate) fn depth(&self) -> usize {
        match (self.quickest_pull, self.last_compute) {
            (Some(rtt), Some(compute)) if compute > 0.0 => {
                // Bounded before the conversion (a tiny compute time makes the ratio huge).
                let ahead = (rtt / compute).ceil().min(self.max_at_hand as f64);
                (1 + ahead as usize).clamp(2, self.max_at_hand)
            }
            _ => 2,
        }
    }
}

/// Results not yet acknowledged, oldest first (kept within a bound: an older batch dropped has
/// had its candidates re-leased by then).

/// A batch of results to deliver, and whether a pull out now carries it.
struct Unacked {
    batch: ResultBatch,
    carried: bool,
}

/// The results a worker has to hand in: each batch rides on one pull at a time until a reply
/// acknowledges it (pure: the serve loop does the pulling).
pub(crate) struct Deliveries {
    unacked: VecDeque<Unacked>,
    max_unacked: usize,
    /// A batch came in since the last pull: it goes out now, even while pulls are held back.
    fresh: bool,
}

impl Deliveries {
    pub(crate) fn new(carried_over: Vec<ResultBatch>, max_unacked: usize) -> Self {
        let fresh = !carried_over.is_empty();
        let unacked = carried_over.into_iter().map(|batch| Unacked { batch, carried: false }).collect();
        Self { unacked, max_unacked: max_unacked.max(1), fresh }
    }

    /// A lease's results, ready to go.
    pub(crate) fn push(&mut self, batch: ResultBatch) {
        self.unacked.push_back(Unacked { batch, carried: false });
        while self.unacked.len() > self.max_unacked {
            self.unacked.pop_front();
        }
        self.fresh = true;
    }

    /// Some batch is waiting for a pull to carry it.
    pub(crate) fn waiting(&self) -> bool {
        self.unacked.iter().any(|u| !u.carried)
    }

    pub(crate) fn is_fresh(&self) -> bool {
        self.fresh
    }

    /// The oldest batch no pull carries, now carried by the pull about to go.
    pub(crate) fn take_for_pull(&mut self) -> Option<ResultBatch> {
        self.fresh = false;
        let u = self.unacked.iter_mut().find(|u| !u.carried)?;
        u.carried = true;
        Some(u.batch.clone())
    }

    /// A pull came back: what it carried may ride again, unless its reply acknowledged it.
    pub(crate) fn pull_returned(&mut self, carried: Option<LeaseId>, acked: Option<LeaseId>) {
        if let Some(u) = self.unacked.iter_mut().find(|u| Some(u.batch.lease) == carried) {
            u.carried = false;
        }
        if let Some(acked) = acked {
            self.unacked.retain(|u| u.batch.lease != acked);
        }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.unacked.is_empty()
    }

    pub(crate) fn len(&self) -> usize {
        self.unacked.len()
    }

    pub(crate) fn into_batches(self) -> Vec<ResultBatch> {
        self.unacked.into_iter().map(|u| u.batch).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(lease: u128) -> ResultBatch {
        ResultBatch { lease: LeaseId(lease), items: vec![] }
    }

    #[test]
    fn each_batch_rides_on_one_pull_at_a_time_until_a_reply_acknowledges_it() {
        let mut d = Deliveries::new(vec![], 4);
        assert!(!d.waiting() && !d.is_fresh() && d.take_for_pull().is_none());
        d.push(batch(1));
        d.push(batch(2));
        assert!(d.is_fresh());
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(1)), "oldest first");
        assert!(!d.is_fresh(), "a pull went");
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(2)), "the next pull carries the next batch");
        assert!(!d.waiting() && d.take_for_pull().is_none(), "nothing rides twice at once");
        d.pull_returned(Some(LeaseId(1)), Some(LeaseId(1)));
        assert!(!d.waiting(), "acknowledged: gone");
        d.pull_returned(Some(LeaseId(2)), None);
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(2)), "no answer: it rides again");
        for lease in 3..10 {
            d.push(batch(lease));
        }
        let kept: Vec<u128> = d.into_batches().iter().map(|b| b.lease.0).collect();
        assert_eq!(kept, vec![6, 7, 8, 9], "bounded: the oldest give way");
    }

    #[test]
    fn a_worker_keeps_one_lease_queued_and_more_when_its_round_trip_outlasts_a_lease() {
        let mut p = Prefetch::new(3);
        assert_eq!(p.depth(), 2, "unmeasured: one evaluating, one on its way");
        p.pull_answered_with_lease(0.002);
        p.lease_evaluated(0.050);
        assert_eq!(p.depth(), 2, "a quick link: one queued is enough");
        p.lease_evaluated(0.020);
        p.pull_answered_with_lease(0.050);
        assert_eq!(p.depth(), 2, "the quickest pull counts: 2 ms against 20 ms");
        let mut slow = Prefetch::new(3);
        slow.pull_answered_with_lease(0.060);
        slow.lease_evaluated(0.025);
        assert_eq!(slow.depth(), 3, "a 60 ms round trip against 25 ms leases");
        slow.lease_evaluated(0.0);
        assert_eq!(slow.depth(), 2, "a zero time tells nothing");
        slow.lease_evaluated(f64::MIN_POSITIVE);
        assert_eq!(slow.depth(), 3, "bounded");
    }
}
