//! The sampler thread: all whiskers sampled synchronously at the configured rate.
//!
//! Each cycle (scheduled at t0 + k·period): start a single measurement (SM) on every
//! due chip, wait the conversion time once, read every chip (RM), process the
//! readings ([`WhiskerChannel`]) and send one [`WhiskerEvent`] stamped with a single
//! monotonic time at the middle of the conversions. I2C is blocking, so this runs on a
//! thread of its own; events go out over a bounded `std::sync::mpsc` channel (the tokio
//! daemon bridges it). A full channel drops the event and counts it.
//!
//! Jitter (actual minus scheduled cycle start) and overruns (a cycle starting more than
//! one period late; the schedule then skips ahead, counting each skipped slot) are
//! measured and counted in [`SamplerStats`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;
use serde::Serialize;

use crate::config::Config;
use crate::sensor::bus::{BusDevice, MuxChannel, SharedBus};
use crate::sensor::mlx90393::{self, Axes, Mlx90393};
use crate::sensor::whisker::{Fault, SampleStatus, SensorSample, SensorState, WhiskerChannel};

/// Monotonic time and sleeping, injectable for simulated time.
pub trait Timebase: Send {
    /// Time since the timebase's epoch; never decreases.
    fn now(&self) -> Duration;
    /// Blocks until `t` (returns at once if `t` has passed).
    fn sleep_until(&mut self, t: Duration);
}

/// Real monotonic time (`std::time::Instant`) and `thread::sleep`.
#[derive(Debug, Clone)]
pub struct SystemTimebase {
    start: Instant,
}

impl SystemTimebase {
    /// Epoch = now.
    pub fn new() -> Self {
        SystemTimebase {
            start: Instant::now(),
        }
    }
    /// With the given epoch (e.g. the daemon clock's, so sample times line up with it).
    pub fn with_epoch(start: Instant) -> Self {
        SystemTimebase { start }
    }
    /// The epoch.
    pub fn epoch(&self) -> Instant {
        self.start
    }
}

impl Default for SystemTimebase {
    fn default() -> Self {
        Self::new()
    }
}

impl Timebase for SystemTimebase {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }
    fn sleep_until(&mut self, t: Duration) {
        let now = self.now();
        if t > now {
            std::thread::sleep(t - now);
        }
    }
}

/// `DelayNs` over a [`Timebase`] (for the driver's reset wait).
struct TimebaseDelay<'a, T: Timebase>(&'a mut T);

impl<T: Timebase> DelayNs for TimebaseDelay<'_, T> {
    fn delay_ns(&mut self, ns: u32) {
        let t = self.0.now() + Duration::from_nanos(u64::from(ns));
        self.0.sleep_until(t);
    }
}

/// Timing statistics of the sampler.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SamplerStats {
    /// Cycles run.
    pub cycles: u64,
    /// Scheduled slots missed because a cycle started more than a period late.
    pub overruns: u64,
    /// Largest |actual − scheduled| cycle start [µs].
    pub max_jitter_us: u64,
    /// Sum of |jitter| [µs] (mean = sum / cycles).
    pub sum_jitter_us: u64,
    /// Events dropped because the consumer was not keeping up.
    pub dropped_events: u64,
}

impl SamplerStats {
    /// Mean |jitter| [µs].
    pub fn mean_jitter_us(&self) -> f64 {
        if self.cycles == 0 {
            0.0
        } else {
            self.sum_jitter_us as f64 / self.cycles as f64
        }
    }
}

/// One sampling cycle's output: θ for every healthy sensor that read well, and the raw
/// data and status of every sensor (for WHISKER_RAW).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WhiskerEvent {
    /// Cycle number (0-based, counts skipped slots).
    pub cycle: u64,
    /// Monotonic time at the middle of the conversions [since the timebase epoch].
    pub t_mid: Duration,
    /// Cycle start minus its scheduled time [µs] (negative: early).
    pub jitter_us: i64,
    /// Every configured sensor, in configuration order.
    pub sensors: Vec<SensorSample>,
    /// Timing statistics so far.
    pub stats: SamplerStats,
}

impl WhiskerEvent {
    /// (sensor id, θ [rad]) for every sensor with a good reading this cycle.
    pub fn thetas(&self) -> impl Iterator<Item = (u8, [f64; 2])> + '_ {
        self.sensors
            .iter()
            .filter(|s| s.status == SampleStatus::Ok && s.state == SensorState::Healthy)
            .filter_map(|s| s.theta.map(|t| (s.id, t)))
    }
}

struct Slot<I2C> {
    driver: Mlx90393<I2C>,
    channel: WhiskerChannel,
    initialized: bool,
}

