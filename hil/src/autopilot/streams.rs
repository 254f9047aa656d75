//! Per-message stream scheduling: the interval of every stream, when it is next due,
//! and the MAV_CMD_SET_MESSAGE_INTERVAL semantics (−1 off, 0 default, > 0 interval µs).

use super::profile::Profile;

/// Why an interval request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum IntervalError {
    /// The profile cannot send this message.
    #[error("message id {0} is not a stream of this autopilot")]
    Unsupported(u32),
    /// The interval is not −1, 0 or a positive finite number of µs.
    #[error("interval {0} µs is not valid")]
    BadInterval(i64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    id: u32,
    default_interval: Option<f64>,
    interval: Option<f64>,
    next_due: f64,
}

/// The stream table of one autopilot.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamTable {
    entries: Vec<Entry>,
}

fn interval_of(hz: f64) -> Option<f64> {
    (hz.is_finite() && hz > 0.0).then(|| 1.0 / hz)
}

impl StreamTable {
    /// Every stream of `profile` at its default rate, first due at `t0` [s].
    pub fn new(profile: &Profile, t0: f64) -> Self {
        StreamTable {
            entries: profile
                .streams
                .iter()
                .map(|s| {
                    let d = interval_of(s.default_hz);
                    Entry {
                        id: s.id,
                        default_interval: d,
                        interval: d,
                        next_due: t0,
                    }
                })
                .collect(),
        }
    }

    /// Back to the profile's defaults (what a reboot does), first due at `t0`.
    pub fn reset(&mut self, t0: f64) {
        for e in &mut self.entries {
            e.interval = e.default_interval;
            e.next_due = t0;
        }
    }

    /// The current interval of a stream [s]: `Some(None)` if off, `None` if unknown.
    pub fn interval(&self, id: u32) -> Option<Option<f64>> {
        self.entries.iter().find(|e| e.id == id).map(|e| e.interval)
    }

    /// Sets a stream's interval: `None` off, `Some(s)` every `s` seconds (> 0, finite).
    /// The stream is next due at `now`.
    pub fn set_interval(
        &mut self,
        id: u32,
        interval_s: Option<f64>,
        now: f64,
    ) -> Result<(), IntervalError> {
        if let Some(s) = interval_s {
            if !(s.is_finite() && s > 0.0) {
                return Err(IntervalError::BadInterval((s * 1e6) as i64));
            }
        }
        let e = self
            .entries
            .iter_mut()
            .find(|e| e.id == id)
            .ok_or(IntervalError::Unsupported(id))?;
        e.interval = interval_s;
        e.next_due = now;
        Ok(())
    }

    /// Back to the profile's default rate for one stream; next due at `now`.
    pub fn restore_default(&mut self, id: u32, now: f64) -> Result<(), IntervalError> {
        let e = self
            .entries
            .iter_mut()
            .find(|e| e.id == id)
            .ok_or(IntervalError::Unsupported(id))?;
        e.interval = e.default_interval;
        e.next_due = now;
        Ok(())
    }

    /// Whether the table has a stream for `id`.
    pub fn has(&self, id: u32) -> bool {
        self.entries.iter().any(|e| e.id == id)
    }

