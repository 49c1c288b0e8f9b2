//! Log lines rate-limited per reason: the first of a kind is written at once, the rest are
//! counted and summarised at most once per period, so a flood of bad messages cannot flood the
//! log. Pure: the caller passes the time and collects the lines.

use std::collections::BTreeMap;
use std::time::Duration;

/// How serious a line is (the adapter maps it onto `tracing`'s levels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warn,
}

/// One line to write.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogLine {
    pub level: Level,
    pub text: String,
}

#[derive(Default)]
struct Reason {
    last_written: Option<Duration>,
    suppressed: u64,
    level: Option<Level>,
}

/// Per-reason limiter. The set of reasons is fixed by the code (`&'static str`), so its memory is
/// bounded whatever arrives.
pub struct LogLimiter {
    period: Duration,
    reasons: BTreeMap<&'static str, Reason>,
}

impl LogLimiter {
    pub fn new(period: Duration) -> Self {
        Self { period, reasons: BTreeMap::new() }
    }

    /// Writes `text()` now if no line of this reason was written within the period, else counts it.
    pub fn log(
        &mut self,
        now: Duration,
        level: Level,
        reason: &'static str,
        text: impl FnOnce() -> String,
        out: &mut Vec<LogLine>,
    ) {
        let r = self.reasons.entry(reason).or_default();
        r.level = Some(level);
        if r.last_written.is_none_or(|t| now.saturating_sub(t) >= self.period) {
            let mut line = text();
            if r.suppressed > 0 {
                line.push_str(&format!(" ({} more like it before this)", r.suppressed));
            }
            r.suppressed = 0;
            r.last_written = Some(now);
            out.push(LogLine { level, text: line });
        } else {
            r.suppressed += 1;
        }
    }

    /// Summarises the lines counted but not written, for reasons whose period has passed.
    pub fn flush(&mut self, now: Duration, out: &mut Vec<LogLine>) {
        for (reason, r) in &mut self.reasons {
            if r.suppressed > 0 && r.last_written.is_some_and(|t| now.saturating_sub(t) >= self.period) {
                let period = self.period.as_secs_f64();
                out.push(LogLine {
                    level: r.level.unwrap_or(Level::Info),
                    text: format!("{} more `{reason}` events in the last {period:.0} s (only counted)", r.suppressed),
                });
                r.suppressed = 0;
                r.last_written = Some(now);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_becomes_one_line_and_a_count() {
        let mut limiter = LogLimiter::new(Duration::from_secs(10));
        let mut out = Vec::new();
        for i in 0..10_000u64 {
            limiter.log(Duration::from_millis(i), Level::Warn, "flood", || format!("bad message {i}"), &mut out);
        }
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].text, "bad message 0");
        limiter.flush(Duration::from_secs(5), &mut out);
        assert_eq!(out.len(), 1, "not before the period has passed");
        limiter.flush(Duration::from_secs(10), &mut out);
        assert_eq!(out[1].text, "9999 more `flood` events in the last 10 s (only counted)");
        limiter.log(Duration::from_secs(11), Level::Warn, "flood", || "again".into(), &mut out);
        assert_eq!(out.len(), 2, "within the period of the summary");
        limiter.log(Duration::from_secs(21), Level::Warn, "flood", || "later".into(), &mut out);
        assert_eq!(out[2].text, "later (1 more like it before this)");
        limiter.log(Duration::from_secs(21), Level::Info, "other", || "another reason".into(), &mut out);
        assert_eq!(out.len(), 4, "reasons are limited separately");
    }
}
