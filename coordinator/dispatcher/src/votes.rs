//! Redundant evaluation against workers that lie about their own leases (`--verify FRACTION`).
//! A candidate picked by a seeded hash of the run's seed and the candidate (so the choice is the
//! same whatever the workers) is recorded only once two workers handed in the same bits; a
//! disagreement goes to a third, the majority is recorded, and the odd worker is caught: its
//! results are no longer taken alone. A worker's results are also checked while it is new (until
//! `verify_newcomer_results` of them were confirmed), so a liar is caught among its first ones.
//! For an honest fleet the recorded bits are the ones a single worker would have handed in, so
//! the front does not change; only the work does.

use super::*;

/// One worker's result of a candidate that waits for agreement.
pub(crate) struct Vote {
    worker: Box<str>,
    digest: u64,
    evaluation: Evaluation,
}

/// The results of one candidate that waits for agreement, and since when.
pub(crate) struct Votes {
    votes: Vec<Vote>,
    since: Now,
}

/// Most results of one candidate taken while they disagree; then it is recorded failed.
pub(crate) const MAX_VOTES: usize = 5;

/// What the results of a candidate say so far.
pub(crate) enum Tally {
    /// Not enough agreement: it needs another worker.
    Open,
    /// Two or more workers agree: their result, the agreeing workers, the others.
    Agreed { evaluation: Evaluation, agreeing: Vec<Box<str>>, odd: Vec<Box<str>> },
    /// As many results as allowed, and no two agree.
    Undecided,
}

impl Votes {
    pub(crate) fn new(now: Now) -> Self {
        Self { votes: Vec::new(), since: now }
    }

    pub(crate) fn has(&self, worker: &str) -> bool {
        self.votes.iter().any(|v| &*v.worker == worker)
    }

    pub(crate) fn since(&self) -> Now {
        self.since
    }

    /// Adds a worker's result (a second one of the same worker is ignored) and tallies.
    pub(crate) fn add(&mut self, worker: &str, evaluation: Evaluation) -> Tally {
        if !self.has(worker) {
            self.votes.push(Vote { worker: worker.into(), digest: digest(&evaluation), evaluation });
        }
        self.tally()
    }

    fn tally(&self) -> Tally {
        let best = self.votes.iter().max_by_key(|v| self.votes.iter().filter(|o| o.digest == v.digest).count());
        match best {
            Some(b) if self.votes.iter().filter(|v| v.digest == b.digest).count() >= 2 => {
                let (agreeing, odd) = self.votes.iter().partition::<Vec<&Vote>, _>(|v| v.digest == b.digest);
                Tally::Agreed {
                    evaluation: b.evaluation.clone(),
                    agreeing: agreeing.into_iter().map(|v| v.worker.clone()).collect(),
                    odd: odd.into_iter().map(|v| v.worker.clone()).collect(),
                }
            }
            _ if self.votes.len() >= MAX_VOTES => Tally::Undecided,
            _ => Tally::Open,
        }
    }

    /// The result most workers handed in (the first of those on a tie), and who handed it in.
    pub(crate) fn plurality(&self) -> Option<(Evaluation, Box<str>)> {
        let count = |d: u64| self.votes.iter().filter(|v| v.digest == d).count();
        let best = self.votes.iter().rev().max_by_key(|v| count(v.digest))?;
        Some((best.evaluation.clone(), best.worker.clone()))
    }
}