    /// Applies MAV_CMD_SET_MESSAGE_INTERVAL as the MAVLink spec words it: `interval_us`
    /// −1 disables, 0 restores the default, > 0 sets the interval. The stream is next
    /// due at `now`. (The profiles' own readings of param2 are in [`super::core`].)
    pub fn set_interval_us(
        &mut self,
        id: u32,
        interval_us: f64,
        now: f64,
    ) -> Result<(), IntervalError> {
        let e = self
            .entries
            .iter_mut()
            .find(|e| e.id == id)
            .ok_or(IntervalError::Unsupported(id))?;
        if !interval_us.is_finite() {
            return Err(IntervalError::BadInterval(i64::MIN));
        }
        let interval = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            e.default_interval
        } else if interval_us > 0.0 {
            Some(interval_us * 1e-6)
        } else {
            return Err(IntervalError::BadInterval(interval_us as i64));
        };
        e.interval = interval;
        e.next_due = now;
        Ok(())
    }

    /// Sets a stream's rate [Hz] (0 = off), as ArduPilot's REQUEST_DATA_STREAM does.
    pub fn set_rate_hz(&mut self, id: u32, hz: f64, now: f64) -> Result<(), IntervalError> {
        let e = self
            .entries
            .iter_mut()
            .find(|e| e.id == id)
            .ok_or(IntervalError::Unsupported(id))?;
        e.interval = interval_of(hz);
        e.next_due = now;
        Ok(())
    }

    /// Appends to `due` the ids of the streams due at `now` and schedules their next
    /// time. A stream that fell more than one interval behind (the caller was late)
    /// skips the missed slots instead of bursting.
    pub fn take_due(&mut self, now: f64, due: &mut Vec<u32>) {
        for e in &mut self.entries {
            let Some(iv) = e.interval else { continue };
            if now + 1e-9 >= e.next_due {
                due.push(e.id);
                e.next_due += iv;
                if e.next_due <= now {
                    e.next_due = now + iv;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::profile::ids;

    fn count(table: &mut StreamTable, id: u32, from: f64, to: f64, dt: f64) -> usize {
        let mut n = 0;
        let mut t = from;
        let mut due = Vec::new();
        while t < to - 1e-12 {
            due.clear();
            table.take_due(t, &mut due);
            n += due.iter().filter(|&&d| d == id).count();
            t += dt;
        }
        n
    }

    #[test]
    fn default_rates_and_interval_semantics() {
        let p = Profile::px4();
        let mut t = StreamTable::new(&p, 0.0);
        // 10 s polled at 1 kHz: 30 Hz odometry gives 300 ± 1.
        let n = count(&mut t, ids::ODOMETRY, 0.0, 10.0, 0.001);
        assert!((299..=301).contains(&n), "{n}");
        // 100 Hz via 10 000 µs.
        t.set_interval_us(ids::ODOMETRY, 10_000.0, 10.0).unwrap();
        let n = count(&mut t, ids::ODOMETRY, 10.0, 12.0, 0.001);
        assert!((199..=201).contains(&n), "{n}");
        // −1 disables, 0 restores the default.
        t.set_interval_us(ids::ODOMETRY, -1.0, 12.0).unwrap();
        assert_eq!(count(&mut t, ids::ODOMETRY, 12.0, 13.0, 0.001), 0);
        assert_eq!(t.interval(ids::ODOMETRY), Some(None));
        t.set_interval_us(ids::ODOMETRY, 0.0, 13.0).unwrap();
        assert_eq!(t.interval(ids::ODOMETRY), Some(Some(1.0 / 30.0)));
        // Off by default, then on.
        assert_eq!(
            count(&mut t, ids::ACTUATOR_OUTPUT_STATUS, 13.0, 14.0, 0.001),
            0
        );
        t.set_interval_us(ids::ACTUATOR_OUTPUT_STATUS, 50_000.0, 14.0)
            .unwrap();
        let n = count(&mut t, ids::ACTUATOR_OUTPUT_STATUS, 14.0, 16.0, 0.001);
        assert!((39..=41).contains(&n), "{n}");
        // Unknown ids and bad intervals are refused and change nothing.
        assert_eq!(
            t.set_interval_us(ids::RAW_IMU, 1000.0, 16.0),
            Err(IntervalError::Unsupported(ids::RAW_IMU))
        );
        assert!(matches!(
            t.set_interval_us(ids::ODOMETRY, -5.0, 16.0),
            Err(IntervalError::BadInterval(-5))
        ));
        assert_eq!(t.interval(ids::ODOMETRY), Some(Some(1.0 / 30.0)));
        // Reset restores every default.
        t.reset(16.0);
        assert_eq!(t.interval(ids::ACTUATOR_OUTPUT_STATUS), Some(None));
    }

    #[test]
    fn a_late_caller_skips_slots_instead_of_bursting() {
        let mut t = StreamTable::new(&Profile::px4(), 0.0);
        let mut due = Vec::new();
        t.take_due(0.0, &mut due);
        due.clear();
        // One poll 1 s late: the 50 Hz stream is sent once, not 50 times.
        t.take_due(1.0, &mut due);
        assert_eq!(due.iter().filter(|&&d| d == ids::HIGHRES_IMU).count(), 1);
    }
}
