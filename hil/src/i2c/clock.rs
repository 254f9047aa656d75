//! Time for the emulated chips: real monotonic time in live mode, simulated time in
//! fast mode (the test or the world advances it).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// A monotonic microsecond clock.
pub trait Clock: Send + Sync {
    /// Microseconds since the clock's epoch; never decreases.
    fn now_us(&self) -> u64;
}

/// Real time: microseconds since construction.
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    start: Instant,
}

impl MonotonicClock {
    /// A clock starting at 0 now.
    pub fn new() -> Self {
        MonotonicClock {
            start: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
}

/// Simulated time, shared by clones; only moves when told to.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    t_us: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock at 0 µs.
    pub fn new() -> Self {
        Self::default()
    }
    /// Advances by `dt_us`.
    pub fn advance_us(&self, dt_us: u64) {
        self.t_us.fetch_add(dt_us, Ordering::SeqCst);
    }
    /// Moves to `t_us` if that is later than now (time never runs backwards).
    pub fn advance_to_us(&self, t_us: u64) {
        self.t_us.fetch_max(t_us, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now_us(&self) -> u64 {
        self.t_us.load(Ordering::SeqCst)
    }
}
