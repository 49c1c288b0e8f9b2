//! Review finding: the overdue-lease queue grows with time, not with population + workers.
//! (Its own test binary: it counts the heap bytes in use with a global allocator.)

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};
use std::time::Duration;

use dispatcher::DispatchSettings;
use protocol::ResultBatch;
use support::*;

struct Counting;
static IN_USE: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        IN_USE.fetch_add(l.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        IN_USE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        IN_USE.fetch_add(new as isize - l.size() as isize, Ordering::Relaxed);
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Finding: `lose_lease` pushes every lease that passes its deadline onto `overdue`, but a lease
/// closed later (handed back, even empty) leaves its id there: `overdue_items` goes down, so the
/// budget loop that would pop it never runs. 100 names that let their leases pass the deadline
/// and then hand them back empty grow the dispatcher by ~16 bytes per lease per 2 s, for as long
/// as the generation lasts (and the other findings make generations last).
#[test]
fn overdue_ids_accumulate_while_a_generation_lasts() {
    let mut h = Harness::new(DispatchSettings::default());
    // An honest worker measures the run's speed, so deadlines are the 2 s floor, not 60 s.
    h.appear("meter");
    h.generation(0, 4);
    let l = h.pull_lease(request("meter", None)).unwrap();
    h.advance(Duration::from_millis(1));
    h.pull(request("meter", Some(results(l.lease, &l.items))));
    let names: Vec<String> = (0..100).map(|i| format!("late-{i}")).collect();
    for n in &names {
        h.appear(n);
    }
    // A population of 1000, so that the overdue budget (2 x 1000 candidates) is never reached.
    h.generation(1, 1000);
    let mut pulls: Vec<Option<dispatcher::PullId>> = vec![None; names.len()];
    let mut sample = |h: &mut Harness, cycles: usize| {
        for _ in 0..cycles {
            for (i, n) in names.iter().enumerate() {
                // Hands back (empty) whatever its last pull was given, once its deadline passed.
                let back = pulls[i].and_then(|p| h.lease_of(p)).map(|l| ResultBatch { lease: l.lease, items: vec![] });
                if pulls[i].is_some_and(|p| h.answer(p).is_none()) {
                    continue; // still held
                }
                pulls[i] = Some(h.pull(request(n, back)));
            }
            h.advance(Duration::from_millis(2100)); // past the 2 s deadline floor
            let keep: std::collections::HashSet<_> = pulls.iter().flatten().copied().collect();
            h.answers.retain(|p, _| keep.contains(p)); // the harness's own memory, not the dispatcher's
            h.logs.clear();
        }
        IN_USE.load(Ordering::Relaxed)
    };
    let warm = sample(&mut h, 200);
    let later = sample(&mut h, 2000);
    let f = h.d.footprint();
    eprintln!("heap in use after 200 cycles: {warm} B; after 2200 cycles: {later} B; footprint {f:?}");
    assert!(later - warm < 1 << 20, "the dispatcher grew by {} bytes with a constant population", later - warm);
}
