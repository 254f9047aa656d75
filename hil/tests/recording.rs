//! Fast-mode recording of a short hil flight, read back with `whiskerd::record`: exact
//! message counts (against the mock autopilot's own counters), stream rates from the
//! record times, field values against the simulator's truth, sequence numbers,
//! determinism.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use hil::autopilot::ids;
use hil::recording::{record_flight, FastRecorder, RecordingOptions, DAEMON_COMPONENT};
use hil::scenario::Scenario;
use hil::sim::{Sim, StepOutput};
use hil::whisker::WhiskerTruth;
use mavlink::Message;
use whiskerd::dialect::{
    MavCmd, MavFrame, MavMessage, MavResult, WHISKER_RAW_ID, WHISKER_SIM_TRUTH_ID,
};
use whiskerd::record::{Record, TlogReader, TlogWriter, WriterOptions};

const SCENARIO: &str = "name = \"rec\"\ntruth_vehicle = \"hil/vehicles/hexa_guarded.toml\"\nconfig = \"config/hexarotor.toml\"\nseed = 5\n\
[trajectory]\naltitude = 1.5\n[[trajectory.execute]]\nkind = \"hover\"\nposition = [0.0, 0.0]\nduration = 20.0\n";

/// Simulated seconds recorded.
const T_END: f64 = 3.0;

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-recording-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Flight {
    records: Vec<Record>,
    steps: Vec<StepOutput>,
    readings: Vec<Vec<WhiskerTruth>>,
    counts: BTreeMap<u32, u64>,
    sent_by_autopilot: std::collections::HashMap<u32, u64>,
    opts: RecordingOptions,
}

fn fly_and_read(dir: &std::path::Path) -> Flight {
    let scenario = Scenario::from_toml_str(SCENARIO, "rec.toml").unwrap();
    let mut sim = Sim::new(&scenario, &truth(), None).unwrap();
    let opts = RecordingOptions::for_scenario(&scenario);
    let path = dir.join("flight.tlog");
    let w = TlogWriter::create(&path, WriterOptions::default()).unwrap();
    let mut rec = FastRecorder::new(w, opts.clone());
    let (mut steps, mut readings) = (Vec::new(), Vec::new());
    while sim.time() < T_END - 0.5 * sim.dt() {
        let s = sim.step();
        rec.record_step(&sim, &s).unwrap();
        steps.push(s);
        readings.push(sim.whisker_readings().to_vec());
    }
    let counts = rec.counts().clone();
    let sent_by_autopilot = rec.autopilot().counters().sent.clone();
    let summary = rec.finish().unwrap();
    let mut r = TlogReader::open(&path).unwrap();
    let records: Vec<Record> = r.by_ref().collect::<Result<_, _>>().unwrap();
    assert!(r.stats().is_clean(), "{:?}", r.stats());
    assert_eq!(records.len() as u64, summary.records);
    Flight {
        records,
        steps,
        readings,
        counts,
        sent_by_autopilot,
        opts,
    }
}

fn of(f: &Flight, id: u32) -> Vec<&Record> {
    f.records
        .iter()
        .filter(|r| r.message.message_id() == id)
        .collect()
}

/// Intervals between consecutive record times [µs] of message `id` (from `skip` on).
fn intervals(f: &Flight, id: u32, skip: usize) -> Vec<u64> {
    let t: Vec<u64> = of(f, id).iter().map(|r| r.timestamp_us).collect();
    t.windows(2).skip(skip).map(|w| w[1] - w[0]).collect()
}

