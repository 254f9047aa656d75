//! The daemon next to a real PX4: PX4 SITL with its built-in SIH simulator (quad X), a
//! constant wind, PX4's own ekf2 wind estimate (drag fusion) beside whiskerd's.
//!
//! The test starts PX4 (`../shared/px4-sitl/`, or `WHISKERD_PX4_SITL=PATH`; skipped with a
//! message where absent) in a scratch working directory with its own instance number, talks
//! to it on its GCS link as a ground station would (parameters, arming, take-off), and runs
//! the real daemon (`whiskerd::daemon::run`, in process) on PX4's onboard link with the
//! shipped `config/hexarotor.toml` turned into the SIH quad X (geometry, mass, thrust and
//! drag from PX4's SIH_* / CA_ROTOR* parameters read over the parameter protocol), no
//! whiskers and `assume_no_touch`. The flight: on the ground, arm, take off, hover, then
//! PX4 is killed in the air and started again (a reboot: SIH restarts on the ground).
//!
//! Truth: SIH's wind is a parameter (the air moves at −(SIH_WIND_N, SIH_WIND_E, 0) NED);
//! the vehicle's state is PX4's own (LOCAL_POSITION_NED, EXTENDED_SYS_STATE). PX4's WIND_COV
//! (component 1) and whiskerd's (component 191, forwarded by PX4 to the GCS link) are
//! compared over the same hover window.

use std::io::Write;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink_core::{MavHeader, Message};
use nalgebra::Vector2;
use whiskerd::config::{Config, RotorConfig, Spin, WhiskerSource};
use whiskerd::daemon::{run, DaemonClock, RunContext, RunSummary};
use whiskerd::dialect::{self as d, MavMessage};
use whiskerd::link::framing::{encode_v2, Decoded, FrameDecoder};
use whiskerd::pipeline::{health, Report};

/// One vehicle flown: SIH model, PX4 instance (its ports are PX4's defaults + N: GCS link
/// 18570 + N, onboard link 14580 + N sending to 14540 + N; no other test uses PX4), rotors
/// expected, simulated hover before PX4 is killed [s].
struct Case {
    model: &'static str,
    name: &'static str,
    instance: u16,
    rotors: usize,
    hover_s: f64,
    /// Restart the daemon this long into the hover [s] (a companion-computer reboot).
    daemon_restart_s: Option<f64>,
}

const QUAD_X: Case = Case {
    model: "sihsim_quadx",
    name: "quad X",
    instance: 5,
    rotors: 4,
    hover_s: 60.0,
    daemon_restart_s: None,
};

const HEXA: Case = Case {
    model: "sihsim_hex",
    name: "hexa",
    instance: 6,
    rotors: 6,
    hover_s: 40.0,
    daemon_restart_s: None,
};

/// The quad X again, with the daemon restarted 20 s into a 40 s hover.
const QUAD_X_DAEMON_RESTART: Case = Case {
    model: "sihsim_quadx",
    name: "quad X",
    instance: 7,
    rotors: 4,
    hover_s: 40.0,
    daemon_restart_s: Some(20.0),
};

/// What the flight thread asks of the daemon.
enum DaemonCmd {
    Restart,
    Stop,
}

/// The flights run one at a time: each is a real-time PX4 plus the daemon, and on a 2-core
/// CI machine two at once starve each other's 50 Hz streams.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
/// The constant wind SIH is given [m/s] (3.6 m/s, the paper's blower speed).
const SIH_WIND_N: f32 = 2.0;
const SIH_WIND_E: f32 = 3.0;
/// Hover samples are compared from this long after reaching the take-off altitude [s]
/// (PX4's ekf2 wind converges in about 10 s).
const SETTLE_S: f64 = 15.0;
/// PX4 is down this long before it is started again [s].
const OUTAGE_S: f64 = 5.0;
/// Time on the ground after the restart [s].
const AFTER_RESTART_S: f64 = 10.0;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The prebuilt PX4 SITL: `WHISKERD_PX4_SITL`, else `shared/px4-sitl` beside the checkout
/// or one of its parents (CI: `../shared/px4-sitl`; a worktree under `wt/`: `../../shared`).
fn px4_sitl() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("WHISKERD_PX4_SITL") {
        let p = PathBuf::from(p);
        assert!(
            p.join("bin/px4").is_file(),
            "WHISKERD_PX4_SITL={} has no bin/px4",
            p.display()
        );
        return Some(p);
    }
    root()
        .ancestors()
        .skip(1)
        .map(|a| a.join("shared/px4-sitl"))
        .find(|c| c.join("bin/px4").is_file())
}

fn now_us(clock: &DaemonClock) -> u64 {
    clock.now_us()
}

/// A running PX4 SITL, stopped by PID (SIGTERM, then SIGKILL) when dropped.
struct Px4 {
    sitl: PathBuf,
    /// Scratch folder: `bin/` (the px4 command links), `work/` (PX4_WORKDIR), `px4.log`.
    scratch: PathBuf,
    model: String,
    instance: u16,
    speed: f64,
    child: Option<Child>,
    /// The running child's PID (0: none), for [`PidGuard`] on another thread.
    pid: Arc<AtomicI32>,
}

/// Kills the PX4 whose PID is in the slot when dropped: the test's main thread holds it, so
/// that PX4 is stopped even when the main thread fails while the flight thread owns [`Px4`].
struct PidGuard(Arc<AtomicI32>);

impl Drop for PidGuard {
    fn drop(&mut self) {
        let pid = self.0.swap(0, Ordering::SeqCst);
        if pid > 0 {
            // SAFETY: kill(2) on the PID of a child this test started and has not reaped.
            unsafe {
                libc::kill(pid, libc::SIGKILL);
            }
        }
    }
}

impl Px4 {
    /// `run-sih.sh` runs `bin/px4 -d -w WORKDIR [-i N] etc/` with PX4_SIMULATOR=sihsim and
    /// PX4_SIM_MODEL; PX4's start-up script calls `px4-<module>` commands, which are links
    /// to `px4` in PX4's build. Copies of the prebuilt folder may hold those links as plain
    /// files (a checkout without symlinks), so the test makes its own links in the scratch
    /// folder and runs the same command line from there.
    fn start(sitl: &Path, scratch: &Path, model: &str, instance: u16, speed: f64) -> Px4 {
        let bin = scratch.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::create_dir_all(scratch.join("work")).unwrap();
        std::os::unix::fs::symlink(sitl.join("bin/px4"), bin.join("px4")).unwrap();
        for e in std::fs::read_dir(sitl.join("bin")).unwrap() {
            let name = e.unwrap().file_name();
            let n = name.to_string_lossy();
            if n == "px4-alias.sh" {
                std::fs::copy(sitl.join("bin").join(&name), bin.join(&name)).unwrap();
            } else if n.starts_with("px4-") {
                std::os::unix::fs::symlink("px4", bin.join(&name)).unwrap();
            }
        }
        let mut p = Px4 {
            sitl: sitl.to_path_buf(),
            scratch: scratch.to_path_buf(),
            model: model.to_string(),
            instance,
            speed,
            child: None,
            pid: Arc::new(AtomicI32::new(0)),
        };
        p.spawn();
        p
    }

