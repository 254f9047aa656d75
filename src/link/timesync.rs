//! Alignment of the autopilot's clock (`time_boot_ms`, `time_usec`) to the daemon's
//! monotonic clock.
//!
//! Model: a message stamped `r` by the autopilot is received at local time
//! `l = r + θ(l) + d`, with θ the clock offset (slowly drifting: the two crystals differ
//! by tens of ppm) and `d ≥ 0` the transport delay (serialisation, radio, OS scheduling;
//! heavy-tailed jitter). Every sample therefore gives an upper bound `o = l − r ≥ θ`, and
//! the smallest `o` seen recently is the tightest bound: the estimator keeps, per time
//! bucket (default 1 s), the minimum offset and the local time it was seen at, and
//! predicts `θ̂(t) = min_b (o_b + ŝ·(t − t_b))` over the last few buckets (default 5),
//! with `ŝ` the drift rate, estimated robustly (Theil–Sen median of the pairwise slopes
//! of the bucket minima, clamped to ±`max_drift_ppm`). A burst of late packets raises
//! only its own bucket's minimum and is ignored by the outer minimum; a single
//! late-by-seconds packet changes nothing.
//!
//! The estimate includes the link's *minimum* delay (it cannot be observed one-way);
//! on a companion computer wired to the autopilot that is well below a millisecond of
//! serialisation time.
//!
//! Reboot: the remote clock restarting (a timestamp more than `reboot_backwards` older
//! than the newest seen) or jumping forward past the current bound by more than
//! `forward_jump` resets the estimator and reports it, so the daemon can reset its
//! stream requests and flag the discontinuity.

/// Tuning of the [`ClockAligner`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClockAlignerConfig {
    /// Length of one min-bucket [µs].
    pub bucket_us: i64,
    /// Number of buckets kept (window = `bucket_us · buckets`), 2..=16.
    pub buckets: usize,
    /// Clamp of the drift-rate estimate [ppm].
    pub max_drift_ppm: f64,
    /// A remote timestamp this much older than the newest one means a reboot [µs].
    pub reboot_backwards_us: i64,
    /// An offset sample this much below the current bound means a clock jump [µs].
    pub forward_jump_us: i64,
}

impl Default for ClockAlignerConfig {
    fn default() -> Self {
        Self {
            bucket_us: 1_000_000,
            buckets: 5,
            max_drift_ppm: 500.0,
            reboot_backwards_us: 500_000,
            forward_jump_us: 500_000,
        }
    }
}

/// Why the estimator was reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockReset {
    /// The remote clock went backwards (autopilot reboot).
    RemoteWentBack,
    /// The remote clock jumped forward beyond any plausible drift.
    RemoteJumpedForward,
}

/// The result of aligning one remote timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Aligned {
    /// The remote timestamp mapped to the daemon's clock [µs]; never later than the
    /// receive time.
    pub local_us: i64,
    /// Set when this sample reset the estimator.
    pub reset: Option<ClockReset>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    /// Local time the bucket started [µs].
    start: i64,
    /// Smallest offset l − r seen in the bucket [µs].
    min_offset: i64,
    /// Local time of that sample [µs].
    t_at_min: i64,
}

const MAX_BUCKETS: usize = 16;

/// Sliding-minimum clock-offset estimator with drift tracking and reboot detection.
///
/// Pure logic, no allocation after construction; times are plain integers in µs so the
/// caller decides the clock (the link uses its monotonic epoch).
#[derive(Debug, Clone)]
pub struct ClockAligner {
    cfg: ClockAlignerConfig,
    buckets: [Bucket; MAX_BUCKETS],
    len: usize,
    drift: f64,
    newest_remote: Option<i64>,
    resets: u32,
    samples: u64,
    /// The discontinuity warning, at most every 5 s of local time (a remote clock that keeps
    /// jumping would otherwise log at its message rate).
    warn_limit: crate::log_limit::RateLimit,
}

impl Default for ClockAligner {
    fn default() -> Self {
        Self::new(ClockAlignerConfig::default())
    }
}

impl ClockAligner {
    /// A new estimator; `buckets` is clamped to 2..=16.
    pub fn new(mut cfg: ClockAlignerConfig) -> Self {
        cfg.buckets = cfg.buckets.clamp(2, MAX_BUCKETS);
        cfg.bucket_us = cfg.bucket_us.max(1);
        Self {
            cfg,
            buckets: [Bucket {
                start: 0,
                min_offset: 0,
                t_at_min: 0,
            }; MAX_BUCKETS],
            len: 0,
            drift: 0.0,
            newest_remote: None,
            resets: 0,
            samples: 0,
            warn_limit: crate::log_limit::RateLimit::new(5_000_000),
        }
    }

    /// Number of resets (reboots or jumps) so far.
    pub fn resets(&self) -> u32 {
        self.resets
    }

    /// Samples since the last reset.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Current drift-rate estimate [ppm] (offset growth per local time).
    pub fn drift_ppm(&self) -> f64 {
        self.drift * 1e6
    }

