//! Whiskers on a real autopilot: a router between an autopilot SITL and the daemon that
//! adds the `hil` whisker physics ([`crate::whisker::WhiskerArray`]) on the simulator's
//! own truth, published as WHISKER_RAW from the whisker bridge's component (158) of the
//! autopilot's system, so the daemon's `whisker_source = "mavlink"` path runs the full
//! estimator against the autopilot.
//!
//! ```text
//!  SITL serial port ◄──── every frame both ways ────► daemon (its autopilot link)
//!        │ SIM_STATE (truth attitude, velocity, rates, specific force)
//!        │ SERVO_OUTPUT_RAW (motor outputs → the rotors' thrust shares)
//!        │ SIM_WIND_SPD / SIM_WIND_DIR (PARAM_REQUEST_READ, re-read every 5 s)
//!        └──► whisker physics (hil) ──► WHISKER_RAW ──► daemon
//! ```
//!
//! The physics' parameters are the `hil` side's: a truth vehicle file
//! ([`crate::truth::TruthVehicle`], by default `hil/vehicles/ardupilot_sitl_hexa.toml`,
//! SITL's hexa) gives the airframe, the whisker mounting, their real c_i and the rod,
//! magnet, noise and propeller-wash truth; the daemon's configuration is never read. The wind at the fins is SITL's uniform wind (`SIM_WIND_T 1`; the vertical part
//! is zero). The rotors' thrusts for the propeller wash: the truth vehicle's mass times
//! the specific force along −z_B (SIM_STATE), shared by the rotors by their outputs
//! through `MOT_THST_EXPO`'s curve (read once at start).
//!
//! `shield_on_ground`: while the autopilot is disarmed the fins see no wind (the rods are
//! shielded, as an integrator does outdoors while the daemon zeroes the whiskers at boot).
//!
//! Readings are quantised to the MLX90393's steps at the bridge's settings (GAIN_SEL 7,
//! RES 2: 0.600 µT on x/y, 0.968 µT on z); `time_usec` is the router's own time since it
//! started.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::truth::TruthVehicle;
use mavlink::MavHeader;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use whiskerd::dialect::{self as d, MavMessage, WhiskerStatus};

use super::SitlError;
use crate::autopilot::transport::{Incoming, Transport};
use crate::autopilot::{Endpoint, BRIDGE_COMPONENT_ID};
use crate::whisker::{WhiskerArray, WhiskerInputs};

/// SIM_STATE message id.
const SIM_STATE_ID: u32 = 108;
/// Standard gravity [m/s²].
const G0: f64 = 9.80665;
/// MLX90393 steps at GAIN_SEL 7, RES 2 [µT].
const LSB_XY_UT: f64 = 0.600;
const LSB_Z_UT: f64 = 0.968;

/// How to run the router.
#[derive(Debug, Clone)]
pub struct RouterOptions {
    /// The autopilot (e.g. `tcpout:127.0.0.1:5763`, a SITL's SERIAL2).
    pub autopilot: String,
    /// The daemon's side (e.g. `udpout:127.0.0.1:14540` towards a daemon on `udpin:`).
    pub daemon: String,
    /// Whisker publication rate = the SIM_STATE rate asked for [Hz].
    pub rate_hz: f64,
    /// No wind at the fins while disarmed.
    pub shield_on_ground: bool,
    /// Seed of the whisker noise and mounting offsets.
    pub seed: u64,
}

/// The command line of `hil sitl-whiskers` ([`RouterArgs::options`] makes the router's).
#[derive(Debug, Clone, clap::Args)]
pub struct RouterArgs {
    /// The autopilot SITL's MAVLink port (e.g. `tcpout:127.0.0.1:5763`, ArduPilot's SERIAL2).
    #[arg(long, value_name = "ENDPOINT", value_parser = endpoint)]
    pub autopilot: String,
    /// The daemon's side (e.g. `udpout:127.0.0.1:14540` towards a daemon on `udpin:`).
    #[arg(long, value_name = "ENDPOINT", value_parser = endpoint)]
    pub daemon: String,
    /// Truth vehicle whose whiskers are simulated: the SITL's airframe with the whiskers
    /// mounted on it [default: hil/vehicles/ardupilot_sitl_hexa.toml].
    #[arg(long, value_name = "FILE")]
    pub truth_vehicle: Option<std::path::PathBuf>,
    /// Whisker publication rate, the SIM_STATE rate asked for [Hz], at most 400.
    #[arg(long, value_name = "HZ", value_parser = rate, allow_negative_numbers = true, default_value_t = 50.0)]
    pub rate: f64,
    /// Expose the whiskers to the wind while disarmed too [default: shielded on the ground].
    #[arg(long)]
    pub no_shield: bool,
    /// Seed of the whisker noise and mounting offsets.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
}