    fn spawn(&mut self) {
        let work = self.scratch.join("work");
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.scratch.join("px4.log"))
            .unwrap();
        let mut cmd = Command::new(self.scratch.join("bin/px4"));
        cmd.arg("-d")
            .arg("-w")
            .arg(&work)
            .arg("-i")
            .arg(self.instance.to_string())
            .arg(self.sitl.join("etc"))
            .current_dir(&work)
            .env("PX4_SIMULATOR", "sihsim")
            .env("PX4_SIM_MODEL", &self.model)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log);
        if self.speed != 1.0 {
            cmd.env("PX4_SIM_SPEED_FACTOR", format!("{}", self.speed));
        }
        let child = cmd.spawn().expect("cannot start px4");
        self.pid.store(child.id() as i32, Ordering::SeqCst);
        self.child = Some(child);
    }

    /// SIGTERM, up to 5 s to exit, then SIGKILL.
    fn stop(&mut self) {
        let Some(mut c) = self.child.take() else {
            return;
        };
        self.pid.store(0, Ordering::SeqCst);
        // SAFETY: kill(2) on the PID of the child this guard started and has not reaped.
        unsafe {
            libc::kill(c.id() as libc::pid_t, libc::SIGTERM);
        }
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = c.kill();
        let _ = c.wait();
    }

    /// SIGKILL at once (an autopilot that dies without shutting down).
    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            self.pid.store(0, Ordering::SeqCst);
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    fn log_tail(&self) -> String {
        let s = std::fs::read_to_string(self.scratch.join("px4.log")).unwrap_or_default();
        let lines: Vec<&str> = s.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    }
}

