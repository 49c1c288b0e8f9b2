//! Who holds the board's places when runs want more than there are. Anyone who can publish can
//! make a run (a fresh key is a fresh run id), so a run's place is held by what it proved, not by
//! when it came: a run that never sent a verified status or front holds its place only until a
//! run that did needs it; ended runs go before stale ones, stale before active; an active
//! verified run is never pushed off by a newcomer, except by an owner holding fewer active places
//! than the owner with most (so one coordinator's credentials buy no more than their share of
//! the board). Within a rank, the least recently active run goes first. Pure: the caller passes
//! each run's standing.

/// Runs on the board at once.
pub const MAX_RUNS: usize = 32;
/// A run with no verified message for this long is stale, s (generations of costly problems
/// take minutes; a live run republishes its status when workers change).
pub const STALE_S: f64 = 120.0;

/// How strongly a run holds its place, weakest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Hold {
    /// Nothing it sent has verified yet (a coordinator token alone, say).
    Unverified,
    /// Finished, or lost (its token vanished before its end).
    Ended,
    /// Verified once, but silent for [`STALE_S`].
    Stale,
    /// A verified status or front within [`STALE_S`].
    Active,
}

impl Hold {
    /// The hold of a run that last verified at `verified_s` (never: `None`), `ended` or not, at
    /// `now_s`.
    pub fn of(verified_s: Option<f64>, ended: bool, now_s: f64) -> Hold {
        match verified_s {
            None => Hold::Unverified,
            Some(_) if ended => Hold::Ended,
            Some(t) if now_s - t > STALE_S => Hold::Stale,
            Some(_) => Hold::Active,
        }
    }
}

/// A run on the board, as the rules see it.
#[derive(Clone, Copy, Debug)]
pub struct Standing<'a> {
    /// The owner part of its run id.
    pub owner: &'a str,
    pub hold: Hold,
    /// When it last did something that counts (its token appeared, a message verified), s.
    pub last_active_s: f64,
}

/// A run that is not on the board and wants a place.
#[derive(Clone, Copy, Debug)]
pub struct Newcomer<'a> {
    pub owner: &'a str,
    /// It brings a verified status or front (not just a token).
    pub verified: bool,
}

/// What to do with a newcomer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admission {
    /// There is a free place.
    Free,
    /// Make room by forgetting the run at this index of the standings.
    Evict(usize),
    /// No place is owed: the newcomer is not kept (counted).
    Refused,
}