fn endpoint(s: &str) -> Result<String, String> {
    s.parse::<Endpoint>().map_err(|e| e.to_string())?;
    Ok(s.to_string())
}

fn rate(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|r| r.is_finite() && *r > 0.0 && *r <= 400.0)
        .ok_or_else(|| format!("`{s}` is not a rate in (0, 400] Hz"))
}

impl RouterArgs {
    /// The router's options and the truth vehicle file.
    pub fn options(&self) -> (RouterOptions, std::path::PathBuf) {
        let o = RouterOptions {
            autopilot: self.autopilot.clone(),
            daemon: self.daemon.clone(),
            rate_hz: self.rate,
            shield_on_ground: !self.no_shield,
            seed: self.seed,
        };
        let vehicle = self.truth_vehicle.clone().unwrap_or_else(|| {
            crate::demo::workspace_path("hil/vehicles/ardupilot_sitl_hexa.toml")
        });
        (o, vehicle)
    }
}

/// `hil sitl-whiskers` alone, for [`RouterOptions::parse`].
#[derive(clap::Parser)]
#[command(name = "hil sitl-whiskers")]
struct RouterCommand {
    #[command(flatten)]
    args: RouterArgs,
}

impl RouterOptions {
    /// Parses `hil sitl-whiskers` arguments ([`RouterArgs`]): the options and the truth
    /// vehicle file.
    pub fn parse(args: &[String]) -> Result<(Self, std::path::PathBuf), String> {
        use clap::Parser;
        RouterCommand::try_parse_from(
            std::iter::once("sitl-whiskers").chain(args.iter().map(String::as_str)),
        )
        .map(|c| c.args.options())
        .map_err(|e| e.to_string())
    }
}

/// What the router did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RouterStats {
    /// Frames forwarded autopilot → daemon.
    pub to_daemon: u64,
    /// Frames forwarded daemon → autopilot.
    pub to_autopilot: u64,
    /// Whisker cycles published (one WHISKER_RAW per sensor each).
    pub cycles: u64,
    /// SIM_STATE messages that could not be used (non-finite, physics error).
    pub rejected: u64,
    /// The wind last read from the autopilot's SIM_WIND_* parameters (NED) [m/s].
    pub wind_w: Vector3<f64>,
}

/// The truth one whisker step needs, from the autopilot's messages.
#[derive(Debug, Clone, Copy)]
struct SimTruth {
    q_wb: UnitQuaternion<f64>,
    v_w: Vector3<f64>,
    omega_b: Vector3<f64>,
    f_b: Vector3<f64>,
}

fn sim_truth(s: &d::SIM_STATE_DATA) -> Option<SimTruth> {
    let q = Quaternion::new(
        f64::from(s.q1),
        f64::from(s.q2),
        f64::from(s.q3),
        f64::from(s.q4),
    );
    let v = |a: f32, b: f32, c: f32| Vector3::new(f64::from(a), f64::from(b), f64::from(c));
    let t = SimTruth {
        q_wb: UnitQuaternion::try_new(q, 1e-6)?,
        v_w: v(s.vn, s.ve, s.vd),
        omega_b: v(s.xgyro, s.ygyro, s.zgyro),
        f_b: v(s.xacc, s.yacc, s.zacc),
    };
    let finite = |x: &Vector3<f64>| x.iter().all(|c| c.is_finite());
    (finite(&t.v_w) && finite(&t.omega_b) && finite(&t.f_b)).then_some(t)
}