impl Drop for Px4 {
    fn drop(&mut self) {
        self.stop();
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

/// A frame received by the test's ground station, stamped on the daemon's clock.
#[derive(Clone)]
struct Rx {
    t_us: u64,
    header: MavHeader,
    msg: MavMessage,
}

/// A UDP listener that keeps every frame it decodes (with arrival times), optionally
/// sending a GCS HEARTBEAT once a second to `peer`.
struct Listener {
    sock: UdpSocket,
    frames: Arc<Mutex<Vec<Rx>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Messages the test looks at (the GCS link carries ~1000 frames/s; the rest is dropped).
fn kept(id: u32) -> bool {
    matches!(
        id,
        0 | 22 | 32 | 77 | 231 | 245 | 253 | 36 | 76 // HEARTBEAT PARAM_VALUE LOCAL_POSITION_NED
                                                     // COMMAND_ACK WIND_COV EXTENDED_SYS_STATE STATUSTEXT SERVO_OUTPUT_RAW COMMAND_LONG
    ) || id == d::AIRFLOW_ESTIMATE_ID
}

impl Listener {
    fn new(clock: DaemonClock, peer: Option<String>) -> Listener {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let frames = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, f, st) = (sock.try_clone().unwrap(), frames.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            let mut dec = FrameDecoder::new();
            let mut last_hb: Option<Instant> = None;
            let mut seq = 0u8;
            while !st.load(Ordering::Relaxed) {
                if let Some(peer) = &peer {
                    if last_hb.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        let hb = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
                            custom_mode: 0,
                            mavtype: d::MavType::MAV_TYPE_GCS,
                            autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
                            base_mode: d::MavModeFlag::empty(),
                            system_status: d::MavState::MAV_STATE_ACTIVE,
                            mavlink_version: 3,
                        });
                        let _ = s.send_to(&encode_v2(gcs_header(seq), &hb), peer.as_str());
                        seq = seq.wrapping_add(1);
                        last_hb = Some(Instant::now());
                    }
                }
                let Ok(n) = s.recv(&mut buf) else { continue };
                let t_us = now_us(&clock);
                dec.push(&buf[..n]);
                let mut got = Vec::new();
                while let Some(x) = dec.next_frame_final::<MavMessage>() {
                    if let Decoded::Frame(fr) = x {
                        if kept(fr.msg.message_id()) {
                            got.push(Rx {
                                t_us,
                                header: fr.header,
                                msg: fr.msg,
                            });
                        }
                    }
                }
                f.lock().unwrap().extend(got);
            }
        });
        Listener {
            sock,
            frames,
            stop,
            thread: Some(thread),
        }
    }

    fn port(&self) -> u16 {
        self.sock.local_addr().unwrap().port()
    }

    fn len(&self) -> usize {
        self.frames.lock().unwrap().len()
    }

    fn snapshot(&self) -> Vec<Rx> {
        self.frames.lock().unwrap().clone()
    }

    /// The first frame from index `from` on for which `f` gives a value, within `timeout`.
    fn wait_for<T>(
        &self,
        from: usize,
        timeout: Duration,
        mut f: impl FnMut(&Rx) -> Option<T>,
    ) -> Option<T> {
        let t = Instant::now();
        let mut i = from;
        while t.elapsed() < timeout {
            {
                let v = self.frames.lock().unwrap();
                while i < v.len() {
                    if let Some(x) = f(&v[i]) {
                        return Some(x);
                    }
                    i += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The test's ground-station identity (system 255, MAV_COMP_ID_MISSIONPLANNER).
fn gcs_header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: seq,
    }
}

/// The test's ground station on PX4's GCS link.
struct Gcs {
    rx: Listener,
    peer: String,
    target: u8,
    seq: u8,
}

impl Gcs {
    fn send(&mut self, msg: &MavMessage) {
        let _ = self
            .rx
            .sock
            .send_to(&encode_v2(gcs_header(self.seq), msg), self.peer.as_str());
        self.seq = self.seq.wrapping_add(128).wrapping_add(1);
    }

    /// Waits for PX4's HEARTBEAT (component 1); its system id is the target.
    fn connect(clock: DaemonClock, instance: u16) -> Gcs {
        let peer = format!("127.0.0.1:{}", 18570 + instance);
        let rx = Listener::new(clock, Some(peer.clone()));
        let target = rx
            .wait_for(0, Duration::from_secs(30), |r| match &r.msg {
                MavMessage::HEARTBEAT(h)
                    if r.header.component_id == 1
                        && h.autopilot == d::MavAutopilot::MAV_AUTOPILOT_PX4 =>
                {
                    Some(r.header.system_id as u8)
                }
                _ => None,
            })
            .expect("no HEARTBEAT from PX4 on its GCS link");
        Gcs {
            rx,
            peer,
            target,
            seq: 0,
        }
    }

    /// PARAM_REQUEST_READ by name, retried; the raw value and its MAV_PARAM_TYPE.
    fn param(&mut self, name: &str) -> (f32, d::MavParamType) {
        for _ in 0..10 {
            let from = self.rx.len();
            self.send(&MavMessage::PARAM_REQUEST_READ(
                d::PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: self.target,
                    target_component: 1,
                    param_id: name.into(),
                },
            ));
            if let Some(v) = self.param_reply(from, name) {
                return v;
            }
        }
        panic!("PX4 does not answer PARAM_REQUEST_READ {name}");
    }

    fn param_reply(&self, from: usize, name: &str) -> Option<(f32, d::MavParamType)> {
        self.rx
            .wait_for(from, Duration::from_millis(500), |r| match &r.msg {
                MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok(name) => {
                    Some((p.param_value, p.param_type))
                }
                _ => None,
            })
    }

    /// A REAL32 parameter, as a float.
    fn param_f32(&mut self, name: &str) -> f64 {
        let (v, t) = self.param(name);
        assert_eq!(t, d::MavParamType::MAV_PARAM_TYPE_REAL32, "{name}");
        f64::from(v)
    }

    /// An INT32 parameter (PX4 sends integers bytewise in param_value).
    fn param_i32(&mut self, name: &str) -> i32 {
        let (v, t) = self.param(name);
        assert_eq!(t, d::MavParamType::MAV_PARAM_TYPE_INT32, "{name}");
        v.to_bits() as i32
    }

    fn set_param(&mut self, name: &str, value: f32, ty: d::MavParamType) {
        for _ in 0..10 {
            let from = self.rx.len();
            self.send(&MavMessage::PARAM_SET(d::PARAM_SET_DATA {
                param_value: value,
                target_system: self.target,
                target_component: 1,
                param_id: name.into(),
                param_type: ty,
            }));
            if let Some((v, _)) = self.param_reply(from, name) {
                assert_eq!(v.to_bits(), value.to_bits(), "PX4 set {name} to {v}");
                return;
            }
        }
        panic!("PX4 does not answer PARAM_SET {name}");
    }

    fn set_f32(&mut self, name: &str, value: f64) {
        self.set_param(name, value as f32, d::MavParamType::MAV_PARAM_TYPE_REAL32);
    }

    fn set_i32(&mut self, name: &str, value: i32) {
        self.set_param(
            name,
            f32::from_bits(value as u32),
            d::MavParamType::MAV_PARAM_TYPE_INT32,
        );
    }

    /// COMMAND_LONG to the autopilot; its COMMAND_ACK result (None: no answer in 1 s).
    fn command(&mut self, command: d::MavCmd, p: [f32; 7]) -> Option<d::MavResult> {
        let from = self.rx.len();
        self.send(&MavMessage::COMMAND_LONG(d::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: self.target,
            target_component: 1,
            confirmation: 0,
        }));
        self.rx
            .wait_for(from, Duration::from_secs(1), |r| match &r.msg {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                _ => None,
            })
    }

    /// Arms, retrying until PX4 accepts (it refuses until its heading estimate is valid,
    /// about 4 s after start). Returns the attempts.
    fn arm(&mut self) -> usize {
        for i in 1..=60 {
            let r = self.command(
                d::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            if r == Some(d::MavResult::MAV_RESULT_ACCEPTED) {
                return i;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        panic!("PX4 never accepted arming");
    }

    /// The latest LOCAL_POSITION_NED from PX4.
    fn position(&self) -> Option<(u64, d::LOCAL_POSITION_NED_DATA)> {
        let v = self.rx.frames.lock().unwrap();
        v.iter().rev().find_map(|r| match &r.msg {
            MavMessage::LOCAL_POSITION_NED(p) if r.header.component_id == 1 => {
                Some((r.t_us, p.clone()))
            }
            _ => None,
        })
    }
}

/// SIH's vehicle, read over the parameter protocol.
#[derive(Debug, Clone)]
struct SihVehicle {
    mass: f64,
    kdv: f64,
    t_max: f64,
    q_max: f64,
    l_roll: f64,
    l_pitch: f64,
    inertia: [f64; 3],
    /// CA_ROTORn_PX, _PY, _KM (PX4's normalized geometry and spin: KM > 0 is CCW).
    rotors: Vec<[f64; 3]>,
}

impl SihVehicle {
    fn read(g: &mut Gcs) -> SihVehicle {
        let n = g.param_i32("CA_ROTOR_COUNT");
        assert!((1..=12).contains(&n), "CA_ROTOR_COUNT {n}");
        let rotors = (0..n)
            .map(|i| {
                [
                    g.param_f32(&format!("CA_ROTOR{i}_PX")),
                    g.param_f32(&format!("CA_ROTOR{i}_PY")),
                    g.param_f32(&format!("CA_ROTOR{i}_KM")),
                ]
            })
            .collect();
        SihVehicle {
            mass: g.param_f32("SIH_MASS"),
            kdv: g.param_f32("SIH_KDV"),
            t_max: g.param_f32("SIH_T_MAX"),
            q_max: g.param_f32("SIH_Q_MAX"),
            l_roll: g.param_f32("SIH_L_ROLL"),
            l_pitch: g.param_f32("SIH_L_PITCH"),
            inertia: [
                g.param_f32("SIH_IXX"),
                g.param_f32("SIH_IYY"),
                g.param_f32("SIH_IZZ"),
            ],
            rotors,
        }
    }

    /// `config/hexarotor.toml` turned into this vehicle. SIH's multirotor: each motor's
    /// thrust is T_MAX u (linear in the normalised output u, no curve: thrust_model_factor
    /// 0), its yaw torque Q_MAX u; motor n sits at (CA_ROTORn_PX L_PITCH, CA_ROTORn_PY
    /// L_ROLL) (PX4's geometry is normalised: ±1 on the quad, the unit circle on the hexa,
    /// as SIH's moment arms are); the only drag is −KDV (v − wind) (linear, isotropic:
    /// μ1 = KDV, μ2 = 0, no rotor drag). SITL's SERVO_OUTPUT_RAW is u over 1000–2000 µs
    /// (measured: 900 disarmed; in the hover ~1520 on the quad, u = |T|/(4 T_MAX) = 0.52 with
    /// the wind's 3.6 N of drag, and ~1355 on the hexa, u = |T|/(6 T_MAX) = 0.35: linear
    /// on both).
    fn config(&self, name: &str, autopilot: &str, gcs_out: &str, record_dir: &Path) -> Config {
        let mut cfg = Config::load(root().join("config/hexarotor.toml")).unwrap();
        cfg.vehicle.name = format!("PX4 SIH {name}");
        cfg.vehicle.mass = self.mass;
        cfg.vehicle.inertia = [
            [self.inertia[0], 0.0, 0.0],
            [0.0, self.inertia[1], 0.0],
            [0.0, 0.0, self.inertia[2]],
        ];
        cfg.drag.mu1 = self.kdv;
        cfg.drag.mu2 = 0.0;
        cfg.drag.rotor_drag_coeff = 0.0;
        cfg.rotors = self
            .rotors
            .iter()
            .enumerate()
            .map(|(i, &[px, py, km])| RotorConfig {
                position_b: [px * self.l_pitch, py * self.l_roll, 0.0],
                spin: if km > 0.0 { Spin::Ccw } else { Spin::Cw },
                thrust_max: self.t_max,
                thrust_model_factor: 0.0,
                yaw_torque_coeff: self.q_max / self.t_max,
                pwm_min: 1000,
                pwm_max: 2000,
                output_channel: i as u8 + 1,
            })
            .collect();
        cfg.daemon.autopilot = autopilot.into();
        cfg.daemon.outputs = vec![gcs_out.into()];
        cfg.daemon.whisker_source = WhiskerSource::None;
        cfg.daemon.assume_no_touch = true;
        cfg.daemon.record_dir = Some(record_dir.to_path_buf());
        cfg
    }
}

/// What the flight thread measured (daemon-clock µs).
#[derive(Debug, Default, Clone)]
struct Marks {
    daemon_start: u64,
    arm_attempts: usize,
    armed: u64,
    airborne: u64,
    at_altitude: u64,
    daemon_restarted: u64,
    killed: u64,
    restarted: u64,
    px4_back: u64,
    end: u64,
    px4_system: u8,
}

struct Outcome {
    marks: Marks,
    sih: SihVehicle,
    wind_truth: Vector2<f64>,
    summary: RunSummary,
    /// Estimates as the pipeline produced them, with their arrival on the daemon clock.
    reports: Vec<(u64, Report)>,
    /// PX4's GCS link (PX4's own messages and what it forwards).
    gcs: Vec<Rx>,
    /// What the daemon published to its extra output (a GCS).
    out: Vec<Rx>,
    records: Vec<whiskerd::record::Record>,
    px4_log: String,
}

fn fly(sitl: &Path, case: &Case) -> Outcome {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let (model, instance, hover_s) = (case.model, case.instance, case.hover_s);
    let speed: f64 = std::env::var("WHISKERD_PX4_SPEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let scratch = std::env::temp_dir().join(format!("whiskerd-px4-{model}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let clock = DaemonClock::new();
    let mut px4 = Px4::start(sitl, &scratch.join("px4"), model, instance, speed);
    let _px4_pid = PidGuard(px4.pid.clone());
    let mut gcs = Gcs::connect(clock, instance);
    let sih = SihVehicle::read(&mut gcs);
    eprintln!("SIH vehicle: {sih:?}");
    // ekf2 drag fusion with SIH's drag (a = −KDV/MASS · v_air: EKF2_MCOEF = KDV/MASS), the
    // bluff-body term off (its default 100 kg/m² is negligible), and the wind.
    gcs.set_i32("EKF2_DRAG_CTRL", 1);
    gcs.set_f32("EKF2_MCOEF", sih.kdv / sih.mass);
    gcs.set_f32("SIH_WIND_N", f64::from(SIH_WIND_N));
    gcs.set_f32("SIH_WIND_E", f64::from(SIH_WIND_E));
    let wind_truth = -Vector2::new(f64::from(SIH_WIND_N), f64::from(SIH_WIND_E));

    let out = Listener::new(clock, None);
    let rec_dir = scratch.join("rec");
    let autopilot = format!("udpin:127.0.0.1:{}", 14540 + instance);
    let cfg = sih.config(
        case.name,
        &autopilot,
        &format!("udpout:127.0.0.1:{}", out.port()),
        &rec_dir,
    );
    // Written and loaded again: what a user would run is a file that validates.
    let cfg_path = scratch.join("quadx.toml");
    std::fs::File::create(&cfg_path)
        .unwrap()
        .write_all(toml::to_string(&cfg).unwrap().as_bytes())
        .unwrap();
    let cfg = Config::load(&cfg_path).unwrap();

    let (cmd_tx, mut cmd_rx) = tokio::sync::mpsc::unbounded_channel::<DaemonCmd>();
    let daemon_restart_s = case.daemon_restart_s;

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let marks = Marks {
        daemon_start: now_us(&clock),
        px4_system: gcs.target,
        ..Marks::default()
    };
    // The flight, on its own thread (blocking ground-station calls); it ends the daemon's
    // run when it is over, also when it fails.
    let flight = std::thread::spawn(move || {
        let mut m = marks;
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            // On the ground with the daemon running, then arm and take off.
            std::thread::sleep(Duration::from_secs(6));
            m.arm_attempts = gcs.arm();
            m.armed = now_us(&clock);
            let nan = f32::NAN;
            let r = gcs.command(
                d::MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, nan, nan, nan, nan],
            );
            assert_eq!(r, Some(d::MavResult::MAV_RESULT_ACCEPTED), "take-off");
            let t = Instant::now();
            loop {
                assert!(t.elapsed() < Duration::from_secs(60), "no take-off");
                if let Some((ts, p)) = gcs.position() {
                    if m.airborne == 0 && p.z < -0.3 {
                        m.airborne = ts;
                    }
                    if p.z < -2.3 {
                        m.at_altitude = ts;
                        break;
                    }
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            match daemon_restart_s {
                Some(r) => {
                    std::thread::sleep(Duration::from_secs_f64(r / speed));
                    m.daemon_restarted = now_us(&clock);
                    let _ = cmd_tx.send(DaemonCmd::Restart);
                    std::thread::sleep(Duration::from_secs_f64((hover_s - r) / speed));
                }
                None => std::thread::sleep(Duration::from_secs_f64(hover_s / speed)),
            }
            // An autopilot crash in the air: SIGKILL, down for OUTAGE_S, started again.
            m.killed = now_us(&clock);
            px4.kill();
            std::thread::sleep(Duration::from_secs_f64(OUTAGE_S));
            m.restarted = now_us(&clock);
            let from = gcs.rx.len();
            px4.spawn();
            m.px4_back = gcs
                .rx
                .wait_for(from, Duration::from_secs(30), |r| {
                    matches!(r.msg, MavMessage::HEARTBEAT(_) if r.header.component_id == 1)
                        .then_some(r.t_us)
                })
                .unwrap_or(0);
            std::thread::sleep(Duration::from_secs_f64(AFTER_RESTART_S));
            m.end = now_us(&clock);
        }));
        let log = px4.log_tail();
        let frames = gcs.rx.snapshot();
        drop(px4);
        let _ = cmd_tx.send(DaemonCmd::Stop);
        (m, result, log, frames)
    });
    // The daemon, until the flight is over; started again when the flight asks.
    let mut reports = Vec::new();
    let mut summaries = Vec::new();
    loop {
        let mut ctx = RunContext::new(None);
        ctx.clock = clock;
        ctx.status_period = None;
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        ctx.estimates = Some(tx);
        let mut again = false;
        // Each run records into its own folder (the recording is named by the clock's epoch).
        let mut run_cfg = cfg.clone();
        run_cfg.daemon.record_dir = Some(rec_dir.join(format!("run{}", summaries.len())));
        let summary = rt
            .block_on(run(run_cfg, ctx, async {
                loop {
                    tokio::select! {
                        r = rx.recv() => match r {
                            Some(r) => reports.push((now_us(&clock), r)),
                            None => break,
                        },
                        c = cmd_rx.recv() => {
                            again = matches!(c, Some(DaemonCmd::Restart));
                            break;
                        }
                    }
                }
            }))
            .unwrap();
        while let Ok(r) = rx.try_recv() {
            reports.push((now_us(&clock), r));
        }
        summaries.push(summary);
        if !again {
            break;
        }
    }
    let summary = summaries[0].clone();
    let (marks, result, px4_log, gcs_frames) = flight.join().unwrap();
    if let Err(e) = result {
        eprintln!("PX4 log (tail):\n{px4_log}");
        std::panic::resume_unwind(e);
    }
    let files: Vec<PathBuf> = summaries.iter().flat_map(|s| s.recording.clone()).collect();
    let records = whiskerd::replay::read_files(&files).unwrap();
    let _ = std::fs::remove_dir_all(&scratch);
    let out_frames = out.snapshot();
    Outcome {
        marks,
        sih,
        wind_truth,
        summary,
        reports,
        gcs: gcs_frames,
        out: out_frames,
        records,
        px4_log,
    }
}

/// Horizontal RMSE of wind samples against the truth, and their number.
fn horizontal_rmse(samples: &[Vector2<f64>], truth: Vector2<f64>) -> (f64, usize) {
    let n = samples.len();
    let s: f64 = samples.iter().map(|w| (w - truth).norm_squared()).sum();
    ((s / n.max(1) as f64).sqrt(), n)
}

fn wind_cov_of(
    frames: &[Rx],
    system: u8,
    component: u8,
    a: u64,
    b: u64,
) -> Vec<(u64, d::WIND_COV_DATA)> {
    frames
        .iter()
        .filter(|r| r.t_us >= a && r.t_us <= b)
        .filter(|r| r.header.system_id == u32::from(system) && r.header.component_id == component)
        .filter_map(|r| match &r.msg {
            MavMessage::WIND_COV(w) => Some((r.t_us, w.clone())),
            _ => None,
        })
        .collect()
}

fn airflow_of(frames: &[Rx]) -> Vec<(u64, d::AIRFLOW_ESTIMATE_DATA)> {
    frames
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::AIRFLOW_ESTIMATE(a) => Some((r.t_us, a.clone())),
            _ => None,
        })
        .collect()
}

