//! Fast-mode recording: the `.tlog` the daemon would have written during a flight, made
//! as fast as the CPU allows.
//!
//! The autopilot side is the mock autopilot's own state machine
//! ([`AutopilotCore`], driven on the simulation clock, exactly as [`crate::autopilot::MockAutopilot`]
//! drives it on sockets): the same profile (PX4 or ArduPilot), the same message builders,
//! the same stream scheduling. The daemon's side is what `whiskerd::link` does on a live
//! link: after the autopilot's first HEARTBEAT it requests its stream set
//! ([`whiskerd::link::streams::stream_set`], MAV_CMD_SET_MESSAGE_INTERVAL in a
//! COMMAND_LONG per stream, component [`DAEMON_COMPONENT`]), which the autopilot
//! acknowledges; and it records its whisker readings as WHISKER_RAW.
//!
//! What a PX4 recording holds with the default options (the daemon's default requests:
//! odometry 50 Hz, IMU 200 Hz, motors 50 Hz):
//!
//! | message | rate | component | source |
//! | --- | --- | --- | --- |
//! | HEARTBEAT (HEXAROTOR, PX4) | 1 Hz | autopilot (1) | armed / in-air state |
//! | ODOMETRY, ATTITUDE_QUATERNION, LOCAL_POSITION_NED | 50 Hz (requested) | autopilot | odometry samples (PX4 sends only new ones) |
//! | HIGHRES_IMU | 200 Hz (requested) | autopilot | IMU samples |
//! | SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS | 50 Hz (requested) | autopilot | motor outputs |
//! | TIMESYNC (the autopilot's own requests) | 10 Hz | autopilot | boot clock |
//! | COMMAND_LONG / COMMAND_ACK | once per stream | daemon (191) / autopilot | the stream requests |
//! | WHISKER_SIM_TRUTH | scenario `sensors.truth_rate_hz` (50 Hz) | autopilot | truth |
//! | WHISKER_RAW | scenario `sensors.whisker_rate_hz` (50 Hz) per sensor | daemon (191) | field at each chip |
//!
//! Before the requests take effect (the first step) PX4 streams its onboard defaults.
//!
//! WHISKER_RAW carries the field the simulator puts at each chip (noise, misalignment and
//! spikes included) in the chip frame [µT], stamped on the daemon's clock (the record
//! timeline, as the live daemon stamps its sampler's readings: `time_usec` = record time), status
//! OK (a spike is not something the chip can know; the daemon's outlier filter must find
//! it) and temperature NaN (not measured). Fast mode does not go through the emulated
//! I2C bus, so the readings are not quantised to the chip's LSB.
//!
//! Times: the record time of every message is [`RecordingOptions::epoch_us`] plus the
//! simulation time of the step it was produced in; a seed therefore gives a
//! byte-identical recording.

use std::collections::BTreeMap;

use mavlink::{MavHeader, Message};
use whiskerd::dialect::{MavMessage, WhiskerStatus, WHISKER_RAW_DATA};
use whiskerd::link::outputs::set_message_interval;
use whiskerd::link::streams::{stream_set, Autopilot, IntervalCommand, StreamRates};
use whiskerd::record::{RecordError, RecordingSummary, TlogWriter};

use crate::autopilot::messages::OdometrySigmas;
use crate::autopilot::{ids, AutopilotCore, AutopilotOptions, Profile, ProfileKind};
use crate::scenario::Scenario;
use crate::sim::{Sim, StepOutput};

/// Component id the daemon sends and records under (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const DAEMON_COMPONENT: u8 = 191;
/// Default record epoch: 2026-01-01T00:00:00Z [µs since the UNIX epoch].
pub const DEFAULT_EPOCH_US: u64 = 1_767_225_600_000_000;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingOptions {
    /// Which autopilot to imitate.
    pub profile: ProfileKind,
    /// The mock autopilot's settings (system id, truth rate, odometry covariances).
    pub autopilot: AutopilotOptions,
    /// The stream rates the daemon requests.
    pub requests: StreamRates,
    /// Record time of the simulation's t = 0 [µs since the UNIX epoch].
    pub epoch_us: u64,
}