/// Wind velocity (NED, where the air goes) of ArduPilot's SIM_WIND_SPD and SIM_WIND_DIR
/// (the direction it blows from, degrees).
pub fn ardupilot_wind_w(speed: f64, from_deg: f64) -> Vector3<f64> {
    let a = from_deg.to_radians();
    Vector3::new(-speed * a.cos(), -speed * a.sin(), 0.0)
}

/// The rotors' shares of the total thrust from their PWM outputs through ArduPilot's
/// thrust curve `(1 − e) x + e x²` (x the output 0…1 over 1000…2000 µs); equal shares when
/// no rotor turns.
fn thrust_shares(cfg: &TruthVehicle, servo: &[u16; 16], expo: f64, out: &mut [f64]) {
    let mut sum = 0.0;
    for (r, o) in cfg.rotors.iter().zip(out.iter_mut()) {
        let pwm = usize::from(r.output_channel)
            .checked_sub(1)
            .and_then(|i| servo.get(i))
            .copied()
            .unwrap_or(0);
        let (lo, hi) = (f64::from(r.pwm_min), f64::from(r.pwm_max));
        let x = ((f64::from(pwm) - lo) / (hi - lo)).clamp(0.0, 1.0);
        *o = (1.0 - expo) * x + expo * x * x;
        sum += *o;
    }
    let n = out.len().max(1) as f64;
    for o in out.iter_mut() {
        *o = if sum > 1e-9 { *o / sum } else { 1.0 / n };
    }
}

fn servo_array(m: &d::SERVO_OUTPUT_RAW_DATA) -> [u16; 16] {
    [
        m.servo1_raw,
        m.servo2_raw,
        m.servo3_raw,
        m.servo4_raw,
        m.servo5_raw,
        m.servo6_raw,
        m.servo7_raw,
        m.servo8_raw,
        m.servo9_raw,
        m.servo10_raw,
        m.servo11_raw,
        m.servo12_raw,
        m.servo13_raw,
        m.servo14_raw,
        m.servo15_raw,
        m.servo16_raw,
    ]
}

fn quantise(x: f64, lsb: f64) -> f32 {
    ((x / lsb).round() * lsb) as f32
}

struct Router {
    up: Transport,
    down: Transport,
    up_rx: Receiver<Incoming>,
    down_rx: Receiver<Incoming>,
    header: MavHeader,
    target: (u8, u8),
    started: Instant,
    stats: RouterStats,
}

impl Router {
    fn send_up(&mut self, msg: &MavMessage) {
        self.up.send(self.header, msg);
        self.header.sequence = self.header.sequence.wrapping_add(1);
    }

    fn request_param(&mut self, name: &str) {
        self.send_up(&MavMessage::PARAM_REQUEST_READ(
            d::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.target.0,
                target_component: self.target.1,
                param_id: name.into(),
            },
        ));
    }

    fn request_interval(&mut self, id: u32, hz: f64) {
        self.send_up(&MavMessage::COMMAND_LONG(d::COMMAND_LONG_DATA {
            param1: id as f32,
            param2: (1e6 / hz) as f32,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            target_system: self.target.0,
            target_component: self.target.1,
            confirmation: 0,
        }));
    }

    /// Whether a frame from the autopilot is an answer to the router itself (not
    /// forwarded: the daemon's stream requester must only see its own ACKs).
    fn is_for_router(&self, msg: &MavMessage) -> bool {
        matches!(msg, MavMessage::COMMAND_ACK(a) if a.target_component == BRIDGE_COMPONENT_ID)
    }
}