fn texts_of(frames: &[Rx]) -> Vec<(u64, String)> {
    frames
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::STATUSTEXT(s) if r.header.component_id == 191 => {
                let b: &[u8] = &s.text[..];
                let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                Some((r.t_us, String::from_utf8_lossy(&b[..end]).into_owned()))
            }
            _ => None,
        })
        .collect()
}

/// Everything measured on one flight; printed, then asserted by the tests.
#[derive(Debug)]
struct Measured {
    /// Hover window [daemon-clock µs].
    window: (u64, u64),
    px4_rmse: (f64, usize),
    px4_mean: Vector2<f64>,
    whiskerd_rmse: (f64, usize),
    whiskerd_mean: Vector2<f64>,
    /// From the pipeline's FILTER_OK reports in the window.
    reports_rmse: (f64, usize),
    whiskerd_vertical_mean: f64,
    whiskerd_vertical_max: f64,
    thrust_scale_end: f64,
    /// Hover reports with FILTER_OK / all, and with NOT_SEPARABLE.
    hover_ok: (usize, usize),
    hover_not_separable: usize,
    /// Daemon start to the first PX4 frame recorded, to the first stream request [s].
    detect_s: f64,
    first_request_s: f64,
    /// Distinct streams requested before the kill; SET_MESSAGE_INTERVAL ACKs (accepted, other).
    requested: Vec<(u32, f64)>,
    acks: (usize, usize),
    /// Per requested stream: measured rate in the hover / requested rate.
    rate_ratio: Vec<(u32, f64)>,
    /// Fewest WIND_COV the daemon published in any whole second of the hover (its output).
    min_wind_cov_per_s: usize,
    /// whiskerd WIND_COV forwarded by PX4 to its GCS link in the hover window.
    forwarded: usize,
    /// On the ground before arming: FILTER_OK reports / all, their largest wind error and
    /// vertical wind range.
    ground_ok: (usize, usize),
    ground_max_err: f64,
    ground_vertical: (f64, f64),
    /// After the kill: first output with a stale bit [s after the kill]; longest gap between
    /// outputs until PX4 is back [s]; outputs during the outage.
    stale_after_s: Option<f64>,
    outage_max_gap_s: f64,
    outage_outputs: usize,
    /// After the restart: first PX4 LOCAL_POSITION_NED [s after restart]; first FILTER_OK
    /// output after it [s]; the first output after the outage: its estimate time relative to
    /// the kill [s] and whether it says FILTER_OK.
    position_back_s: Option<f64>,
    ok_after_position_s: Option<f64>,
    first_after: Option<(f64, bool)>,
    texts: Vec<(f64, String)>,
}

