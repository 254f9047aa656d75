//! Capped exponential back-off for re-opening a lost TCP or serial link.

use std::time::Duration;

/// Capped exponential back-off: `initial, initial·factor, …` up to `max`.
///
/// [`Backoff::reset`] after a connection has stayed up for a while (the link task resets
/// once a valid frame arrives), so a flapping link does not stay at the cap forever, while
/// a dead peer is retried at most once per `max`.
#[derive(Debug, Clone)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    factor: f64,
    next: Duration,
    attempts: u32,
}

impl Default for Backoff {
    /// 100 ms doubling up to 5 s.
    fn default() -> Self {
        Self::new(Duration::from_millis(100), Duration::from_secs(5), 2.0)
    }
}

impl Backoff {
    /// A back-off starting at `initial`, multiplied by `factor` (≥ 1) each attempt,
    /// capped at `max` (≥ `initial`).
    pub fn new(initial: Duration, max: Duration, factor: f64) -> Self {
        let factor = if factor.is_finite() && factor >= 1.0 {
            factor
        } else {
            2.0
        };
        let max = max.max(initial);
        Self {
            initial,
            max,
            factor,
            next: initial,
            attempts: 0,
        }
    }

    /// The delay to wait before the next attempt; advances the schedule.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.attempts = self.attempts.saturating_add(1);
        let grown = d.as_secs_f64() * self.factor;
        self.next = if grown >= self.max.as_secs_f64() {
            self.max
        } else {
            Duration::from_secs_f64(grown)
        };
        d
    }

    /// Attempts since the last reset.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// Back to the initial delay (after a successful connection).
    pub fn reset(&mut self) {
        self.next = self.initial;
        self.attempts = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_then_caps_then_resets() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_millis(1000), 2.0);
        let got: Vec<u128> = (0..7).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(got, vec![100, 200, 400, 800, 1000, 1000, 1000]);
        assert_eq!(b.attempts(), 7);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
        assert_eq!(b.attempts(), 1);
    }

    #[test]
    fn bad_parameters_are_sanitized() {
        // factor < 1 or NaN would shrink or stall the schedule: falls back to doubling.
        let mut b = Backoff::new(
            Duration::from_millis(10),
            Duration::from_millis(5),
            f64::NAN,
        );
        // max below initial is raised to initial.
        assert_eq!(b.next_delay(), Duration::from_millis(10));
        assert_eq!(b.next_delay(), Duration::from_millis(10));
        let mut b = Backoff::new(Duration::from_millis(10), Duration::from_millis(100), 0.5);
        assert_eq!(b.next_delay(), Duration::from_millis(10));
        assert_eq!(b.next_delay(), Duration::from_millis(20));
    }
}
