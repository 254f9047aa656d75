//! Rate limit for log lines that a misbehaving peer can repeat at its message rate (a clock
//! that keeps jumping, a flood of bad frames): at most one line per period, carrying how
//! many were suppressed since the last. A timestamp and a counter; a crate would bring more
//! than it saves here, and the caller's own clock keeps replay deterministic.

/// At most one event per `period_us`, with the count of those suppressed in between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RateLimit {
    period_us: u64,
    last_us: Option<u64>,
    suppressed: u64,
}

impl RateLimit {
    /// One event per `period_us` [µs].
    pub const fn new(period_us: u64) -> Self {
        Self {
            period_us,
            last_us: None,
            suppressed: 0,
        }
    }

    /// An event at `now_us`: `Some(suppressed since the last one logged)` if it is to be
    /// logged, `None` if it is suppressed (and counted).
    pub fn allow(&mut self, now_us: u64) -> Option<u64> {
        match self.last_us {
            Some(l) if now_us.saturating_sub(l) < self.period_us && now_us >= l => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last_us = Some(now_us);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::RateLimit;

    #[test]
    fn one_event_per_period_with_the_suppressed_count() {
        let mut r = RateLimit::new(5_000_000);
        assert_eq!(r.allow(0), Some(0));
        let logged: Vec<Option<u64>> = (1..=1000).map(|k| r.allow(k * 20_000)).collect();
        // 20 s at 50 Hz: one line every 5 s, each saying how many it stood for.
        let lines: Vec<u64> = logged.iter().flatten().copied().collect();
        assert_eq!(lines, vec![249, 249, 249, 249]);
        // A clock that went back is never held against the next event.
        assert_eq!(r.allow(1_000), Some(0));
    }
}