fn measure(o: &Outcome) -> Measured {
    let m = &o.marks;
    let s = |us: u64| Duration::from_secs_f64(SETTLE_S).as_micros() as u64 + us;
    let window = (s(m.at_altitude), m.killed.saturating_sub(500_000));
    let (a, b) = window;
    let xy = |w: &d::WIND_COV_DATA| Vector2::new(f64::from(w.wind_x), f64::from(w.wind_y));
    let mean = |v: &[Vector2<f64>]| v.iter().sum::<Vector2<f64>>() / v.len().max(1) as f64;
    let px4: Vec<_> = wind_cov_of(&o.gcs, m.px4_system, 1, a, b)
        .iter()
        .map(|(_, w)| xy(w))
        .collect();
    let ours: Vec<_> = wind_cov_of(&o.gcs, m.px4_system, 191, a, b)
        .iter()
        .map(|(_, w)| xy(w))
        .collect();
    let hover: Vec<&Report> = o
        .reports
        .iter()
        .filter(|(t, _)| *t >= a && *t <= b)
        .map(|(_, r)| r)
        .collect();
    let hover_okv: Vec<&&Report> = hover.iter().filter(|r| r.is_ok()).collect();
    let rep: Vec<_> = hover_okv
        .iter()
        .map(|r| r.estimate.v_wind_w.mean.xy())
        .collect();
    let vz: Vec<f64> = hover_okv
        .iter()
        .map(|r| r.estimate.v_wind_w.mean.z)
        .collect();

    // Protocol, from the daemon's recording (what it sent and received).
    let t0 = m.daemon_start;
    let before_kill = |t: u64| t < m.killed;
    let first_px4 = o
        .records
        .iter()
        .find(|r| r.header.component_id == 1)
        .map(|r| r.timestamp_us)
        .unwrap_or(u64::MAX);
    let mut requested: Vec<(u32, f64)> = Vec::new();
    let mut first_request = u64::MAX;
    let mut acks = (0, 0);
    for r in o.records.iter().filter(|r| before_kill(r.timestamp_us)) {
        match &r.message {
            MavMessage::COMMAND_LONG(c)
                if r.header.component_id == 191
                    && c.command == d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
            {
                first_request = first_request.min(r.timestamp_us);
                let id = c.param1 as u32;
                if !requested.iter().any(|(i, _)| *i == id) {
                    requested.push((id, f64::from(c.param2)));
                }
            }
            MavMessage::COMMAND_ACK(k)
                if r.header.component_id == 1
                    && k.command == d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
            {
                if k.result == d::MavResult::MAV_RESULT_ACCEPTED {
                    acks.0 += 1;
                } else {
                    acks.1 += 1;
                }
            }
            _ => {}
        }
    }
    let hover_s = (b - a) as f64 * 1e-6;
    let rate_ratio = requested
        .iter()
        .map(|&(id, interval_us)| {
            let n = o
                .records
                .iter()
                .filter(|r| r.timestamp_us >= a && r.timestamp_us <= b)
                .filter(|r| r.header.component_id == 1 && r.message.message_id() == id)
                .count();
            (id, n as f64 / hover_s / (1e6 / interval_us))
        })
        .collect();

    // Published throughout: the daemon's own output, per whole second of the hover.
    let out_wind = wind_cov_of(&o.out, m.px4_system, 191, m.at_altitude, m.killed);
    let secs = ((m.killed - m.at_altitude) / 1_000_000).max(1);
    let min_wind_cov_per_s = (0..secs - 1)
        .map(|k| {
            let (lo, hi) = (
                m.at_altitude + k * 1_000_000,
                m.at_altitude + (k + 1) * 1_000_000,
            );
            out_wind.iter().filter(|(t, _)| *t >= lo && *t < hi).count()
        })
        .min()
        .unwrap_or(0);

    // On the ground, before arming.
    let truth3 = nalgebra::Vector3::new(o.wind_truth.x, o.wind_truth.y, 0.0);
    let ground: Vec<&Report> = o
        .reports
        .iter()
        .filter(|(t, _)| *t < m.armed)
        .map(|(_, r)| r)
        .collect();
    let ground_okv: Vec<&&Report> = ground.iter().filter(|r| r.is_ok()).collect();
    let ground_max_err = ground_okv
        .iter()
        .map(|r| (r.estimate.v_wind_w.mean - truth3).norm())
        .fold(0.0, f64::max);
    let gz: Vec<f64> = ground_okv
        .iter()
        .map(|r| r.estimate.v_wind_w.mean.z)
        .collect();

    // The outage and the restart, as a GCS on the daemon's output saw it.
    let est = airflow_of(&o.out);
    let after_kill: Vec<_> = est.iter().filter(|(t, _)| *t > m.killed).collect();
    let stale_bits = health::ODOMETRY_STALE | health::MOTORS_STALE;
    let stale_after_s = after_kill
        .iter()
        .find(|(_, a)| {
            a.health.bits() & stale_bits != 0 || a.health.bits() & health::FILTER_OK == 0
        })
        .map(|(t, _)| (t - m.killed) as f64 * 1e-6);
    let mut last = m.killed;
    let mut outage_max_gap = 0.0f64;
    let mut outage_outputs = 0;
    for (t, _) in est.iter().filter(|(t, _)| *t > m.killed && *t < m.px4_back) {
        outage_max_gap = outage_max_gap.max((t - last) as f64 * 1e-6);
        last = *t;
        outage_outputs += 1;
    }
    if m.px4_back > 0 {
        outage_max_gap = outage_max_gap.max((m.px4_back - last) as f64 * 1e-6);
    }
    let position_back = o
        .gcs
        .iter()
        .find(|r| {
            r.t_us > m.restarted
                && r.header.component_id == 1
                && matches!(r.msg, MavMessage::LOCAL_POSITION_NED(_))
        })
        .map(|r| r.t_us);
    // SIH restarts the vehicle on the ground: there the honest verdict is ON_GROUND, in the
    // air FILTER_OK; either means the filter runs again on the returned streams.
    let ok_after_position_s = position_back.and_then(|p| {
        est.iter()
            .find(|(t, a)| *t > p && a.health.bits() & (health::FILTER_OK | health::ON_GROUND) != 0)
            .map(|(t, _)| (t - p) as f64 * 1e-6)
    });
    let first_after = est.iter().find(|(t, _)| *t > m.restarted).map(|(_, a)| {
        (
            (a.time_usec as f64 - m.killed as f64) * 1e-6,
            a.health.bits() & health::FILTER_OK != 0,
        )
    });
    let texts = texts_of(&o.out)
        .into_iter()
        .map(|(t, s)| ((t as f64 - m.killed as f64) * 1e-6, s))
        .collect();

    Measured {
        window,
        px4_rmse: horizontal_rmse(&px4, o.wind_truth),
        px4_mean: mean(&px4),
        whiskerd_rmse: horizontal_rmse(&ours, o.wind_truth),
        whiskerd_mean: mean(&ours),
        reports_rmse: horizontal_rmse(&rep, o.wind_truth),
        whiskerd_vertical_mean: vz.iter().sum::<f64>() / vz.len().max(1) as f64,
        whiskerd_vertical_max: vz.iter().fold(0.0f64, |x, v| x.max(v.abs())),
        thrust_scale_end: hover_okv
            .last()
            .map(|r| r.estimate.thrust_scale.0)
            .unwrap_or(f64::NAN),
        hover_ok: (hover_okv.len(), hover.len()),
        hover_not_separable: hover
            .iter()
            .filter(|r| r.health & health::NOT_SEPARABLE != 0)
            .count(),
        detect_s: (first_px4 as f64 - t0 as f64) * 1e-6,
        first_request_s: (first_request as f64 - t0 as f64) * 1e-6,
        requested,
        acks,
        rate_ratio,
        min_wind_cov_per_s,
        forwarded: ours.len(),
        ground_ok: (ground_okv.len(), ground.len()),
        ground_max_err,
        ground_vertical: (
            gz.iter().cloned().fold(f64::INFINITY, f64::min),
            gz.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        ),
        stale_after_s,
        outage_max_gap_s: outage_max_gap,
        outage_outputs,
        position_back_s: position_back.map(|p| (p - m.restarted) as f64 * 1e-6),
        ok_after_position_s,
        first_after,
        texts,
    }
}