impl RecordingOptions {
    /// PX4, the daemon's default requests, truth at the scenario's truth rate and ODOMETRY
    /// covariances from the scenario's odometry noise (as `hil live --truth` does).
    pub fn for_scenario(scenario: &Scenario) -> Self {
        let o = &scenario.sensors.odometry;
        let autopilot = AutopilotOptions {
            truth_rate_hz: Some(scenario.sensors.truth_rate()),
            odometry_sigmas: OdometrySigmas {
                position: o.position_noise,
                attitude: o.attitude_noise,
                velocity: o.velocity_noise,
            },
            ..AutopilotOptions::default()
        };
        RecordingOptions {
            profile: ProfileKind::Px4,
            autopilot,
            requests: StreamRates::default(),
            epoch_us: DEFAULT_EPOCH_US,
        }
    }
}

/// Records a flight step by step: call [`FastRecorder::record_step`] after every
/// [`Sim::step`].
#[derive(Debug)]
pub struct FastRecorder {
    core: AutopilotCore,
    writer: TlogWriter,
    opts: RecordingOptions,
    /// Next sequence number per component.
    seq: [u8; 256],
    requested: bool,
    out: Vec<(u8, MavMessage)>,
    counts: BTreeMap<u32, u64>,
}

fn sim_us(t: f64) -> u64 {
    (t.max(0.0) * 1e6).round() as u64
}

impl FastRecorder {
    /// Records into `writer` with `opts`.
    pub fn new(writer: TlogWriter, opts: RecordingOptions) -> Self {
        let profile = Profile::of(opts.profile);
        FastRecorder {
            core: AutopilotCore::new(profile, opts.autopilot.clone()),
            writer,
            opts,
            seq: [0; 256],
            requested: false,
            out: Vec::new(),
            counts: BTreeMap::new(),
        }
    }

    /// The mock autopilot (its counters, stream table, clock).
    pub fn autopilot(&self) -> &AutopilotCore {
        &self.core
    }

    /// Messages written so far, by message id.
    pub fn counts(&self) -> &BTreeMap<u32, u64> {
        &self.counts
    }

    fn write(&mut self, t: f64, component_id: u8, msg: &MavMessage) -> Result<(), RecordError> {
        let header = MavHeader {
            system_id: u32::from(self.opts.autopilot.system_id),
            component_id,
            sequence: self.seq[component_id as usize],
        };
        self.seq[component_id as usize] = header.sequence.wrapping_add(1);
        self.writer
            .write_message(self.opts.epoch_us + sim_us(t), header, msg)?;
        *self.counts.entry(msg.message_id()).or_default() += 1;
        Ok(())
    }

    fn write_out(&mut self, t: f64) -> Result<(), RecordError> {
        let out = std::mem::take(&mut self.out);
        for (c, m) in &out {
            self.write(t, *c, m)?;
        }
        self.out = out;
        self.out.clear();
        Ok(())
    }

    /// Records what the autopilot and the daemon's whisker sampler produce after one
    /// step (`step` is what `sim.step()` just returned).
    pub fn record_step(&mut self, sim: &Sim, step: &StepOutput) -> Result<(), RecordError> {
        let t = step.truth.t;
        self.core.observe(step);
        self.out.clear();
        self.core.poll(t, &mut self.out);
        let heartbeat_seen = self
            .out
            .iter()
            .any(|(_, m)| m.message_id() == ids::HEARTBEAT);
        self.write_out(t)?;
        if heartbeat_seen && !self.requested {
            self.requested = true;
            self.request_streams(t)?;
        }
        if step.whiskers_due {
            // The daemon's own readings are stamped on its clock, which is the recording's
            // timeline (see `whiskerd::daemon::run`): record time = sample time.
            let time_usec = self.opts.epoch_us + sim_us(t);
            for r in sim.whisker_readings() {
                let m = MavMessage::WHISKER_RAW(WHISKER_RAW_DATA {
                    time_usec,
                    sensor_id: r.id,
                    status: WhiskerStatus::WHISKER_STATUS_OK,
                    bx: r.b_chip_ut.x as f32,
                    by: r.b_chip_ut.y as f32,
                    bz: r.b_chip_ut.z as f32,
                    temperature: f32::NAN,
                });
                self.write(t, DAEMON_COMPONENT, &m)?;
            }
        }
        Ok(())
    }