    /// The offset bound θ̂ predicted at local time `t` [µs], if any sample was seen.
    pub fn offset_at(&self, t: i64) -> Option<i64> {
        if self.len == 0 {
            return None;
        }
        let mut best = f64::INFINITY;
        for b in &self.buckets[..self.len] {
            let pred = b.min_offset as f64 + self.drift * (t - b.t_at_min) as f64;
            best = best.min(pred);
        }
        Some(best.round() as i64)
    }

    /// Maps a remote timestamp `remote_us` received at local time `local_rx_us`.
    pub fn align(&mut self, remote_us: u64, local_rx_us: i64) -> Aligned {
        let remote = i64::try_from(remote_us).unwrap_or(i64::MAX);
        let offset = local_rx_us.saturating_sub(remote);
        let mut reset = None;
        if let Some(newest) = self.newest_remote {
            if remote < newest - self.cfg.reboot_backwards_us {
                reset = Some(ClockReset::RemoteWentBack);
            }
        }
        if reset.is_none() {
            if let Some(bound) = self.offset_at(local_rx_us) {
                if offset < bound - self.cfg.forward_jump_us {
                    reset = Some(ClockReset::RemoteJumpedForward);
                }
            }
        }
        if let Some(why) = reset {
            if let Some(suppressed) = self.warn_limit.allow(local_rx_us.max(0) as u64) {
                tracing::warn!(
                    ?why,
                    remote_us,
                    newest_remote_us = self.newest_remote,
                    suppressed,
                    "autopilot clock discontinuity: time alignment reset"
                );
            }
            self.len = 0;
            self.drift = 0.0;
            self.newest_remote = None;
            self.samples = 0;
            self.resets += 1;
        }
        self.newest_remote = Some(self.newest_remote.map_or(remote, |n| n.max(remote)));
        self.samples += 1;
        self.insert(offset, local_rx_us);
        let bound = self.offset_at(local_rx_us).unwrap_or(offset);
        // Never map a sample later than its arrival: the drift projection may overshoot.
        let local = remote.saturating_add(bound).min(local_rx_us);
        Aligned {
            local_us: local,
            reset,
        }
    }

    fn insert(&mut self, offset: i64, t: i64) {
        // Expire buckets older than the window.
        let window = self.cfg.bucket_us * self.cfg.buckets as i64;
        let mut keep = 0;
        for i in 0..self.len {
            if t - self.buckets[i].start < window {
                self.buckets[keep] = self.buckets[i];
                keep += 1;
            }
        }
        let expired = keep != self.len;
        self.len = keep;
        match self.len.checked_sub(1).map(|i| &mut self.buckets[i]) {
            Some(cur) if t - cur.start < self.cfg.bucket_us => {
                if offset < cur.min_offset {
                    cur.min_offset = offset;
                    cur.t_at_min = t;
                }
            }
            _ => {
                if self.len == self.cfg.buckets {
                    self.buckets.copy_within(1..self.len, 0);
                    self.len -= 1;
                }
                self.buckets[self.len] = Bucket {
                    start: t,
                    min_offset: offset,
                    t_at_min: t,
                };
                self.len += 1;
                self.update_drift();
                return;
            }
        }
        if expired {
            self.update_drift();
        }
    }

