//! The whisker bridge: a microcontroller that reads the whisker magnetometers over I2C
//! and forwards each reading as the project's WHISKER_RAW message (one per sensor per
//! cycle, 50 Hz by default), under its own component id [`BRIDGE_COMPONENT_ID`] of the
//! autopilot's system.
//!
//! It reads the world's emulated MLX90393 chips through the project's own driver
//! (`whiskerd::sensor::mlx90393`, burst mode, the driver's default configuration: RES 2,
//! GAIN_SEL 7, burst every 20 ms), so its readings are quantised exactly as a real chip's
//! (0.600 µT/LSB on x/y and 0.968 µT/LSB on z at GAIN_SEL 7, HALLCONF 0xC, RES 2), and
//! bus faults injected on the chips surface as WHISKER_RAW status bits:
//! NACK → READ_ERROR (fields NaN), ERROR bit → CHIP_ERROR (fields NaN), an unexpected
//! reset → RESET_SEEN (the chip is reconfigured and burst restarted on the next cycle),
//! a saturated axis → OK | SATURATED.
//!
//! `time_usec` is the bridge's own time since boot; the bridge booted with the world
//! (simulation time 0) and does not reboot with the autopilot.

use embedded_hal::delay::DelayNs;
use whiskerd::dialect::{MavMessage, WhiskerStatus, WHISKER_RAW_DATA};
use whiskerd::sensor::bus::{BusDevice, MuxChannel, SharedBus};
use whiskerd::sensor::mlx90393::{Axes, Config as ChipConfig, Error as ChipError, Mlx90393};

use super::world::{World, MUX_ADDRESS};
use crate::i2c::{EmulatedBus, SimClock};

/// Component id of the bridge (MAV_COMP_ID_PERIPHERAL).
pub const BRIDGE_COMPONENT_ID: u8 = 158;

/// Default bridge rate [Hz].
pub const BRIDGE_RATE_HZ: f64 = 50.0;

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The world's bus was already taken (e.g. by an in-process daemon).
    #[error("the world's emulated I2C bus is already taken")]
    BusTaken,
    /// A chip did not come up.
    #[error("whisker {id}: chip bring-up failed: {message}")]
    Init {
        /// Sensor id.
        id: u8,
        /// The driver's error.
        message: String,
    },
}

/// A delay that advances the chips' simulated clock (bring-up before the world runs).
struct ClockDelay(SimClock);
impl DelayNs for ClockDelay {
    fn delay_ns(&mut self, ns: u32) {
        self.0.advance_us(u64::from(ns).div_ceil(1000));
    }
}

/// Counters of the bridge.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BridgeCounters {
    /// Readings sent with OK.
    pub ok: u64,
    /// Bus errors (NACK …).
    pub read_errors: u64,
    /// Chip ERROR responses.
    pub chip_errors: u64,
    /// Unexpected resets seen.
    pub resets: u64,
}

type Dev = Mlx90393<BusDevice<EmulatedBus>>;

/// The bridge.
pub struct WhiskerBridge {
    devices: Vec<(u8, Dev)>,
    period: f64,
    next_due: f64,
    counters: BridgeCounters,
}

impl std::fmt::Debug for WhiskerBridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WhiskerBridge")
            .field("sensors", &self.devices.len())
            .field("period", &self.period)
            .finish()
    }
}

impl WhiskerBridge {
    /// Takes the world's bus, brings every chip up and starts burst mode. `vehicle`
    /// must be the config the world was built from.
    pub fn new(
        world: &mut World,
        vehicle: &crate::truth::TruthVehicle,
        rate_hz: f64,
    ) -> Result<Self, BridgeError> {
        let bus = world.take_bus().ok_or(BridgeError::BusTaken)?;
        let shared = SharedBus::new(bus);
        let mut delay = ClockDelay(world.clock());
        let cfg = ChipConfig::default();
        let mut devices = Vec::new();
        for w in &vehicle.whiskers {
            let mux = w.i2c.mux_channel.map(|channel| MuxChannel {
                address: MUX_ADDRESS,
                channel,
            });
            let mut dev = Mlx90393::new(shared.device(mux), w.i2c.address);
            let err = |e: ChipError<_>| BridgeError::Init {
                id: w.id,
                message: e.to_string(),
            };
            dev.init(cfg, &mut delay).map_err(err)?;
            dev.start_burst().map_err(err)?;
            devices.push((w.id, dev));
        }
        // First data after one conversion.
        delay.delay_us(cfg.burst_period_us());
        Ok(WhiskerBridge {
            devices,
            period: 1.0 / rate_hz,
            next_due: 0.0,
            counters: BridgeCounters::default(),
        })
    }

    /// Counters.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// If a cycle is due at simulation time `t`, reads every sensor and appends one
    /// WHISKER_RAW per sensor.
    pub fn poll(&mut self, t: f64, out: &mut Vec<MavMessage>) {
        if t + 1e-9 < self.next_due {
            return;
        }
        self.next_due += self.period;
        if self.next_due <= t {
            self.next_due = t + self.period;
        }
        let time_usec = (t.max(0.0) * 1e6).round() as u64;
        for (id, dev) in &mut self.devices {
            let mut status = WhiskerStatus::empty();
            if dev.needs_reconfigure() {
                // The driver reconfigures on start after a reset.
                if let Err(e) = dev.start_burst() {
                    tracing::debug!(sensor = *id, "burst restart failed: {e}");
                }
                status |= WhiskerStatus::WHISKER_STATUS_RESET_SEEN;
            }
            let (b, temp) = match dev.read_measurement(Axes::XYZT) {
                Ok(m) => match m.field_ut() {
                    Some(b) => {
                        status |= WhiskerStatus::WHISKER_STATUS_OK;
                        if m.saturated() {
                            status |= WhiskerStatus::WHISKER_STATUS_SATURATED;
                        }
                        self.counters.ok += 1;
                        (
                            b.map(|x| x as f32),
                            m.temperature_c().map_or(f32::NAN, |x| x as f32),
                        )
                    }
                    None => {
                        status |= WhiskerStatus::WHISKER_STATUS_CHIP_ERROR;
                        self.counters.chip_errors += 1;
                        ([f32::NAN; 3], f32::NAN)
                    }
                },
                Err(e) => {
                    match e {
                        ChipError::I2c(_) => {
                            status |= WhiskerStatus::WHISKER_STATUS_READ_ERROR;
                            self.counters.read_errors += 1;
                        }
                        ChipError::UnexpectedReset(_) => {
                            status |= WhiskerStatus::WHISKER_STATUS_RESET_SEEN;
                            self.counters.resets += 1;
                        }
                        _ => {
                            status |= WhiskerStatus::WHISKER_STATUS_CHIP_ERROR;
                            self.counters.chip_errors += 1;
                        }
                    }
                    tracing::debug!(sensor = *id, "whisker read failed: {e}");
                    ([f32::NAN; 3], f32::NAN)
                }
            };
            out.push(MavMessage::WHISKER_RAW(WHISKER_RAW_DATA {
                time_usec,
                sensor_id: *id,
                status,
                bx: b[0],
                by: b[1],
                bz: b[2],
                temperature: temp,
            }));
        }
    }
}
