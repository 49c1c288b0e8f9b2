//! Whether a pull counts: cheap checks first (what it claims: a valid name certifying its signing
//! key, this run), then the sender's allowance (pulls per second, per worker and for all workers
//! without a track record together), then the signature, then the counter (no replay). What fails
//! is refused (a typed refusal the worker can read) or, over an allowance, dropped unanswered,
//! and counted either way.

use super::*;

/// A token bucket: up to `rate` events per second, with a burst of as many.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Allowance {
    tokens: f64,
    at: Option<Now>,
}

impl Allowance {
    /// A full bucket for `rate` events per second.
    pub(crate) fn full(rate: f64) -> Self {
        Self { tokens: rate.max(1.0), at: None }
    }

    /// Takes one event's worth if there is one (refilling for the time since the last take).
    pub(crate) fn take(&mut self, now: Now, rate: f64) -> bool {
        let burst = rate.max(1.0);
        if let Some(at) = self.at {
            self.tokens = (self.tokens + now.saturating_sub(at).as_secs_f64() * rate).min(burst);
        }
        self.at = Some(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// How far behind the highest counter a pull may arrive and still count, once: a worker sends
/// its pulls from concurrent tasks, so they can reach the coordinator out of order.
pub(crate) const REORDER_WINDOW: u64 = 64;

/// The pull counters of each name seen lately, within a bound (the oldest names are forgotten
/// first; a replay of a forgotten name's pull still needs a certified signature and the name's
/// token, and what it can do is hand back results already counted or take one lease). Per name,
/// the highest counter and which of the [`REORDER_WINDOW`] below it were seen, as IPsec's
/// anti-replay window: each counter counts once, late ones within the window included.
pub(crate) struct SeenCounters {
    last: HashMap<Box<str>, (u64, u64)>,
    order: VecDeque<Box<str>>,
    cap: usize,
}

impl SeenCounters {
    pub(crate) fn new(cap: usize) -> Self {
        Self { last: HashMap::new(), order: VecDeque::new(), cap: cap.max(64) }
    }

    pub(crate) fn len(&self) -> usize {
        self.last.len()
    }

    /// Takes `counter` for `name` if it was not seen and is not older than the window below the
    /// highest one seen; false for a replay.
    pub(crate) fn advance(&mut self, name: &str, counter: u64) -> bool {
        match self.last.get_mut(name) {
            // `seen` bit i: counter `highest - 1 - i` was taken.
            Some((highest, seen)) => {
                if counter > *highest {
                    let shift = counter - *highest;
                    *seen = if shift > REORDER_WINDOW { 0 } else { ((*seen << 1) | 1) << (shift - 1) };
                    *highest = counter;
                    true
                } else {
                    let behind = *highest - counter;
                    if behind == 0 || behind > REORDER_WINDOW || *seen & (1 << (behind - 1)) != 0 {
                        return false;
                    }
                    *seen |= 1 << (behind - 1);
                    true
                }
            }
            None => {
                if self.last.len() >= self.cap
                    && let Some(old) = self.order.pop_front()
                {
                    self.last.remove(&old);
                }
                self.last.insert(name.into(), (counter, 0));
                self.order.push_back(name.into());
                true
            }
        }
    }
}

/// Why a pull does not count.
pub(crate) enum Verdict {
    /// Answer it with this refusal (counted under the refusal's kind).
    Refuse(Refusal),
    /// Over an allowance: drop it unanswered.
    Drop,
}

impl Dispatcher {
    /// The pull a signed message carries, once it is shown to come from the worker it names, for
    /// this run, and is not a replay; else what to do with it. `claimed` is the body as sent
    /// (decoded, not trusted until the signature is checked).
    pub(super) fn admit_pull(&mut self, now: Now, signed: &protocol::Signed, claimed: &Pull) -> Result<Pull, Verdict> {
        use protocol::BadRequest::*;
        if !protocol::valid_worker_name(&claimed.worker) {
            return Err(Verdict::Refuse(Refusal::BadRequest(BadName)));
        }
        if claimed.run != self.run {
            return Err(Verdict::Refuse(Refusal::BadRequest(WrongRun)));
        }
        if !protocol::identity::name_certifies(&claimed.worker, &signed.signer) {
            return Err(Verdict::Refuse(Refusal::BadRequest(NotNameHolder)));
        }
        // Allowances before the signature, so a flood costs a lookup each, not a verification.
        // A name's allowance is spent only by pulls carrying the key it certifies, which only this
        // run's coordinator has seen (on a secured router).
        let (per_worker, unproven) = (self.settings.pulls_per_worker_per_s, self.settings.unproven_pulls_per_s);
        let proven = match self.workers.get_mut(claimed.worker.as_str()) {
            Some(w) => {
                if w.key.is_some_and(|k| k != signed.signer) {
                    return Err(Verdict::Refuse(Refusal::BadRequest(NotNameHolder)));
                }
                if !w.allowance.take(now, per_worker) {
                    return Err(Verdict::Drop);
                }
                w.record
            }
            None => false,
        };
        if !proven && !self.unproven_allowance.take(now, unproven) {
            return Err(Verdict::Drop);
        }
        let pull: Pull = signed
            .open(protocol::identity::Purpose::Pull)
            .map_err(|_| Verdict::Refuse(Refusal::BadRequest(BadSignature)))?;
        if !self.counters_seen.advance(&pull.worker, pull.counter) {
            return Err(Verdict::Refuse(Refusal::BadRequest(Replayed)));
        }
        if let Some(w) = self.workers.get_mut(pull.worker.as_str()) {
            w.key = Some(signed.signer);
        }
        Ok(pull)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_allowance_refills_with_time_up_to_its_burst() {
        let mut a = Allowance::full(10.0);
        let t0 = Duration::from_secs(1);
        assert_eq!((0..20).filter(|_| a.take(t0, 10.0)).count(), 10, "a burst of the rate");
        assert!(!a.take(t0 + Duration::from_millis(50), 10.0), "half a token");
        assert!(a.take(t0 + Duration::from_millis(120), 10.0), "a token after 0.1 s");
        let later = t0 + Duration::from_secs(3600);
        assert_eq!((0..20).filter(|_| a.take(later, 10.0)).count(), 10, "no more than the burst after long");
    }

    #[test]
    fn counters_refuse_replays_and_stay_bounded() {
        let mut seen = SeenCounters::new(64);
        assert!(seen.advance("a", 1) && seen.advance("a", 5));
        assert!(!seen.advance("a", 5) && !seen.advance("a", 1), "seen already");
        assert!(seen.advance("a", 3) && seen.advance("a", 2), "late but within the window, once");
        assert!(!seen.advance("a", 3) && !seen.advance("a", 2));
        assert!(seen.advance("a", 70) && seen.advance("a", 6), "64 behind: still counts");
        assert!(!seen.advance("a", 5), "65 behind: too old");
        assert!(seen.advance("a", 1000) && !seen.advance("a", 70) && seen.advance("a", 999));
        assert!(seen.advance("a", 1000 + 64) && !seen.advance("a", 999) && seen.advance("a", 1001));
        for i in 0..1000 {
            seen.advance(&format!("w{i}"), 1);
        }
        assert_eq!(seen.len(), 64);
    }
}