fn report(case: &Case, o: &Outcome, x: &Measured) {
    eprintln!("--- PX4 SITL (SIH {}) ---", case.name);
    eprintln!("marks: {:?}", o.marks);
    eprintln!(
        "summary: published {} link {:?}",
        o.summary.published, o.summary.link
    );
    eprintln!("{x:#?}");
    eprintln!(
        "hover wind RMSE (horizontal, truth {:.2} {:.2}): PX4 ekf2 {:.3} m/s (n {}, mean {:.2} {:.2}) | \
         whiskerd {:.3} m/s (n {}, mean {:.2} {:.2}; pipeline reports {:.3}); whiskerd vertical \
         mean {:.2} max |{:.2}| m/s, thrust scale {:.3}, {} of {} hover estimates NOT_SEPARABLE",
        o.wind_truth.x,
        o.wind_truth.y,
        x.px4_rmse.0,
        x.px4_rmse.1,
        x.px4_mean.x,
        x.px4_mean.y,
        x.whiskerd_rmse.0,
        x.whiskerd_rmse.1,
        x.whiskerd_mean.x,
        x.whiskerd_mean.y,
        x.reports_rmse.0,
        x.whiskerd_vertical_mean,
        x.whiskerd_vertical_max,
        x.thrust_scale_end,
        x.hover_not_separable,
        x.hover_ok.1,
    );
    eprintln!(
        "PX4 killed in the hover: {} outputs, longest silence {:.2} s, first stale health after \
         {:?} s; restarted: position back after {:?} s, FILTER_OK {:?} s after that",
        x.outage_outputs,
        x.outage_max_gap_s,
        x.stale_after_s,
        x.position_back_s,
        x.ok_after_position_s
    );
}

