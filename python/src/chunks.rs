//! How a long `evaluate` is cut into chunks: each chunk runs with the GIL released, and between
//! two chunks Python's signals are checked, so Ctrl-C is answered within one chunk's time. Chunks
//! grow from a few lane groups per thread to about [`TARGET_S`] of work, always whole lane groups
//! per thread so every simulator batch is full. A design's result does not depend on its batch,
//! so the cut changes no bit. Pure: the caller measures the time.

use common::simulate::LANES;

/// About this much work per chunk, s: well under the second Ctrl-C must be answered in, and
/// long enough that starting the chunk's threads (tens of µs) is lost in it.
pub const TARGET_S: f64 = 0.05;

/// The size of the next chunk, learned from the time of the last ones.
pub struct Chunker {
    /// Designs per lane-group row: every chunk is a multiple of this.
    quantum: usize,
    size: usize,
}

impl Chunker {
    pub fn new(threads: usize) -> Self {
        let quantum = threads.max(1) * LANES;
        Self { quantum, size: 4 * quantum }
    }

    /// Designs in the next chunk, when `remaining` are left.
    pub fn next(&self, remaining: usize) -> usize {
        self.size.min(remaining)
    }

    /// The last chunk of `n` designs took `seconds`.
    pub fn measured(&mut self, n: usize, seconds: f64) {
        if n < self.size || !(seconds.is_finite() && seconds > 0.0) {
            return;
        }
        // At most four times larger at once: a first chunk timed on a cold cache says little.
        let wanted = (n as f64 * TARGET_S / seconds).min(4.0 * self.size as f64);
        self.size = ((wanted as usize) / self.quantum).max(1) * self.quantum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_grow_to_the_target_in_whole_lane_groups_and_never_pass_the_rest() {
        let mut c = Chunker::new(2);
        assert_eq!(c.next(5), 5);
        assert_eq!(c.next(1000), 64);
        // 64 designs in 1 ms: 50 ms would be 3,200, but growth is capped at four times.
        c.measured(64, 1e-3);
        assert_eq!(c.next(100_000), 256);
        c.measured(256, 4e-3);
        assert_eq!(c.next(100_000), 1024);
        c.measured(1024, 16e-3);
        assert_eq!(c.next(100_000), 3200);
        assert_eq!(c.next(100_000) % 16, 0);
        // Slow designs shrink it, never below one lane group per thread.
        c.measured(3200, 100.0);
        assert_eq!(c.next(100_000), 16);
    }
}