    /// The daemon's stream requests (after the autopilot's first HEARTBEAT), each
    /// followed by the autopilot's COMMAND_ACK.
    fn request_streams(&mut self, t: f64) -> Result<(), RecordError> {
        let kind = match self.opts.profile {
            ProfileKind::Px4 => Autopilot::Px4,
            ProfileKind::ArduPilot => Autopilot::ArduPilot,
        };
        let sys = self.opts.autopilot.system_id;
        let comp = self.opts.autopilot.component_id;
        for req in stream_set(kind, &self.opts.requests) {
            let cmd = set_message_interval(
                sys,
                comp,
                &IntervalCommand {
                    msg_id: req.msg_id,
                    interval_us: req.interval_us(),
                    confirmation: 0,
                },
            );
            let header = MavHeader {
                system_id: u32::from(sys),
                component_id: DAEMON_COMPONENT,
                sequence: self.seq[DAEMON_COMPONENT as usize],
            };
            self.write(t, DAEMON_COMPONENT, &cmd)?;
            self.out.clear();
            self.core.handle(t, &header, &cmd, &mut self.out);
            self.write_out(t)?;
        }
        Ok(())
    }

    /// Flushes and closes the recording.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.writer.close()
    }
}

/// Records `sim` with [`record_flight`] into a temporary `.tlog` (deleted afterwards) and
/// reads it back: the records exactly as `whiskerd replay`, `sysid` and `train` read a file.
/// For tests and tools that need a recording in memory.
pub fn record_to_records(
    sim: &mut Sim,
    opts: RecordingOptions,
    t_end: Option<f64>,
) -> Result<Vec<whiskerd::record::Record>, RecordError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let path = std::env::temp_dir().join(format!(
        "hil-recording-{}-{}.tlog",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let writer = TlogWriter::create(
        &path,
        whiskerd::record::WriterOptions {
            overwrite: true,
            ..whiskerd::record::WriterOptions::default()
        },
    )?;
    let recorded = record_flight(sim, writer, opts, t_end).and_then(|_| {
        let mut reader = whiskerd::record::TlogReader::open(&path)?;
        let mut out = Vec::new();
        while let Some(rec) = reader.next_record()? {
            out.push(rec);
        }
        Ok(out)
    });
    let _ = std::fs::remove_file(&path);
    recorded
}

/// Why [`record_scenario`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioRecordingError {
    /// The scenario file or the vehicle it names.
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The simulated world.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// Writing or reading the recording.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// The scenario file `path` (with `seed` instead of its own, if given) flown in fast mode
/// for `t_end` seconds (all of it: `None`) and read back ([`record_to_records`]): the
/// loaded scenario, whose `vehicle` is the config the recording was made for, and the
/// records.
pub fn record_scenario(
    path: impl AsRef<std::path::Path>,
    seed: Option<u64>,
    t_end: Option<f64>,
) -> Result<
    (
        crate::scenario::LoadedScenario,
        Vec<whiskerd::record::Record>,
    ),
    ScenarioRecordingError,
> {
    let loaded = Scenario::load(path)?;
    let mut sim = Sim::new(&loaded.scenario, &loaded.truth, seed)?;
    let records = record_to_records(
        &mut sim,
        RecordingOptions::for_scenario(&loaded.scenario),
        t_end,
    )?;
    Ok((loaded, records))
}

/// Flies `sim` until it finishes (or until `t_end` [s]) and records the flight; returns
/// the recording's summary and the messages written by id.
pub fn record_flight(
    sim: &mut Sim,
    writer: TlogWriter,
    opts: RecordingOptions,
    t_end: Option<f64>,
) -> Result<(RecordingSummary, BTreeMap<u32, u64>), RecordError> {
    let mut rec = FastRecorder::new(writer, opts);
    let half_dt = 0.5 * sim.dt();
    while !sim.finished() && t_end.is_none_or(|te| sim.time() < te - half_dt) {
        let step = sim.step();
        rec.record_step(sim, &step)?;
    }
    let counts = rec.counts().clone();
    Ok((rec.finish()?, counts))
}