/// Errors building a sampler.
#[derive(Debug, thiserror::Error)]
pub enum SamplerError {
    /// A bus could not be opened.
    #[error("whisker {id}: {message}")]
    Bus {
        /// Sensor id.
        id: u8,
        /// The bus error (names the device and the fix).
        message: String,
    },
    /// Invalid settings.
    #[error("{0}")]
    Config(String),
    /// Offsets do not match the sensors.
    #[error("{got} offsets for {want} whiskers")]
    Offsets {
        /// Offsets given.
        got: usize,
        /// Whiskers configured.
        want: usize,
    },
}

/// The synchronous sampler over chips on bus `I2C` with time from `T`.
pub struct Sampler<I2C, T> {
    slots: Vec<Slot<I2C>>,
    timebase: T,
    chip: mlx90393::Config,
    period: Duration,
    t0: Option<Duration>,
    cycle: u64,
    stats: SamplerStats,
    moving: Arc<AtomicBool>,
}

const AXES: Axes = Axes::XYZT;

impl<B: I2c, T: Timebase> Sampler<BusDevice<B>, T> {
    /// Builds the sampler for every `[[whiskers]]` entry of `cfg`: `open_bus(path)`
    /// gives the shared bus for each distinct `i2c.bus` (opened once), sensors with a
    /// `mux_channel` sit behind the TCA9548A at `sensors.mux_address`. `offsets[i]` are
    /// the calibrated offset angles of `cfg.whiskers[i]`.
    pub fn from_config<E: std::fmt::Display>(
        cfg: &Config,
        offsets: &[[f64; 2]],
        mut open_bus: impl FnMut(&str) -> Result<SharedBus<B>, E>,
        timebase: T,
    ) -> Result<Self, SamplerError> {
        if offsets.len() != cfg.whiskers.len() {
            return Err(SamplerError::Offsets {
                got: offsets.len(),
                want: cfg.whiskers.len(),
            });
        }
        let s = &cfg.sensors;
        let chip = s.chip_config().map_err(SamplerError::Config)?;
        let mut buses: Vec<(String, SharedBus<B>)> = Vec::new();
        let mut slots = Vec::new();
        for (w, off) in cfg.whiskers.iter().zip(offsets) {
            let bus = match buses.iter().find(|(p, _)| *p == w.i2c.bus) {
                Some((_, b)) => b.clone(),
                None => {
                    let b = open_bus(&w.i2c.bus).map_err(|e| SamplerError::Bus {
                        id: w.id,
                        message: e.to_string(),
                    })?;
                    buses.push((w.i2c.bus.clone(), b.clone()));
                    b
                }
            };
            let mux = w.i2c.mux_channel.map(|channel| MuxChannel {
                address: s.mux_address,
                channel,
            });
            slots.push(Slot {
                driver: Mlx90393::new(bus.device(mux), w.i2c.address),
                channel: WhiskerChannel::new(w, s, *off),
                initialized: false,
            });
        }
        Ok(Sampler {
            slots,
            timebase,
            chip,
            period: Duration::from_secs_f64(s.period_s()),
            t0: None,
            cycle: 0,
            stats: SamplerStats::default(),
            moving: Arc::new(AtomicBool::new(false)),
        })
    }
}