/// Where `newcomer` goes on a board whose runs stand as `held`.
pub fn admit(held: &[Standing], newcomer: Newcomer) -> Admission {
    if held.len() < MAX_RUNS {
        return Admission::Free;
    }
    let least_active = |hold: Hold, owner: Option<&str>| {
        held.iter()
            .enumerate()
            .filter(|(_, s)| s.hold == hold && owner.is_none_or(|o| o == s.owner))
            .min_by(|(_, a), (_, b)| a.last_active_s.total_cmp(&b.last_active_s))
            .map(|(i, _)| i)
    };
    if let Some(i) = least_active(Hold::Unverified, None) {
        return Admission::Evict(i);
    }
    if !newcomer.verified {
        return Admission::Refused;
    }
    for hold in [Hold::Ended, Hold::Stale] {
        if let Some(i) = least_active(hold, None) {
            return Admission::Evict(i);
        }
    }
    // All active: only an owner with fewer places than the owner with most takes one from it.
    let active_of = |owner: &str| held.iter().filter(|s| s.hold == Hold::Active && s.owner == owner).count();
    let top = held.iter().map(|s| s.owner).max_by_key(|owner| active_of(owner));
    match top {
        Some(top) if active_of(top) > active_of(newcomer.owner) + 1 => {
            least_active(Hold::Active, Some(top)).map_or(Admission::Refused, Admission::Evict)
        }
        _ => Admission::Refused,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing(owner: &str, hold: Hold, last_active_s: f64) -> Standing<'_> {
        Standing { owner, hold, last_active_s }
    }

    fn full(hold: Hold) -> Vec<Standing<'static>> {
        (0..MAX_RUNS).map(|i| standing("open", hold, i as f64)).collect()
    }

    const VERIFIED: Newcomer = Newcomer { owner: "open", verified: true };
    const TOKEN_ONLY: Newcomer = Newcomer { owner: "open", verified: false };

    #[test]
    fn a_free_place_is_taken_by_anyone() {
        let held = vec![standing("open", Hold::Active, 0.0)];
        assert_eq!(admit(&held, TOKEN_ONLY), Admission::Free);
    }

    #[test]
    fn unverified_runs_give_way_first_the_least_recently_active_one() {
        let mut held = full(Hold::Active);
        held[7] = standing("open", Hold::Unverified, 50.0);
        held[9] = standing("open", Hold::Unverified, 40.0);
        held[3] = standing("open", Hold::Ended, 0.0);
        assert_eq!(admit(&held, VERIFIED), Admission::Evict(9));
        assert_eq!(admit(&held, TOKEN_ONLY), Admission::Evict(9), "a token may displace another token");
    }

    #[test]
    fn a_token_alone_never_displaces_a_run_that_verified() {
        for hold in [Hold::Ended, Hold::Stale, Hold::Active] {
            assert_eq!(admit(&full(hold), TOKEN_ONLY), Admission::Refused, "{hold:?}");
        }
    }

    #[test]
    fn a_verified_newcomer_takes_an_ended_place_then_a_stale_one_never_an_active_one_of_its_share() {
        let mut held = full(Hold::Active);
        held[5] = standing("open", Hold::Stale, 1.0);
        held[6] = standing("open", Hold::Ended, 100.0);
        assert_eq!(admit(&held, VERIFIED), Admission::Evict(6), "ended before stale, however recent");
        held[6] = standing("open", Hold::Active, 100.0);
        assert_eq!(admit(&held, VERIFIED), Admission::Evict(5));
        held[5] = standing("open", Hold::Active, 1.0);
        assert_eq!(admit(&held, VERIFIED), Admission::Refused, "all active, and one owner: first come");
    }

    #[test]
    fn an_owner_with_fewer_places_takes_one_from_the_owner_with_most() {
        let mut held: Vec<Standing> = (0..MAX_RUNS).map(|i| standing("mallory", Hold::Active, i as f64)).collect();
        let alice = Newcomer { owner: "alice", verified: true };
        assert_eq!(admit(&held, alice), Admission::Evict(0), "mallory's least recently active run");
        // Shares even out and then stop: 16 places each.
        for slot in held.iter_mut().take(16) {
            *slot = standing("alice", Hold::Active, 100.0);
        }
        assert_eq!(admit(&held, alice), Admission::Refused, "alice holds her share");
        let mallory = Newcomer { owner: "mallory", verified: true };
        assert_eq!(admit(&held, mallory), Admission::Refused, "and so does mallory");
        held[16] = standing("alice", Hold::Active, 100.0);
        assert!(matches!(admit(&held, mallory), Admission::Evict(i) if held[i].owner == "alice"));
        assert_eq!(
            admit(&held, Newcomer { owner: "mallory", verified: false }),
            Admission::Refused,
            "but not with a token alone"
        );
    }

    #[test]
    fn the_hold_follows_what_the_run_proved_and_when() {
        assert_eq!(Hold::of(None, false, 0.0), Hold::Unverified);
        assert_eq!(Hold::of(None, true, 0.0), Hold::Unverified, "an ended run that never verified holds nothing");
        assert_eq!(Hold::of(Some(0.0), true, 1.0), Hold::Ended);
        assert_eq!(Hold::of(Some(0.0), false, STALE_S), Hold::Active);
        assert_eq!(Hold::of(Some(0.0), false, STALE_S + 1.0), Hold::Stale);
    }
}
