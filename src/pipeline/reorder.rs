//! The reordering window: inputs arrive roughly in time order (different links, different
//! latencies); they are released in sample-time order once the arrival timeline has passed
//! their time plus the window.
//!
//! The window is driven by the *arrival* times of the inputs themselves (the newest arrival
//! is the watermark), never by a wall-clock timer, so a replay of the recorded arrivals
//! releases exactly the same inputs in exactly the same order.

use super::types::Input;

/// Inputs whose time is more than this ahead of their arrival are rejected [µs].
pub const MAX_FUTURE_US: u64 = 1_000_000;

/// Sorted buffer of pending inputs.
#[derive(Debug, Clone)]
pub struct ReorderBuffer {
    window_us: u64,
    pending: Vec<(u64, Input)>,
    seq: u64,
    watermark: u64,
    released_t: Option<u64>,
}

/// Why an input was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Older than an input already released.
    Late,
    /// Too far ahead of its arrival time.
    Future,
}

impl ReorderBuffer {
    /// A buffer with the given window [µs].
    pub fn new(window_us: u64) -> Self {
        Self {
            window_us,
            pending: Vec::with_capacity(256),
            seq: 0,
            watermark: 0,
            released_t: None,
        }
    }

    /// The newest arrival time seen [µs].
    pub fn watermark(&self) -> u64 {
        self.watermark
    }

    /// Pending inputs.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// No pending input.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// Adds an input that arrived at `arrival_us`. Inputs with equal times keep their
    /// arrival order.
    pub fn push(&mut self, arrival_us: u64, input: Input) -> Result<(), Refused> {
        self.watermark = self.watermark.max(arrival_us);
        if self.released_t.is_some_and(|r| input.t_us < r) {
            return Err(Refused::Late);
        }
        if input.t_us > arrival_us.saturating_add(MAX_FUTURE_US) {
            return Err(Refused::Future);
        }
        self.seq += 1;
        // Insert after every pending input with time <= t (stable for equal times).
        let at = self.pending.partition_point(|(_, p)| p.t_us <= input.t_us);
        self.pending.insert(at, (self.seq, input));
        Ok(())
    }

    /// Moves the arrival timeline to `arrival_us` without an input.
    pub fn advance(&mut self, arrival_us: u64) {
        self.watermark = self.watermark.max(arrival_us);
    }

    /// The oldest input whose window has passed.
    pub fn pop_ready(&mut self) -> Option<Input> {
        let (_, first) = self.pending.first()?;
        if first.t_us.saturating_add(self.window_us) <= self.watermark {
            self.pop_any()
        } else {
            None
        }
    }

    /// The oldest input regardless of the window (end of stream).
    pub fn pop_any(&mut self) -> Option<Input> {
        if self.pending.is_empty() {
            return None;
        }
        let (_, input) = self.pending.remove(0);
        self.released_t = Some(input.t_us);
        Some(input)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::types::{ImuSample, InputKind};
    use nalgebra::Vector3;

    fn imu(t_us: u64, tag: f64) -> Input {
        Input {
            t_us,
            kind: InputKind::Imu(ImuSample {
                accel_b: Vector3::new(tag, 0.0, 0.0),
                gyro_b: Vector3::zeros(),
            }),
        }
    }

    fn tag(i: &Input) -> f64 {
        match i.kind {
            InputKind::Imu(s) => s.accel_b.x,
            _ => unreachable!(),
        }
    }

    #[test]
    fn releases_in_time_order_after_the_window() {
        let mut b = ReorderBuffer::new(20_000);
        b.push(10_000, imu(9_000, 1.0)).unwrap();
        b.push(12_000, imu(5_000, 2.0)).unwrap(); // arrives late but inside the window
        b.push(12_000, imu(9_000, 3.0)).unwrap(); // same time as the first: after it
        assert!(
            b.pop_ready().is_none(),
            "window not passed at watermark 12 ms"
        );
        b.advance(29_000);
        assert_eq!(tag(&b.pop_ready().unwrap()), 2.0); // t = 5 ms (25 ms ≤ 29 ms)
        let t = b.pop_ready().unwrap();
        assert_eq!((t.t_us, tag(&t)), (9_000, 1.0)); // t = 9 ms, 29 ms ≤ 29 ms
        assert_eq!(tag(&b.pop_ready().unwrap()), 3.0);
        assert!(b.pop_ready().is_none());
        // Older than the last released: late.
        assert_eq!(b.push(30_000, imu(8_999, 4.0)), Err(Refused::Late));
        // Equal to the last released: accepted.
        assert!(b.push(30_000, imu(9_000, 5.0)).is_ok());
        assert_eq!(
            b.push(30_000, imu(30_000 + MAX_FUTURE_US + 1, 6.0)),
            Err(Refused::Future)
        );
        assert_eq!(b.len(), 1);
        assert_eq!(tag(&b.pop_any().unwrap()), 5.0);
        assert!(b.is_empty());
    }

    #[test]
    fn zero_window_releases_each_input_at_its_arrival() {
        let mut b = ReorderBuffer::new(0);
        b.push(1_000, imu(900, 1.0)).unwrap();
        assert_eq!(tag(&b.pop_ready().unwrap()), 1.0);
        b.push(1_100, imu(1_200, 2.0)).unwrap(); // stamped after its arrival: waits
        assert!(b.pop_ready().is_none());
        b.advance(1_200);
        assert_eq!(tag(&b.pop_ready().unwrap()), 2.0);
    }
}