    /// Theil–Sen slope of the completed buckets' minima (all but the newest, which is
    /// still filling), clamped to ±max_drift.
    fn update_drift(&mut self) {
        let n = self.len.saturating_sub(1);
        if n < 3 {
            return;
        }
        let mut slopes = [0.0f64; MAX_BUCKETS * (MAX_BUCKETS - 1) / 2];
        let mut k = 0;
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (self.buckets[i], self.buckets[j]);
                let dt = (b.t_at_min - a.t_at_min) as f64;
                if dt > 0.0 {
                    slopes[k] = (b.min_offset - a.min_offset) as f64 / dt;
                    k += 1;
                }
            }
        }
        if k == 0 {
            return;
        }
        let s = &mut slopes[..k];
        s.sort_by(|a, b| a.total_cmp(b));
        let median = if k % 2 == 1 {
            s[k / 2]
        } else {
            0.5 * (s[k / 2 - 1] + s[k / 2])
        };
        let lim = self.cfg.max_drift_ppm * 1e-6;
        self.drift = median.clamp(-lim, lim);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Small deterministic generator (xorshift) for jitter.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        /// Heavy-tailed delay: usually a few ms, sometimes hundreds.
        fn delay_us(&mut self, base: f64) -> i64 {
            let u = self.uniform();
            let tail = if self.uniform() < 0.02 {
                300_000.0
            } else {
                0.0
            };
            (base + 30_000.0 * u * u + tail) as i64
        }
    }

    /// Simulates a remote clock `r(t) = (t - t_boot)·(1 + rate_err)` sampled at 100 Hz.
    struct Clock {
        /// Local start [µs].
        t0: i64,
        /// Duration [s].
        dur_s: f64,
        /// Local time of the remote clock's zero [µs].
        t_boot: i64,
        /// Remote rate error (1e-6 = 1 ppm fast).
        rate_err: f64,
        /// Minimum link delay [µs].
        base_delay: f64,
    }

    fn run(
        al: &mut ClockAligner,
        rng: &mut Rng,
        c: Clock,
        mut check: impl FnMut(i64, i64, Aligned),
    ) {
        let Clock {
            t0,
            dur_s,
            t_boot,
            rate_err,
            base_delay,
        } = c;
        let n = (dur_s * 100.0) as i64;
        for k in 0..n {
            let t_tx = t0 + k * 10_000;
            let remote = ((t_tx - t_boot) as f64 * (1.0 + rate_err)) as u64;
            let t_rx = t_tx + rng.delay_us(base_delay);
            let a = al.align(remote, t_rx);
            check(t_tx, t_rx, a);
        }
    }

    #[test]
    fn rejects_link_jitter() {
        let mut al = ClockAligner::default();
        let mut rng = Rng(0x1234_5678);
        let mut worst_raw = 0i64;
        let mut worst = 0i64;
        run(
            &mut al,
            &mut rng,
            Clock {
                t0: 7_000_000,
                dur_s: 20.0,
                t_boot: 3_000_000,
                rate_err: 0.0,
                base_delay: 1_000.0,
            },
            |t_tx, t_rx, a| {
                assert!(a.reset.is_none());
                assert!(a.local_us <= t_rx);
                if t_tx > 9_000_000 {
                    worst_raw = worst_raw.max(t_rx - t_tx);
                    worst = worst.max((a.local_us - t_tx - 1_000).abs());
                }
            },
        );
        // Raw receive times are off by up to ~330 ms; aligned times by < 0.5 ms beyond
        // the 1 ms minimum link delay (which is unobservable one-way).
        assert!(worst_raw > 250_000, "{worst_raw}");
        assert!(worst < 500, "worst aligned error {worst} µs");
    }

    #[test]
    fn tracks_drift() {
        // Remote crystal 200 ppm fast: the offset shrinks by 12 ms over 60 s.
        let mut al = ClockAligner::default();
        let mut rng = Rng(42);
        let mut worst = 0i64;
        run(
            &mut al,
            &mut rng,
            Clock {
                t0: 1_000_000,
                dur_s: 60.0,
                t_boot: 0,
                rate_err: 200e-6,
                base_delay: 500.0,
            },
            |t_tx, _, a| {
                assert!(a.reset.is_none());
                if t_tx > 8_000_000 {
                    worst = worst.max((a.local_us - t_tx - 500).abs());
                }
            },
        );
        assert!(
            (al.drift_ppm() + 200.0).abs() < 20.0,
            "drift {} ppm",
            al.drift_ppm()
        );
        assert!(worst < 800, "worst aligned error under drift {worst} µs");
        // Without drift tracking, a 5 s sliding minimum lags by 200 ppm · 5 s = 1 ms.
    }

    #[test]
    fn reboot_resets_and_recovers() {
        let mut al = ClockAligner::default();
        let mut rng = Rng(7);
        run(
            &mut al,
            &mut rng,
            Clock {
                t0: 0,
                dur_s: 30.0,
                t_boot: -10_000_000,
                rate_err: 0.0,
                base_delay: 1_000.0,
            },
            |_, _, a| assert!(a.reset.is_none()),
        );
        // The autopilot reboots at t = 31 s: its clock restarts from 0.
        let mut resets = Vec::new();
        let mut worst_after_1s = 0i64;
        run(
            &mut al,
            &mut rng,
            Clock {
                t0: 31_000_000,
                dur_s: 10.0,
                t_boot: 31_000_000,
                rate_err: 0.0,
                base_delay: 1_000.0,
            },
            |t_tx, _, a| {
                if let Some(r) = a.reset {
                    resets.push((t_tx, r));
                }
                if t_tx > 33_000_000 {
                    worst_after_1s = worst_after_1s.max((a.local_us - t_tx - 1_000).abs());
                }
            },
        );
        assert_eq!(resets, vec![(31_000_000, ClockReset::RemoteWentBack)]);
        assert_eq!(al.resets(), 1);
        assert!(worst_after_1s < 500, "{worst_after_1s} µs");
    }

    #[test]
    fn forward_jump_resets_but_reordering_does_not() {
        let mut al = ClockAligner::default();
        for k in 0..200 {
            let t = k * 10_000;
            assert!(al.align((t + 5_000_000) as u64, t + 1_000).reset.is_none());
        }
        // A message stamped 50 ms older than the newest one (another stream, reordered):
        // no reset, mapped 50 ms earlier.
        let a = al.align(5_000_000 + 1_940_000, 2_000_000);
        assert_eq!(a.reset, None);
        assert_eq!(a.local_us, 1_941_000);
        // Remote clock jumps 10 s ahead: reset.
        let a = al.align(5_000_000 + 12_000_000, 2_010_000);
        assert_eq!(a.reset, Some(ClockReset::RemoteJumpedForward));
        assert_eq!(a.local_us, 2_010_000);
        assert_eq!(al.resets(), 1);
        assert_eq!(al.samples(), 1);
    }
}