/// Whether `--verify` picks candidate `index` of `generation`: a splitmix64 hash of the seed and
/// the candidate, below the fraction. The same on every run with the same seed.
pub(crate) fn picked(seed: u64, generation: u32, index: u32, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    let mut z = seed ^ ((generation as u64) << 32 | index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    ((z >> 11) as f64 / (1u64 << 53) as f64) < fraction
}

impl Dispatcher {
    /// A worker whose results are taken alone: verification is off, or it is neither new nor
    /// caught lying.
    pub(super) fn trusted(&self, worker: &str) -> bool {
        let s = &self.settings;
        s.verify_fraction <= 0.0
            || self.workers.get(worker).is_some_and(|w| !w.caught && w.confirmed >= s.verify_newcomer_results)
    }

    /// Takes a worker's result of the candidate at `position` when it needs agreement; records
    /// it once two workers agree. Returns whether it was recorded.
    pub(super) fn vote(
        &mut self,
        now: Now,
        generation: u32,
        position: u32,
        worker: &str,
        evaluation: Evaluation,
    ) -> bool {
        let Some(g) = open_generation(&mut self.generations, generation) else { return false };
        let first = !g.votes.contains_key(&position);
        let tally = g.votes.entry(position).or_insert_with(|| Votes::new(now)).add(worker, evaluation);
        if first && g.needed[position as usize] >= 2 {
            self.counters.verified += 1;
        }
        match tally {
            Tally::Open => {
                // Another worker must evaluate it: back to the queue (its voters are skipped).
                g.push_pending(position, now);
                false
            }
            Tally::Agreed { evaluation, agreeing, odd } => {
                g.votes.remove(&position);
                for name in &agreeing {
                    if let Some(w) = self.workers.get_mut(name) {
                        w.confirmed = w.confirmed.saturating_add(1);
                    }
                }
                if !odd.is_empty() {
                    self.counters.disagreements += 1;
                }
                for name in &odd {
                    if let Some(w) = self.workers.get_mut(name)
                        && !std::mem::replace(&mut w.caught, true)
                    {
                        self.counters.caught_lying += 1;
                        let shown = name.clone();
                        self.warn(now, "caught-lying", || {
                            format!("worker {shown} handed in a result the other workers disagree with: its results are checked from now on")
                        });
                    }
                }
                self.record(now, generation, position, evaluation, Source::Agreed { workers: agreeing })
            }
            Tally::Undecided => {
                g.votes.remove(&position);
                self.counters.disagreements += 1;
                let reason = format!("{MAX_VOTES} workers evaluated it and no two agree");
                self.record(now, generation, position, Err(reason), Source::Agreed { workers: vec![] })
            }
        }
    }

    /// Candidates that waited for agreement longer than the patience (no other worker came to
    /// evaluate them: a fleet of one) are recorded with the result most workers handed in.
    pub(super) fn settle_votes(&mut self, now: Now) {
        let patience = self.settings.verify_patience;
        let mut settled = Vec::new();
        for g in &self.generations {
            for (&position, votes) in &g.votes {
                if now.saturating_sub(votes.since()) >= patience
                    && let Some((evaluation, worker)) = votes.plurality()
                {
                    settled.push((g.number, position, evaluation, worker));
                }
            }
        }
        for (generation, position, evaluation, worker) in settled {
            if let Some(g) = open_generation(&mut self.generations, generation) {
                g.votes.remove(&position);
            }
            self.counters.unconfirmed += 1;
            self.record(now, generation, position, evaluation, Source::Agreed { workers: vec![worker] });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pick_is_a_fraction_of_candidates_fixed_by_the_seed() {
        let n = 20_000;
        let count = |seed, fraction| (0..n).filter(|&i| picked(seed, 3, i, fraction)).count() as f64 / n as f64;
        assert!((count(1, 0.2) - 0.2).abs() < 0.02, "{}", count(1, 0.2));
        assert_eq!(count(1, 0.0), 0.0);
        assert_eq!(count(1, 1.0), 1.0);
        let a: Vec<bool> = (0..100).map(|i| picked(7, 2, i, 0.5)).collect();
        let b: Vec<bool> = (0..100).map(|i| picked(8, 2, i, 0.5)).collect();
        assert_ne!(a, b, "another seed picks others");
        assert_eq!(a, (0..100).map(|i| picked(7, 2, i, 0.5)).collect::<Vec<_>>(), "the same seed the same");
    }

    #[test]
    fn two_agreeing_workers_outvote_a_third_and_five_disagreeing_fail_the_candidate() {
        use common::problems::Scores;
        let r = |v: f64| Ok(Scores { objectives: vec![v], constraints: vec![] });
        let mut votes = Votes::new(Duration::ZERO);
        assert!(matches!(votes.add("liar", r(9.0)), Tally::Open));
        assert!(matches!(votes.add("liar", r(1.0)), Tally::Open), "a second vote of one worker is ignored");
        assert!(matches!(votes.add("a", r(1.0)), Tally::Open), "one against one");
        match votes.add("b", r(1.0)) {
            Tally::Agreed { evaluation, agreeing, odd } => {
                assert_eq!(evaluation, r(1.0));
                assert_eq!(agreeing, vec!["a".into(), "b".into()] as Vec<Box<str>>);
                assert_eq!(odd, vec!["liar".into()] as Vec<Box<str>>);
            }
            _ => panic!("two agree"),
        }
        let mut split = Votes::new(Duration::ZERO);
        for (i, w) in ["a", "b", "c", "d"].iter().enumerate() {
            assert!(matches!(split.add(w, r(i as f64)), Tally::Open));
        }
        assert!(matches!(split.add("e", r(7.0)), Tally::Undecided));
    }
}