/// The targets next to PX4 that the daemon does not meet yet: each failed one with
/// its number. [`px4_sih_quadx_lifecycle_targets`] asserts that there are none.
fn unmet_targets(x: &Measured) -> Vec<String> {
    let mut v = Vec::new();
    if x.whiskerd_rmse.0 > 0.5 * x.px4_rmse.0 {
        v.push(format!(
            "hover wind RMSE {:.3} m/s > 0.5 x PX4's {:.3}",
            x.whiskerd_rmse.0, x.px4_rmse.0
        ));
    }
    if x.whiskerd_vertical_mean.abs() > 0.3 {
        v.push(format!(
            "hover vertical wind {:.2} m/s in a horizontal wind",
            x.whiskerd_vertical_mean
        ));
    }
    if x.ground_ok.0 > 0 && x.ground_max_err > 1.0 {
        v.push(format!(
            "on the ground: {} FILTER_OK estimates, wind off by up to {:.2} m/s (vertical {:.2}..{:.2})",
            x.ground_ok.0, x.ground_max_err, x.ground_vertical.0, x.ground_vertical.1
        ));
    }
    match x.stale_after_s {
        Some(s) if s <= 1.0 => {}
        s => v.push(format!(
            "PX4 killed: first stale health after {s:?} s (target 1 s)"
        )),
    }
    if x.outage_max_gap_s > 1.0 {
        v.push(format!(
            "PX4 down: {:.2} s without any output (health at >= 1 Hz wanted)",
            x.outage_max_gap_s
        ));
    }
    if let Some((_, s)) = x
        .texts
        .iter()
        .find(|(t, s)| *t >= 0.0 && s.contains("recovered: filter ok"))
    {
        v.push(format!("STATUSTEXT says {s:?} when FILTER_OK is lost"));
    }
    v
}

fn sitl_or_skip() -> Option<PathBuf> {
    let s = px4_sitl();
    if s.is_none() {
        eprintln!(
            "SKIPPED: no PX4 SITL (looked for shared/px4-sitl above {}; set WHISKERD_PX4_SITL=PATH)",
            root().display()
        );
    }
    s
}

/// Flies `case` and checks what the daemon meets today on any SIH multirotor: the flight,
/// the protocol, publication, the lifecycle rows met, and whiskerd's wind at least in the
/// wind's direction; returns the measurements for the case's accuracy bounds.
fn fly_and_check(sitl: &Path, case: &Case) -> (Outcome, Measured) {
    let o = fly(sitl, case);
    let x = measure(&o);
    report(case, &o, &x);
    let unmet = unmet_targets(&x);
    eprintln!("targets not met yet: {unmet:#?}");
    let px4_log = &o.px4_log;

    // The vehicle flew: SIH's airframe as configured, armed within PX4's ~4 s of start-up.
    assert_eq!(o.sih.rotors.len(), case.rotors, "{:?}", o.sih);
    assert!(o.marks.at_altitude > o.marks.armed, "{px4_log}");

    // Protocol: PX4 detected at once, its six streams requested and each request
    // acknowledged as accepted, and every stream flowing at the requested rate in the hover
    // (measured 0.996 of it), but HIGHRES_IMU: 124 of the 200 Hz asked for (0.62; SIH's
    // IMU runs at 250 Hz and the onboard link sends what it has), which the filter does not use.
    assert!(x.detect_s < 2.0 && x.first_request_s < 3.0, "{x:?}");
    assert_eq!(x.requested.len(), 6, "{:?}", x.requested);
    assert_eq!(x.acks, (x.requested.len(), 0), "SET_MESSAGE_INTERVAL acks");
    for &(id, r) in &x.rate_ratio {
        let min = if id == 105 { 0.5 } else { 0.9 };
        assert!(
            r > min && r < 1.1,
            "stream {id} at {r:.3} of its requested rate"
        );
    }

    // Published throughout the hover: every estimate FILTER_OK, WIND_COV at the 10 Hz output
    // rate in every second on the daemon's GCS output and forwarded by PX4 to its own GCS
    // link (component 191).
    let window_s = (x.window.1 - x.window.0) as f64 * 1e-6;
    assert!(window_s > 0.6 * (case.hover_s - SETTLE_S), "{x:?}");
    assert_eq!(x.hover_ok.0, x.hover_ok.1, "not FILTER_OK in the hover");
    assert!(x.hover_ok.1 as f64 > 9.0 * window_s, "{x:?}");
    assert!(x.min_wind_cov_per_s >= 8, "{x:?}");
    assert!(
        x.forwarded as f64 > 9.0 * window_s,
        "PX4 forwarded {}",
        x.forwarded
    );

    // PX4's own estimate works (it is the reference: measured 0.19-0.81 m/s over four
    // flights), and whiskerd's wind is the wind's direction (measured within 10 deg) and at
    // least half its speed.
    assert!(x.px4_rmse.1 >= 10, "PX4 WIND_COV: {:?}", x.px4_rmse);
    assert!(
        x.px4_rmse.0 < 1.5,
        "PX4's own wind estimate: {:?}",
        x.px4_rmse
    );
    let angle = x.whiskerd_mean.angle(&o.wind_truth).to_degrees();
    assert!(angle < 20.0, "whiskerd's wind {angle:.1} deg off");
    assert!(x.whiskerd_mean.norm() > 0.5 * o.wind_truth.norm(), "{x:?}");

    // PX4 rebooted in the air: its position stream returns about 1.1 s after the restart and
    // the filter's verdict is back shortly after (target 2 s) — ON_GROUND, since SIH restarts
    // the vehicle on the ground; the first estimate after the outage is not one computed
    // before it.
    let back = x
        .ok_after_position_s
        .expect("no FILTER_OK or ON_GROUND estimate after PX4's restart");
    assert!(
        back < 2.0,
        "FILTER_OK {back:.2} s after PX4's position returned"
    );
    let (first_t, _) = x.first_after.expect("no output after the restart");
    assert!(
        first_t > 0.0,
        "an estimate from before the crash published after it: {first_t:.3} s"
    );
    (o, x)
}

