//! The dashboard's simulation slots: a few simulations at once, and at most one per run, so that
//! clicks on one run (a fake run's costly designs, say) never hold every slot. A slot is held
//! until its simulation really ends, even if the page stopped waiting for it: the slots bound the
//! threads the dashboard spends, not only the answers it owes.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Why no slot was given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoSlot {
    /// A design of this run is being simulated already.
    RunBusy,
    /// Every slot stayed taken for the whole wait.
    AllBusy,
}

/// The slots, shared by every request.
#[derive(Clone)]
pub struct Slots {
    free: Arc<Semaphore>,
    runs: Arc<Mutex<HashSet<String>>>,
}

/// One slot, held by one run; dropping it frees both.
pub struct Slot {
    _permit: OwnedSemaphorePermit,
    runs: Arc<Mutex<HashSet<String>>>,
    run: String,
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.runs.lock().expect("slots lock").remove(&self.run);
    }
}

impl Slots {
    pub fn new(slots: usize) -> Self {
        Self { free: Arc::new(Semaphore::new(slots)), runs: Arc::default() }
    }

    /// A slot for a design of `run`, waiting up to `wait` for one to be free.
    pub async fn take(&self, run: &str, wait: Duration) -> Result<Slot, NoSlot> {
        // The run's place first, so that a second click of the same run does not queue behind
        // the first and then take a second slot.
        if !self.runs.lock().expect("slots lock").insert(run.to_string()) {
            return Err(NoSlot::RunBusy);
        }
        let claim = Claim { runs: &self.runs, run, kept: false };
        let permit = match tokio::time::timeout(wait, self.free.clone().acquire_owned()).await {
            Ok(Ok(permit)) => permit,
            _ => return Err(NoSlot::AllBusy),
        };
        Ok(claim.keep(permit))
    }
}

/// A run's claim while it waits for a slot: given up if the wait fails (or is cancelled).
struct Claim<'a> {
    runs: &'a Arc<Mutex<HashSet<String>>>,
    run: &'a str,
    kept: bool,
}

impl Claim<'_> {
    fn keep(mut self, permit: OwnedSemaphorePermit) -> Slot {
        self.kept = true;
        Slot { _permit: permit, runs: self.runs.clone(), run: self.run.to_string() }
    }
}

impl Drop for Claim<'_> {
    fn drop(&mut self) {
        if !self.kept {
            self.runs.lock().expect("slots lock").remove(self.run);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NO_WAIT: Duration = Duration::from_millis(1);

    #[tokio::test]
    async fn one_run_never_holds_two_slots_and_others_still_get_one() {
        let slots = Slots::new(2);
        let fake = slots.take("fake", NO_WAIT).await.unwrap();
        assert_eq!(slots.take("fake", NO_WAIT).await.err(), Some(NoSlot::RunBusy), "the second slot is not its");
        let real = slots.take("real", NO_WAIT).await.unwrap();
        assert_eq!(slots.take("third", NO_WAIT).await.err(), Some(NoSlot::AllBusy));
        assert_eq!(slots.take("third", NO_WAIT).await.err(), Some(NoSlot::AllBusy), "a failed wait leaves no claim");
        drop(fake);
        let again = slots.take("fake", NO_WAIT).await.expect("freed with its simulation");
        drop((real, again));
        let _a = slots.take("a", NO_WAIT).await.unwrap();
        let _b = slots.take("b", NO_WAIT).await.unwrap();
    }
}