impl<I2C: I2c, T: Timebase> Sampler<I2C, T> {
    /// The flag the daemon sets while the vehicle moves (enables stuck detection).
    pub fn moving_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.moving)
    }

    /// Sample period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Timing statistics.
    pub fn stats(&self) -> &SamplerStats {
        &self.stats
    }

    /// The processing channels (health, filters), in configuration order.
    pub fn channels(&self) -> impl Iterator<Item = &WhiskerChannel> {
        self.slots.iter().map(|s| &s.channel)
    }

    /// The chip configuration.
    pub fn chip_config(&self) -> &mlx90393::Config {
        &self.chip
    }

    fn slot_offset(&self, cycle: u64) -> Duration {
        let ns = self.period.as_nanos().saturating_mul(u128::from(cycle));
        Duration::from_nanos(u64::try_from(ns).unwrap_or(u64::MAX))
    }

    /// Brings every chip up (EX, RT, configure) before the first cycle, so that the
    /// schedule starts clean; a chip that fails counts one failure and is retried by
    /// [`cycle`](Self::cycle) with the usual back-off.
    pub fn init_all(&mut self) {
        let chip = self.chip;
        for slot in &mut self.slots {
            let mut delay = TimebaseDelay(&mut self.timebase);
            match slot.driver.init(chip, &mut delay) {
                Ok(()) => slot.initialized = true,
                Err(e) => {
                    tracing::warn!(sensor = slot.channel.id(), error = %e, "whisker chip init failed");
                    slot.channel.failed(self.cycle, Fault::from_driver(&e));
                }
            }
        }
    }

    /// Runs one cycle: waits for its scheduled start, samples every due sensor and
    /// returns the event.
    pub fn cycle(&mut self) -> WhiskerEvent {
        let now = self.timebase.now();
        let t0 = *self.t0.get_or_insert(now);
        let period_ns = self.period.as_nanos().max(1);
        let mut scheduled = t0 + self.slot_offset(self.cycle);
        if now > scheduled + self.period {
            // Late by more than a period: skip to the next slot, counting the missed ones.
            let behind = (now - scheduled).as_nanos().div_ceil(period_ns) as u64;
            self.stats.overruns += behind;
            self.cycle += behind;
            scheduled = t0 + self.slot_offset(self.cycle);
        }
        self.timebase.sleep_until(scheduled);
        let start = self.timebase.now();
        let jitter_us = start.as_micros() as i64 - scheduled.as_micros() as i64;
        self.stats.cycles += 1;
        self.stats.sum_jitter_us += jitter_us.unsigned_abs();
        self.stats.max_jitter_us = self.stats.max_jitter_us.max(jitter_us.unsigned_abs());

        let cycle = self.cycle;
        let moving = self.moving.load(Ordering::Relaxed);
        let chip = self.chip;
        let mut out: Vec<Option<SensorSample>> = vec![None; self.slots.len()];
        let mut started = vec![false; self.slots.len()];
        let mut first_start: Option<Duration> = None;
        let mut last_start = start;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let retry = slot.channel.health.is_retry(cycle);
            if !slot.channel.health.due(cycle) {
                out[i] = Some(slot.channel.skipped());
                continue;
            }
            if !slot.initialized || retry {
                let mut delay = TimebaseDelay(&mut self.timebase);
                match slot.driver.init(chip, &mut delay) {
                    Ok(()) => slot.initialized = true,
                    Err(e) => {
                        tracing::debug!(sensor = slot.channel.id(), error = %e, "init failed");
                        out[i] = Some(slot.channel.failed(cycle, Fault::from_driver(&e)));
                        continue;
                    }
                }
            }
            let t = self.timebase.now();
            match slot.driver.start_single(AXES) {
                Ok(()) => {
                    started[i] = true;
                    first_start.get_or_insert(t);
                    last_start = t;
                }
                Err(e) => {
                    tracing::debug!(sensor = slot.channel.id(), error = %e, "SM failed");
                    out[i] = Some(slot.channel.failed(cycle, Fault::from_driver(&e)));
                }
            }
        }
        let conv = Duration::from_micros(u64::from(chip.conversion_time_us(AXES)));
        let first = first_start.unwrap_or(start);
        let t_mid = first + (last_start - first) / 2 + conv / 2;
        if started.iter().any(|s| *s) {
            self.timebase.sleep_until(last_start + conv);
        }
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if !started[i] {
                continue;
            }
            out[i] = Some(match slot.driver.read_measurement(AXES) {
                Ok(m) => slot.channel.process(cycle, &m, moving),
                Err(e) => {
                    tracing::debug!(sensor = slot.channel.id(), error = %e, "RM failed");
                    slot.channel.failed(cycle, Fault::from_driver(&e))
                }
            });
        }
        self.cycle += 1;
        WhiskerEvent {
            cycle,
            t_mid,
            jitter_us,
            sensors: out
                .into_iter()
                .zip(&self.slots)
                .map(|(s, slot)| s.unwrap_or_else(|| slot.channel.skipped()))
                .collect(),
            stats: self.stats.clone(),
        }
    }

    /// Runs cycles until `stop` is set or the receiver is gone; full channel → the
    /// event is dropped and counted.
    pub fn run(mut self, tx: SyncSender<WhiskerEvent>, stop: Arc<AtomicBool>) -> SamplerStats {
        self.init_all();
        while !stop.load(Ordering::Relaxed) {
            let ev = self.cycle();
            match tx.try_send(ev) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    self.stats.dropped_events += 1;
                    tracing::warn!(
                        dropped = self.stats.dropped_events,
                        "whisker event dropped: consumer too slow"
                    );
                }
                Err(TrySendError::Disconnected(_)) => break,
            }
        }
        self.stats
    }
}

/// A running sampler thread.
pub struct SamplerHandle {
    /// Events, one per cycle.
    pub events: Receiver<WhiskerEvent>,
    /// Set while the vehicle moves (stuck detection).
    pub moving: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<SamplerStats>>,
}

impl SamplerHandle {
    /// Stops the thread and returns its final statistics.
    pub fn stop(mut self) -> Option<SamplerStats> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl Drop for SamplerHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl<I2C: I2c + Send + 'static, T: Timebase + 'static> Sampler<I2C, T> {
    /// Starts the sampler on its own thread with a channel of `capacity` events.
    pub fn spawn(self, capacity: usize) -> std::io::Result<SamplerHandle> {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let moving = self.moving_flag();
        let s = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("whisker-sampler".into())
            .spawn(move || self.run(tx, s))?;
        Ok(SamplerHandle {
            events: rx,
            moving,
            stop,
            thread: Some(thread),
        })
    }
}