/// Runs the router until `stop` is set: connects to the autopilot, waits for its
/// HEARTBEAT, asks for SIM_STATE and SERVO_OUTPUT_RAW on its own link, reads the wind
/// and thrust-curve parameters, then forwards and publishes.
///
/// `vehicle` is the truth vehicle whose whiskers are simulated (geometry, rotors, mass,
/// `[whisker_physics]`); it should describe the SITL's airframe.
pub fn run(
    opts: &RouterOptions,
    vehicle: &TruthVehicle,
    stop: Arc<AtomicBool>,
) -> Result<RouterStats, SitlError> {
    let parse = |s: &str| -> Result<Endpoint, SitlError> {
        s.parse()
            .map_err(|e: crate::autopilot::transport::EndpointError| {
                SitlError::Refused(e.to_string())
            })
    };
    let (up_tx, up_rx) = channel();
    let (down_tx, down_rx) = channel();
    let io = |what: &str| {
        let what = what.to_string();
        move |source| SitlError::Io { what, source }
    };
    let up = Transport::open(&parse(&opts.autopilot)?, up_tx).map_err(io(&opts.autopilot))?;
    let down = Transport::open(&parse(&opts.daemon)?, down_tx).map_err(io(&opts.daemon))?;
    let mut array = WhiskerArray::new(vehicle, &vehicle.whisker_physics, opts.seed)
        .map_err(|e| SitlError::Refused(e.to_string()))?;
    let mut r = Router {
        up,
        down,
        up_rx,
        down_rx,
        header: MavHeader {
            system_id: 1,
            component_id: BRIDGE_COMPONENT_ID,
            sequence: 0,
        },
        target: (1, 1),
        started: Instant::now(),
        stats: RouterStats::default(),
    };
    // The autopilot's identity; everything heard meanwhile is forwarded.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(r.stats);
        }
        if Instant::now() > deadline {
            return Err(SitlError::Timeout(30.0, "the autopilot's HEARTBEAT".into()));
        }
        let Ok(inc) = r.up_rx.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        r.down.send(inc.header, &inc.message);
        if let MavMessage::HEARTBEAT(h) = &inc.message {
            if h.autopilot != d::MavAutopilot::MAV_AUTOPILOT_INVALID
                && h.mavtype != d::MavType::MAV_TYPE_GCS
                && h.mavtype != d::MavType::MAV_TYPE_ONBOARD_CONTROLLER
            {
                r.target = (inc.header.system_id as u8, inc.header.component_id);
                r.header.system_id = inc.header.system_id;
                break;
            }
        }
    }
    r.request_interval(SIM_STATE_ID, opts.rate_hz);
    r.request_interval(36, opts.rate_hz); // SERVO_OUTPUT_RAW
    let mut wind_spd: Option<f64> = None;
    let mut wind_dir: Option<f64> = None;
    let mut expo: Option<f64> = None;
    let mut last_param_read: Option<Instant> = None;
    let mut servo = [0u16; 16];
    let mut armed = false;
    let mut last_step: Option<Instant> = None;
    let mut settled = false;
    let n_rot = vehicle.rotors.len();
    let mut shares = vec![1.0 / n_rot.max(1) as f64; n_rot];
    let mut thrust = vec![0.0; n_rot];
    let mut wind_at = vec![Vector3::zeros(); vehicle.whiskers.len()];
    let mut omega_prev: Option<Vector3<f64>> = None;
    let mut out: Vec<MavMessage> = Vec::with_capacity(vehicle.whiskers.len());
    while !stop.load(Ordering::Relaxed) {
        if last_param_read.is_none_or(|t| t.elapsed() > Duration::from_secs(5)) {
            r.request_param("SIM_WIND_SPD");
            r.request_param("SIM_WIND_DIR");
            if expo.is_none() {
                r.request_param("MOT_THST_EXPO");
            }
            last_param_read = Some(Instant::now());
        }
        while let Ok(inc) = r.down_rx.try_recv() {
            r.up.send(inc.header, &inc.message);
            r.stats.to_autopilot += 1;
        }
        let inc = match r.up_rx.recv_timeout(Duration::from_millis(5)) {
            Ok(inc) => inc,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let from_autopilot =
            inc.header.system_id == u32::from(r.target.0) && inc.header.component_id == r.target.1;
        if !r.is_for_router(&inc.message) {
            r.down.send(inc.header, &inc.message);
            r.stats.to_daemon += 1;
        }
        if !from_autopilot {
            continue;
        }
        match &inc.message {
            MavMessage::HEARTBEAT(h) => {
                armed = h
                    .base_mode
                    .contains(d::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            }
            MavMessage::PARAM_VALUE(p) => {
                let v = f64::from(p.param_value);
                match p.param_id.to_str().unwrap_or("") {
                    "SIM_WIND_SPD" => wind_spd = Some(v),
                    "SIM_WIND_DIR" => wind_dir = Some(v),
                    "MOT_THST_EXPO" => expo = Some(v.clamp(0.0, 1.0)),
                    _ => {}
                }
            }
            MavMessage::SERVO_OUTPUT_RAW(m) if m.port == 0 => servo = servo_array(m),
            MavMessage::SIM_STATE(s) => {
                let (Some(spd), Some(dir), Some(e)) = (wind_spd, wind_dir, expo) else {
                    continue; // the truth is not complete yet
                };
                let Some(t) = sim_truth(s) else {
                    r.stats.rejected += 1;
                    continue;
                };
                let wind_w = ardupilot_wind_w(spd, dir);
                r.stats.wind_w = wind_w;
                let shielded = opts.shield_on_ground && !armed;
                for w in wind_at.iter_mut() {
                    *w = if shielded { Vector3::zeros() } else { wind_w };
                }
                let now = inc.at;
                let dt = last_step.map_or(1.0 / opts.rate_hz, |p| {
                    now.saturating_duration_since(p)
                        .as_secs_f64()
                        .clamp(1e-3, 0.2)
                });
                last_step = Some(now);
                let omega_dot_b = omega_prev.map_or(Vector3::zeros(), |p| (t.omega_b - p) / dt);
                omega_prev = Some(t.omega_b);
                let gravity_w = Vector3::new(0.0, 0.0, G0);
                // Kinematic acceleration: specific force in NED plus gravity.
                let a_w = t.q_wb * t.f_b + gravity_w;
                thrust_shares(vehicle, &servo, e, &mut shares);
                let total = (vehicle.vehicle.mass * -t.f_b.z).max(0.0);
                for (th, sh) in thrust.iter_mut().zip(&shares) {
                    *th = if armed { total * sh } else { 0.0 };
                }
                let inputs = WhiskerInputs {
                    q_wb: t.q_wb,
                    v_w: t.v_w,
                    omega_b: t.omega_b,
                    omega_dot_b,
                    a_w,
                    gravity_w,
                    rotor_thrust: &thrust,
                    wind_at_sensor_w: &wind_at,
                };
                let readings = if settled {
                    array.step(dt, &inputs)
                } else {
                    settled = true;
                    array.settle(&inputs)
                };
                let readings = match readings {
                    Ok(x) => x,
                    Err(e) => {
                        r.stats.rejected += 1;
                        tracing::debug!("whisker physics: {e}");
                        continue;
                    }
                };
                let time_usec = now.saturating_duration_since(r.started).as_micros() as u64;
                out.clear();
                for w in readings {
                    out.push(MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
                        time_usec,
                        sensor_id: w.id,
                        status: WhiskerStatus::WHISKER_STATUS_OK,
                        bx: quantise(w.b_chip_ut.x, LSB_XY_UT),
                        by: quantise(w.b_chip_ut.y, LSB_XY_UT),
                        bz: quantise(w.b_chip_ut.z, LSB_Z_UT),
                        temperature: 25.0,
                    }));
                }
                for m in &out {
                    let h = r.header;
                    r.down.send(h, m);
                    r.header.sequence = r.header.sequence.wrapping_add(1);
                }
                r.stats.cycles += 1;
            }
            _ => {}
        }
    }
    Ok(r.stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_parsing_table() {
        let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let (o, sc) = RouterOptions::parse(&v(&[
            "--autopilot",
            "tcpout:127.0.0.1:5763",
            "--daemon",
            "udpout:127.0.0.1:14540",
        ]))
        .unwrap();
        assert_eq!(o.autopilot, "tcpout:127.0.0.1:5763");
        assert_eq!(o.daemon, "udpout:127.0.0.1:14540");
        assert_eq!((o.rate_hz, o.shield_on_ground, o.seed), (50.0, true, 1));
        assert!(sc.ends_with("hil/vehicles/ardupilot_sitl_hexa.toml"));
        let (o, sc) = RouterOptions::parse(&v(&[
            "--daemon",
            "udpout:127.0.0.1:1",
            "--autopilot",
            "tcpout:h:2",
            "--rate",
            "25",
            "--no-shield",
            "--seed",
            "9",
            "--truth-vehicle",
            "v.toml",
        ]))
        .unwrap();
        assert_eq!((o.rate_hz, o.shield_on_ground, o.seed), (25.0, false, 9));
        assert_eq!(sc, std::path::PathBuf::from("v.toml"));
        let ok = ["--autopilot", "tcpout:a:1", "--daemon", "udpout:b:2"];
        for (extra, want) in [
            (vec![], ""),
            (vec!["--rate", "0"], "not a rate"),
            (vec!["--rate", "x"], "not a rate"),
            (vec!["--seed", "x"], "invalid value 'x' for '--seed <N>'"),
            (vec!["--bogus"], "unexpected argument '--bogus'"),
            (vec!["--seed"], "a value is required for '--seed <N>'"),
        ] {
            let mut a = v(&ok);
            a.extend(v(&extra));
            match RouterOptions::parse(&a) {
                Ok(_) => assert!(want.is_empty(), "{a:?} accepted"),
                Err(e) => assert!(!want.is_empty() && e.contains(want), "{a:?}: {e}"),
            }
        }
        let e = RouterOptions::parse(&v(&["--autopilot", "tcpout:a:1"])).unwrap_err();
        assert!(
            e.contains("required") && e.contains("--daemon <ENDPOINT>"),
            "{e}"
        );
        let e = RouterOptions::parse(&v(&[
            "--autopilot",
            "serial:/dev/x",
            "--daemon",
            "udpout:b:2",
        ]))
        .unwrap_err();
        assert!(e.contains("--autopilot"), "{e}");
    }

    #[test]
    fn ardupilot_wind_direction_is_where_it_blows_from() {
        // From the north: the air moves south.
        let w = ardupilot_wind_w(4.0, 0.0);
        assert!((w - Vector3::new(-4.0, 0.0, 0.0)).norm() < 1e-12);
        // From 90 deg (east): the air moves west.
        let w = ardupilot_wind_w(2.0, 90.0);
        assert!((w - Vector3::new(0.0, -2.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn thrust_shares_follow_the_curve_and_sum_to_one() {
        let cfg = TruthVehicle::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("vehicles/hexa_guarded.toml"),
        )
        .unwrap();
        let n = cfg.rotors.len();
        let mut shares = vec![0.0; n];
        let mut servo = [0u16; 16];
        thrust_shares(&cfg, &servo, 0.65, &mut shares);
        assert!(shares.iter().all(|s| (s - 1.0 / n as f64).abs() < 1e-12));
        for (i, s) in servo.iter_mut().take(n).enumerate() {
            *s = if i == 0 { 1800 } else { 1500 };
        }
        thrust_shares(&cfg, &servo, 0.65, &mut shares);
        assert!((shares.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // (1 - e) x + e x^2 at x = 0.8 and 0.5 with e = 0.65.
        let curve = |x: f64| 0.35 * x + 0.65 * x * x;
        let want = curve(0.8) / (curve(0.8) + (n as f64 - 1.0) * curve(0.5));
        assert!((shares[0] - want).abs() < 1e-12, "{shares:?}");
    }

    #[test]
    fn sim_state_truth_rejects_bad_values() {
        let mut s = d::SIM_STATE_DATA {
            q1: 1.0,
            zacc: -9.8,
            ..Default::default()
        };
        let t = sim_truth(&s).unwrap();
        assert_eq!(t.q_wb, UnitQuaternion::identity());
        // Hover: kinematic acceleration zero.
        let a_w = t.q_wb * t.f_b + Vector3::new(0.0, 0.0, G0);
        assert!(a_w.norm() < 0.01);
        s.vn = f32::NAN;
        assert!(sim_truth(&s).is_none());
        s.vn = 0.0;
        s.q1 = 0.0;
        assert!(sim_truth(&s).is_none());
    }
}