#[test]
fn short_hover_recording_reads_back_exactly() {
    let dir = tmp("hover");
    let f = fly_and_read(&dir);
    let epoch = f.opts.epoch_us;
    let n_steps = f.steps.len();
    assert_eq!(n_steps, 3000);

    // Every message written is read back, and the autopilot's share is exactly what its
    // core produced (the recorder drops nothing).
    let mut read: BTreeMap<u32, u64> = BTreeMap::new();
    for r in &f.records {
        *read.entry(r.message.message_id()).or_default() += 1;
    }
    assert_eq!(read, f.counts);
    for (id, n) in &f.sent_by_autopilot {
        assert_eq!(read.get(id).copied().unwrap_or(0), *n, "message {id}");
    }

    // The daemon's requests: six SET_MESSAGE_INTERVAL for PX4, each ACCEPTED, right
    // after the first HEARTBEAT (the first step, t = 1 ms).
    let cmds = of(&f, 76);
    assert_eq!(cmds.len(), 6);
    let acks = of(&f, ids::COMMAND_ACK);
    assert_eq!(acks.len(), 6);
    for (c, a) in cmds.iter().zip(&acks) {
        assert_eq!(c.header.component_id, DAEMON_COMPONENT);
        assert_eq!(c.timestamp_us, epoch + 1_000);
        let (MavMessage::COMMAND_LONG(c), MavMessage::COMMAND_ACK(a)) = (&c.message, &a.message)
        else {
            panic!()
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(a.target_component, DAEMON_COMPONENT);
    }

    // Rates, on the 1 kHz step grid. The autopilot's streams start at its first poll
    // (t = 1 ms) and then keep to multiples of their interval. HEARTBEAT 1 Hz: at 1 ms,
    // 1 s, 2 s, 3 s.
    assert_eq!(of(&f, ids::HEARTBEAT).len(), 4);
    assert!(intervals(&f, ids::HEARTBEAT, 1)
        .iter()
        .all(|&d| d == 1_000_000));
    // PX4's own TIMESYNC requests at 10 Hz.
    assert_eq!(of(&f, ids::TIMESYNC).len(), 31);
    // The requested streams: HIGHRES_IMU at 200 Hz (5 ms), the odometry messages and the
    // motor outputs at 50 Hz (20 ms). The first two intervals are PX4's onboard default
    // rate and the switch to the requested one (due at once, t = 2 ms); ODOMETRY and
    // HIGHRES_IMU carry only new samples.
    for (id, period_us, expected) in [
        (ids::HIGHRES_IMU, 5_000u64, 600usize),
        (ids::ODOMETRY, 20_000, 150),
        (ids::ATTITUDE_QUATERNION, 20_000, 150),
        (ids::LOCAL_POSITION_NED, 20_000, 150),
        (ids::SERVO_OUTPUT_RAW, 20_000, 150),
        (ids::ACTUATOR_OUTPUT_STATUS, 20_000, 150),
    ] {
        let iv = intervals(&f, id, 2);
        assert!(
            iv.iter().all(|&d| d == period_us),
            "message {id}: intervals {iv:?}"
        );
        let n = of(&f, id).len();
        assert!(
            (expected..=expected + 1).contains(&n),
            "message {id}: {n} in {T_END} s"
        );
    }
    // Truth at 50 Hz; whisker readings at 50 Hz per sensor, four sensors per cycle.
    assert!(intervals(&f, WHISKER_SIM_TRUTH_ID, 1)
        .iter()
        .all(|&d| d == 20_000));
    let raw = of(&f, WHISKER_RAW_ID);
    let cycles = f.steps.iter().filter(|s| s.whiskers_due).count();
    assert_eq!(cycles, 150);
    assert_eq!(raw.len(), 4 * cycles);

    // Field values against the simulator, exactly (as f32).
    let step_at = |record_us: u64| -> usize {
        let k = ((record_us - epoch) / 1_000) as usize;
        assert_eq!(
            epoch + (f.steps[k - 1].truth.t * 1e6).round() as u64,
            record_us
        );
        k - 1
    };
    for chunk in raw.chunks(4) {
        let k = step_at(chunk[0].timestamp_us);
        assert!(f.steps[k].whiskers_due);
        for (r, truth) in chunk.iter().zip(&f.readings[k]) {
            let MavMessage::WHISKER_RAW(w) = &r.message else {
                panic!()
            };
            // The daemon's clock is the record timeline.
            assert_eq!(r.timestamp_us, w.time_usec);
            assert_eq!(r.header.component_id, DAEMON_COMPONENT);
            assert_eq!(w.sensor_id, truth.id);
            assert_eq!(
                [w.bx, w.by, w.bz],
                [
                    truth.b_chip_ut.x as f32,
                    truth.b_chip_ut.y as f32,
                    truth.b_chip_ut.z as f32
                ]
            );
            // A magnet a few mm from the chip: a field of the order of mT.
            assert!(w.bz.abs() > 1000.0, "bz {}", w.bz);
            assert!(w.temperature.is_nan());
        }
        let ids: Vec<u8> = chunk
            .iter()
            .map(|r| match &r.message {
                MavMessage::WHISKER_RAW(w) => w.sensor_id,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(ids, vec![0, 1, 2, 3]);
    }
    for r in of(&f, WHISKER_SIM_TRUTH_ID) {
        let MavMessage::WHISKER_SIM_TRUTH(m) = &r.message else {
            panic!()
        };
        let tr = &f.steps[step_at(r.timestamp_us)].truth;
        assert_eq!(r.timestamp_us, epoch + m.time_usec);
        assert_eq!(
            [m.x, m.y, m.z, m.vx, m.vy, m.vz],
            [tr.p_w.x, tr.p_w.y, tr.p_w.z, tr.v_w.x, tr.v_w.y, tr.v_w.z].map(|v| v as f32)
        );
        assert_eq!(
            [m.wind_n, m.wind_e, m.wind_d, m.f_drag_n, m.f_touch_n],
            [
                tr.v_wind_w.x,
                tr.v_wind_w.y,
                tr.v_wind_w.z,
                tr.f_drag_w.x,
                tr.f_touch_w.x
            ]
            .map(|v| v as f32)
        );
        assert_eq!(m.thrust_total, tr.thrust_total as f32);
    }
    // Odometry agrees with the truth within its noise and latency (5 cm), attitude is a
    // unit quaternion; PX4 sends ODOMETRY velocity in body FRD.
    for r in of(&f, ids::ODOMETRY) {
        let MavMessage::ODOMETRY(o) = &r.message else {
            panic!()
        };
        let tr = &f.steps[step_at(r.timestamp_us)].truth;
        let dp = ((f64::from(o.x) - tr.p_w.x).powi(2)
            + (f64::from(o.y) - tr.p_w.y).powi(2)
            + (f64::from(o.z) - tr.p_w.z).powi(2))
        .sqrt();
        assert!(dp < 0.05, "odometry {dp} m from truth at {}", tr.t);
        let qn: f32 = o.q.iter().map(|c| c * c).sum();
        assert!((qn - 1.0).abs() < 1e-5);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
    }
    // The IMU measures specific force: −g along body z when level (on the ground and in
    // hover) within bias and noise (0.5 m/s²).
    for r in of(&f, ids::HIGHRES_IMU) {
        let MavMessage::HIGHRES_IMU(m) = &r.message else {
            panic!()
        };
        let tr = &f.steps[step_at(r.timestamp_us)].truth;
        let expect = tr.specific_force_b.z;
        assert!(
            (f64::from(m.zacc) - expect).abs() < 0.5,
            "zacc {} vs truth {expect} at {}",
            m.zacc,
            tr.t
        );
        assert!((f64::from(m.zacc) + 9.81).abs() < 3.0, "zacc {}", m.zacc);
    }
    // SERVO_OUTPUT_RAW: the PWM the motors got, by output channel, channels 7.. unused.
    for r in of(&f, ids::SERVO_OUTPUT_RAW) {
        let MavMessage::SERVO_OUTPUT_RAW(s) = &r.message else {
            panic!()
        };
        let m = &f.steps[step_at(r.timestamp_us)].motors;
        let pwm = [
            s.servo1_raw,
            s.servo2_raw,
            s.servo3_raw,
            s.servo4_raw,
            s.servo5_raw,
            s.servo6_raw,
        ];
        for i in 0..m.n_rotors {
            assert_eq!(pwm[m.channel[i] as usize - 1], m.pwm[i]);
        }
        assert_eq!((s.servo7_raw, s.servo16_raw), (0, 0));
    }

    // Sequence numbers count up by one (mod 256) per component.
    let mut last: BTreeMap<u8, u8> = BTreeMap::new();
    for r in &f.records {
        if let Some(prev) = last.insert(r.header.component_id, r.header.sequence) {
            assert_eq!(r.header.sequence, prev.wrapping_add(1));
        }
        assert_eq!(r.header.system_id, 1);
    }
    assert_eq!(last.len(), 2);
    // Record times never go backwards.
    assert!(f
        .records
        .windows(2)
        .all(|w| w[0].timestamp_us <= w[1].timestamp_us));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn same_seed_same_bytes() {
    let dir = tmp("determinism");
    let scenario = Scenario::from_toml_str(SCENARIO, "rec.toml").unwrap();
    let mut files = Vec::new();
    for k in 0..2 {
        let mut sim = Sim::new(&scenario, &truth(), None).unwrap();
        let path = dir.join(format!("r{k}.tlog"));
        let w = TlogWriter::create(&path, WriterOptions::default()).unwrap();
        let (s, counts) = record_flight(
            &mut sim,
            w,
            RecordingOptions::for_scenario(&scenario),
            Some(1.0),
        )
        .unwrap();
        assert_eq!(counts.values().sum::<u64>(), s.records);
        files.push(std::fs::read(&path).unwrap());
    }
    assert!(files[0].len() > 10_000);
    assert!(files[0] == files[1], "two recordings of one seed differ");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[path = "../../tests/gcs/pytest.rs"]
mod pytest;

#[test]
fn pymavlink_decodes_a_hil_recording() {
    if !pytest::available() {
        return;
    }
    let dir = tmp("pymavlink");
    let scenario = Scenario::from_toml_str(SCENARIO, "rec.toml").unwrap();
    let mut sim = Sim::new(&scenario, &truth(), None).unwrap();
    let path = dir.join("hil.tlog");
    let opts = RecordingOptions::for_scenario(&scenario);
    let epoch = opts.epoch_us;
    let w = TlogWriter::create(&path, WriterOptions::default()).unwrap();
    let (_, counts) = record_flight(&mut sim, w, opts, Some(2.0)).unwrap();
    // Counts by message name, as pymavlink names them.
    let by_name: BTreeMap<&str, u64> = counts
        .iter()
        .map(|(id, n)| {
            let name = MavMessage::default_message_from_id(*id)
                .unwrap()
                .message_name();
            (name, *n)
        })
        .collect();
    let json = format!(
        "{{{}}}",
        by_name
            .iter()
            .map(|(k, v)| format!("\"{k}\": {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let counts_file = dir.join("counts.json");
    std::fs::write(&counts_file, json).unwrap();
    let epoch_s = epoch.to_string();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    pytest::run(
        root,
        "tests/gcs/test_hil_tlog.py",
        &[
            ("WHISKERD_HIL_TLOG", path.as_os_str()),
            ("WHISKERD_HIL_COUNTS", counts_file.as_os_str()),
            ("WHISKERD_HIL_EPOCH_US", OsStr::new(&epoch_s)),
        ],
        1,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