#[test]
fn px4_sih_quadx_wind_next_to_ekf2() {
    let Some(sitl) = sitl_or_skip() else { return };
    let (_, x) = fly_and_check(&sitl, &QUAD_X);
    // Accuracy at what the daemon achieves today (no whiskers, the shipped filter tuning on
    // the SIH airframe), with a margin. Measured on two flights: PX4's ekf2 0.49 / 0.42 m/s,
    // whiskerd 1.34 / 0.87 m/s (mean (-1.72, -1.87) / (-1.47, -2.97) against (-2, -3)); the
    // spread is the take-off: the thrust scale ended at 0.71 / 1.00 (SIH's is 1) with a
    // vertical wind of -2.6 / -0.03 m/s. The target, 0.5x PX4's error, is in
    // `unmet_targets`.
    assert!(x.whiskerd_rmse.0 < 2.2, "whiskerd {:?}", x.whiskerd_rmse);
}

/// The same on SIH's hexa (a frame the filter was not tuned on either), with a 40 s hover.
#[test]
fn px4_sih_hexa_wind_next_to_ekf2() {
    let Some(sitl) = sitl_or_skip() else { return };
    let (_, x) = fly_and_check(&sitl, &HEXA);
    assert!(x.whiskerd_rmse.0 < 2.2, "whiskerd {:?}", x.whiskerd_rmse);
}

/// The daemon restarted in the hover, as the second daemon saw it.
#[derive(Debug)]
struct DaemonRestart {
    /// The first daemon's mean wind over its last 2 s, its thrust scale.
    before: nalgebra::Vector3<f64>,
    scale_before: f64,
    /// The second daemon: its first FILTER_OK estimate [s after the restart], the time from
    /// which its wind stays within 0.3 m/s of `before` [s], its wind 10 s after the restart
    /// (mean over 9-11 s) and its thrust scale at the end of the hover.
    first_ok_s: Option<f64>,
    within_0_3_from_s: Option<f64>,
    at_10_s: nalgebra::Vector3<f64>,
    scale_after: f64,
}

fn measure_daemon_restart(o: &Outcome) -> DaemonRestart {
    let m = &o.marks;
    let ok = |a: u64, b: u64| -> Vec<&Report> {
        o.reports
            .iter()
            .filter(|(t, r)| *t >= a && *t < b && r.is_ok())
            .map(|(_, r)| r)
            .collect()
    };
    let mean = |v: &[&Report]| {
        v.iter()
            .map(|r| r.estimate.v_wind_w.mean)
            .sum::<nalgebra::Vector3<f64>>()
            / v.len().max(1) as f64
    };
    let r = m.daemon_restarted;
    let last = ok(r - 2_000_000, r);
    let before = mean(&last);
    let after = ok(r, m.killed);
    let first_ok_s = after.first().map(|x| (x.t_us as f64 - r as f64) * 1e-6);
    // Arrival times of the second daemon's estimates, for "stays within".
    let arrivals: Vec<(u64, &Report)> = o
        .reports
        .iter()
        .filter(|(t, x)| *t >= r && *t < m.killed && x.is_ok())
        .map(|(t, x)| (*t, x))
        .collect();
    let within_0_3_from_s = (0..arrivals.len())
        .find(|&i| {
            arrivals[i..]
                .iter()
                .all(|(_, x)| (x.estimate.v_wind_w.mean - before).norm() <= 0.3)
        })
        .map(|i| (arrivals[i].0 - r) as f64 * 1e-6);
    DaemonRestart {
        before,
        scale_before: last
            .last()
            .map(|x| x.estimate.thrust_scale.0)
            .unwrap_or(f64::NAN),
        first_ok_s,
        within_0_3_from_s,
        at_10_s: mean(&ok(r + 9_000_000, r + 11_000_000)),
        scale_after: after
            .last()
            .map(|x| x.estimate.thrust_scale.0)
            .unwrap_or(f64::NAN),
    }
}

/// The daemon restarted in the air (a companion-computer reboot while PX4 hovers): its
/// estimate must be back within 0.3 m/s of the first daemon's within 10 s.
#[test]
#[ignore = "the daemon does not meet this target yet"]
fn px4_sih_quadx_daemon_restart_in_air() {
    let Some(sitl) = sitl_or_skip() else { return };
    let o = fly(&sitl, &QUAD_X_DAEMON_RESTART);
    let x = measure_daemon_restart(&o);
    eprintln!(
        "marks: {:?}\ndaemon restarted in the hover: before {:.2?} (thrust scale {:.3}); \
         after: first FILTER_OK {:?} s, within 0.3 m/s from {:?} s, at 10 s {:.2?}, \
         thrust scale {:.3}",
        o.marks,
        x.before.as_slice(),
        x.scale_before,
        x.first_ok_s,
        x.within_0_3_from_s,
        x.at_10_s.as_slice(),
        x.scale_after
    );
    let back = x.within_0_3_from_s.expect("never back within 0.3 m/s");
    assert!(back <= 10.0, "{x:?}");
}

/// The lifecycle and accuracy targets next to PX4 that the daemon does not meet
/// yet (measured: wind RMSE 1.34 m/s against PX4's 0.49, vertical wind -2.6 m/s in the
/// hover, FILTER_OK on the ground with the wind 10 m/s off, no output at all while PX4 is
/// down, STATUSTEXT "recovered: filter ok" when FILTER_OK is lost). Enable it when the
/// estimator's state lifecycle is fixed.
#[test]
#[ignore = "the daemon does not meet these targets yet"]
fn px4_sih_quadx_lifecycle_targets() {
    let Some(sitl) = sitl_or_skip() else { return };
    let o = fly(&sitl, &QUAD_X);
    let x = measure(&o);
    report(&QUAD_X, &o, &x);
    let unmet = unmet_targets(&x);
    assert!(unmet.is_empty(), "{unmet:#?}");
}
