//! Every duration and bound of the worker's serving policy, in one place.

use std::time::Duration;

/// Tuning of a worker's serving policy.
#[derive(Clone, Debug, PartialEq)]
pub struct ServingSettings {
    /// While no run is being served, the bus is asked for runs this often.
    pub look_every: Duration,
    /// "Waiting for a run" is logged at most this often.
    pub waiting_log_every: Duration,
    /// While serving, the bus is asked for other runs this often (they are probed, not joined).
    pub scan_every: Duration,
    /// Runs probed at once, at most.
    pub max_probed_runs: usize,
    /// A run that answered no probe is avoided this long at first (doubling each time).
    pub avoid_silent: Duration,
    /// A run this worker cannot serve is avoided this long.
    pub avoid_refused: Duration,
    /// A run left for lack of work is avoided this long at first (doubling each time).
    pub avoid_idle: Duration,
    /// No run is avoided longer than this (an impostor may make a real run look bad).
    pub longest_avoidance: Duration,
    /// Runs remembered per memory (finished, avoided), at most.
    pub remembered_runs: usize,
    /// A coordinator's `retry_after` is capped at this (a forged or absurd one means nothing
    /// beyond it). Shorter than the coordinator's silence rule, so a live worker never looks gone.
    pub longest_wait: Duration,
    /// After a pull without an answer, the next waits this long, doubling up to `backoff_max`.
    pub backoff_min: Duration,
    pub backoff_max: Duration,
    /// No valid answer for this long: is the coordinator's token still there?
    pub check_coordinator_after: Duration,
    /// No valid answer for this long: the run is lost, whatever its token says (someone may keep
    /// a copy of a dead coordinator's token declared).
    pub lost_after: Duration,
    /// Without a lease for this long, and with other runs to serve, the worker leaves the run.
    pub idle_before_leaving: Duration,
    /// A run is served this long at a time when other runs could be served too; then the worker
    /// chooses again, at random among them all (so several runs, fake ones included, share it).
    pub run_slice: Duration,
    /// Leases at hand at most: the one being evaluated and those queued behind it.
    pub max_leases_at_hand: usize,
    /// Batches of results kept until acknowledged, at most (older ones have been re-leased).
    pub max_unacked: usize,
    /// Pulls out at once, at most (each result batch rides on one at a time).
    pub max_pulls_out: usize,
}

impl Default for ServingSettings {
    fn default() -> Self {
        Self {
            look_every: Duration::from_millis(250),
            waiting_log_every: Duration::from_secs(30),
            scan_every: Duration::from_secs(5),
            max_probed_runs: 64,
            avoid_silent: Duration::from_secs(10),
            avoid_refused: Duration::from_secs(600),
            avoid_idle: Duration::from_secs(10),
            longest_avoidance: Duration::from_secs(600),
            remembered_runs: 1024,
            longest_wait: Duration::from_secs(1),
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_secs(1),
            check_coordinator_after: Duration::from_secs(3),
            lost_after: Duration::from_secs(10),
            idle_before_leaving: Duration::from_secs(30),
            run_slice: Duration::from_secs(5),
            max_leases_at_hand: 3,
            max_unacked: 4,
            max_pulls_out: 2,
        }
    }
}
