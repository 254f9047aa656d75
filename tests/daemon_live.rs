//! The daemon against the mock autopilot, over UDP loopback, in real time (issue 5):
//! PX4 profile with the whisker bridge out of process (WHISKER_RAW from component 158),
//! ArduPilot profile with the emulated I2C bus read in process by the daemon's sampler.
//!
//! The scenario (`hil/scenarios/daemon_check.toml`, 29 s): 3 s on the ground (the daemon
//! zeroes the whiskers), hover, 3.6 m/s of blower wind from t = 10 s, a 3.5 N pull ramped
//! in over t = 18-20 s. Each run checks: streams were
//! requested and acknowledged, the daemon's HEARTBEAT identity, the outputs the mock
//! received (rates, contents), the estimates against the truth per phase, the contact
//! STATUSTEXT, and that `replay` of the daemon's recording reproduces every
//! AIRFLOW_ESTIMATE it published, bit for bit.

use std::path::PathBuf;
use std::time::Duration;

use hil::autopilot::{ProfileKind, Received};
use hil::demo::{prepare, Demo, DemoOptions};
use nalgebra::Vector3;
use whiskerd::config::WhiskerSource;
use whiskerd::daemon::{run, RunSummary};
use whiskerd::dialect::{self as d, MavMessage};
use whiskerd::pipeline::{health, Report};
use whiskerd::replay::{self, ReplayRun};

/// Simulated seconds flown.
const FLIGHT_S: f64 = 29.0;

/// The flights run one at a time: each is a real-time simulation plus the daemon, and on
/// a 2-core CI machine two at once starve each other's 200 Hz streams.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Outcome {
    reports: Vec<Report>,
    summary: RunSummary,
    received: Vec<Received>,
    replayed: ReplayRun,
    mock_system_id: u8,
    latency: Option<replay::Latency>,
    /// The output of `whiskerd replay` on the recording.
    replay_text: String,
    /// Reorder window and output period of the configuration [µs].
    window_us: u64,
    period_us: u64,
}

fn fly(profile: ProfileKind, source: WhiskerSource, tag: &str) -> Outcome {
    let dir = std::env::temp_dir().join(format!("whiskerd-live-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut opts = DemoOptions::new(root().join("hil/scenarios/daemon_check.toml"));
    opts.profile = profile;
    opts.whiskers = source;
    opts.record_dir = Some(dir.clone());
    let Demo {
        mock,
        config: cfg,
        context: mut ctx,
        ..
    } = prepare(&opts).unwrap();
    ctx.status_period = None;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    ctx.estimates = Some(tx);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let flight = Duration::from_secs_f64(FLIGHT_S);
    let summary = rt
        .block_on(run(cfg.clone(), ctx, async move {
            tokio::time::sleep(flight).await;
        }))
        .unwrap();
    let mock_system_id = mock.system_id();
    let received = mock.received();
    mock.stop();
    let mut reports = Vec::new();
    while let Ok(r) = rx.try_recv() {
        reports.push(r);
    }
    let records = replay::read_files(&summary.recording).unwrap();
    // Record stamps never decrease (as in the tlogs ground stations write).
    for w in records.windows(2) {
        assert!(
            w[0].timestamp_us <= w[1].timestamp_us,
            "record stamps go back"
        );
    }
    let replayed = replay::run_records(&cfg, &[[0.0; 2]; 4], &records).unwrap();
    let latency = replay::whisker_latency(&records, cfg.daemon.component_id);
    // What `whiskerd replay` prints for this recording of a live run.
    let replay_text = replay::command(
        &cfg,
        &[[0.0; 2]; 4],
        &summary.recording,
        &replay::ReplayOptions {
            out: Some(dir.join("replay.tlog")),
            ..Default::default()
        },
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    Outcome {
        reports,
        summary,
        received,
        replayed,
        mock_system_id,
        latency,
        replay_text,
        window_us: (cfg.daemon.reorder_window_ms * 1e3) as u64,
        period_us: (1e6 / cfg.daemon.output_rate_hz) as u64,
    }
}

/// Max error norm over the horizontal (x, y) components of estimate vs truth for reports
/// in the sim-time window [a, b] s, with the number of reports compared.
fn phase_errors(o: &Outcome, a: f64, b: f64) -> PhaseErrors {
    let truth = &o.replayed.truth;
    let mut e = PhaseErrors::default();
    for r in o.reports.iter().filter(|r| r.is_ok()) {
        let i = truth.partition_point(|t| t.t_us <= r.t_us);
        if i == 0 || i >= truth.len() {
            continue;
        }
        let t = &truth[i - 1];
        let sim_s = t.sim_time_us as f64 * 1e-6;
        if sim_s < a || sim_s > b {
            continue;
        }
        let est = &r.estimate;
        e.n += 1;
        e.wind = e.wind.max((est.v_wind_w.mean - t.v_wind_w).norm());
        e.touch = e.touch.max((est.f_touch_w.mean - t.f_touch_w).xy().norm());
        e.touch_z = e.touch_z.max((est.f_touch_w.mean.z - t.f_touch_w.z).abs());
        e.drag = e.drag.max((est.f_drag_w.mean - t.f_drag_w).norm());
        e.wind_mean_err += (est.v_wind_w.mean - t.v_wind_w) / 1.0;
        e.touch_mean_err += est.f_touch_w.mean - t.f_touch_w;
        e.drag_mean_err += est.f_drag_w.mean - t.f_drag_w;
        e.wind_truth = t.v_wind_w;
        e.touch_truth = t.f_touch_w;
    }
    if e.n > 0 {
        let n = e.n as f64;
        e.wind_mean_err /= n;
        e.touch_mean_err /= n;
        e.drag_mean_err /= n;
    }
    e
}

#[derive(Debug, Default)]
struct PhaseErrors {
    n: usize,
    wind: f64,
    /// Horizontal.
    touch: f64,
    touch_z: f64,
    drag: f64,
    wind_truth: Vector3<f64>,
    touch_truth: Vector3<f64>,
    wind_mean_err: Vector3<f64>,
    touch_mean_err: Vector3<f64>,
    drag_mean_err: Vector3<f64>,
}

fn received_of(o: &Outcome, id: u32) -> Vec<&Received> {
    use mavlink_core::Message;
    o.received
        .iter()
        .filter(|r| r.message.message_id() == id)
        .collect()
}

fn statustexts(o: &Outcome) -> Vec<String> {
    statustexts_of(&o.received)
}

fn statustexts_of(received: &[Received]) -> Vec<String> {
    received
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::STATUSTEXT(s) => {
                let b: &[u8] = &s.text[..];
                let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                Some(String::from_utf8_lossy(&b[..end]).into_owned())
            }
            _ => None,
        })
        .collect()
}

fn check(o: &Outcome) {
    // Identity: our HEARTBEAT as an onboard controller, component 191, the autopilot's
    // system id, about 1 Hz.
    let hb: Vec<_> = o
        .received
        .iter()
        .filter(|r| matches!(r.message, MavMessage::HEARTBEAT(_)))
        .collect();
    assert!(
        hb.len() >= (FLIGHT_S as usize) - 3,
        "{} heartbeats",
        hb.len()
    );
    for r in &hb {
        assert_eq!(r.header.component_id, 191);
        assert_eq!(r.header.system_id, u32::from(o.mock_system_id));
        let MavMessage::HEARTBEAT(h) = &r.message else {
            unreachable!()
        };
        assert_eq!(h.mavtype, d::MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    }
    // Streams were requested.
    let cmds = received_of(o, 76); // COMMAND_LONG
    assert!(
        cmds.iter()
            .any(|r| matches!(&r.message, MavMessage::COMMAND_LONG(c)
            if c.command == d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)),
        "no SET_MESSAGE_INTERVAL"
    );
    // Outputs at 10 Hz on the event timeline.
    let n_est = received_of(o, d::AIRFLOW_ESTIMATE_ID).len() as f64;
    let n_wind = received_of(o, 231).len() as f64; // WIND_COV
    assert!(
        n_est > 8.0 * (FLIGHT_S - 4.0),
        "{n_est} AIRFLOW_ESTIMATE in {FLIGHT_S} s"
    );
    assert!(
        n_wind > 8.0 * (FLIGHT_S - 5.0),
        "{n_wind} WIND_COV in {FLIGHT_S} s"
    );
    for r in received_of(o, 250) {
        let MavMessage::DEBUG_VECT(v) = &r.message else {
            unreachable!()
        };
        let name: &[u8] = &v.name[..];
        assert!(
            [&b"F_TOUCH"[..], b"F_DRAG", b"V_AIR"]
                .iter()
                .any(|n| name.starts_with(n)),
            "DEBUG_VECT {:?}",
            String::from_utf8_lossy(name)
        );
    }
    assert_eq!(o.summary.link.rx_crc_errors, 0);
    assert_eq!(o.summary.link.events_dropped, 0);

    // Estimates vs truth, by phase (sim time). Tolerances: the max error norm over every
    // 10 Hz estimate in the window; the truth has turbulence (10 %) the filter smooths.
    let hover = phase_errors(o, 8.0, 10.0);
    let wind = phase_errors(o, 15.0, 18.0);
    let pull = phase_errors(o, 23.0, FLIGHT_S - 1.0);
    eprintln!("hover {hover:?}\nwind {wind:?}\npull {pull:?}");
    assert!(hover.n >= 15 && wind.n >= 25 && pull.n >= 30);
    // Horizontal wind (what WIND_COV users steer by) and horizontal touch are checked
    // tightly. Vertical: the issue-7 thrust-scale state removes the 10 % thrust-curve
    // error (~1.2 N of downward "touch" without it), and the wash model with the on-ground
    // whisker zero the guard whiskers' ~1 m/s of vertical wind. Measured (both flights):
    // mean vertical wind error −0.11 … −0.21 m/s, max vertical touch error ≤ 0.11 N.
    assert_eq!(
        o.summary.pipeline.ground_zeros, 1,
        "whiskers not zeroed on the ground"
    );
    let xy = |v: &Vector3<f64>| v.xy().norm();
    assert!(xy(&hover.wind_mean_err) < 0.5, "hover {hover:?}");
    assert!(hover.touch < 0.5, "hover {hover:?}");
    assert!(wind.wind_truth.norm() > 3.0, "blowers off? {wind:?}");
    assert!(xy(&wind.wind_mean_err) < 0.6, "wind {wind:?}");
    assert!(wind.touch < 0.8, "wind {wind:?}");
    assert!(xy(&wind.drag_mean_err) < 0.45, "wind drag {wind:?}");
    assert!(pull.touch_truth.norm() > 3.4, "no pull? {pull:?}");
    assert!(xy(&pull.wind_mean_err) < 0.6, "pull {pull:?}");
    assert!(pull.touch < 0.9, "pull {pull:?}");
    for p in [&hover, &wind, &pull] {
        assert!(p.wind_mean_err.z.abs() < 0.4, "{p:?}");
        assert!(p.touch_z < 0.4, "{p:?}");
    }

    // Contact reported once the pull passes the 2 N threshold.
    let texts = statustexts(o);
    assert!(
        texts.iter().any(|t| t.contains("contact detected")),
        "STATUSTEXTs: {texts:?}"
    );
    let contact = o
        .reports
        .iter()
        .rev()
        .take(10)
        .all(|r| r.health & health::CONTACT != 0);
    assert!(contact, "CONTACT bit not set at the end");

    // Whisker sample -> published estimate latency (from the recording), bounded by the
    // configuration: the first estimate at or after a sample is at most one output
    // period later, and goes out once the reorder window has passed its time (plus the
    // next input's arrival and the send).
    let l = o.latency.expect("no whisker latency from the recording");
    eprint!("{}", replay::format_latency(&l));
    let (w, p) = (o.window_us, o.period_us);
    assert!(l.n as f64 > 45.0 * (FLIGHT_S - 6.0), "{l:?}");
    assert!(l.min_us + 5_000 >= w, "{l:?}");
    assert!(l.p50_us >= w && l.p50_us <= w + p, "{l:?}");
    // The tail also holds the machine's scheduling (two daemons' worth of threads, a test
    // harness and other builds on a 2-core CI machine add up to ~0.1 s); the latency
    // target itself is measured by the daemon benchmark, not here.
    assert!(l.p99_us <= w + p + 200_000, "{l:?}");
    assert!(
        o.replay_text.contains(&replay::format_latency(&l)),
        "`whiskerd replay` does not print the latency:\n{}",
        o.replay_text
    );

    // Replay reproduces every AIRFLOW_ESTIMATE the daemon published, exactly.
    let recorded = &o.replayed.recorded_estimates;
    let replayed = o.replayed.estimate_messages();
    assert!(recorded.len() as f64 > 8.0 * (FLIGHT_S - 4.0));
    let mut matched = 0;
    for m in recorded {
        let r = replayed
            .iter()
            .find(|x| x.time_usec == m.time_usec)
            .unwrap_or_else(|| panic!("no replayed estimate at {}", m.time_usec));
        // Byte-exact (NaN fields of estimates before initialization compare unequal).
        let bytes = |x: &d::AIRFLOW_ESTIMATE_DATA| {
            whiskerd::link::framing::encode_v2(
                mavlink_core::MavHeader::default(),
                &MavMessage::AIRFLOW_ESTIMATE(x.clone()),
            )
        };
        assert_eq!(
            bytes(r),
            bytes(m),
            "replay differs at {}: {r:?} vs {m:?}",
            m.time_usec
        );
        matched += 1;
    }
    assert_eq!(matched, recorded.len());
}

#[test]
fn px4_with_whisker_bridge() {
    let _one = serial();
    let o = fly(ProfileKind::Px4, WhiskerSource::Mavlink, "px4");
    check(&o);
    assert!(o.summary.frontend.inputs > 0);
}

#[test]
fn ardupilot_with_in_process_i2c() {
    let _one = serial();
    let o = fly(ProfileKind::ArduPilot, WhiskerSource::I2c, "ardupilot");
    check(&o);
    // 50 Hz sampling in process.
    assert!(
        o.summary.whisker_cycles as f64 > 45.0 * FLIGHT_S,
        "{} whisker cycles",
        o.summary.whisker_cycles
    );
}

#[test]
fn stopped_odometry_sets_health_flags_and_recovers() {
    let _one = serial();
    let mut opts = DemoOptions::new(root().join("hil/scenarios/hover.toml"));
    opts.whiskers = WhiskerSource::Mavlink;
    let Demo {
        mock,
        config,
        context: mut ctx,
        ..
    } = prepare(&opts).unwrap();
    ctx.status_period = None;
    let clock = ctx.clock;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    ctx.estimates = Some(tx);
    // Every odometry source of the PX4 profile: ODOMETRY, ATTITUDE_QUATERNION,
    // LOCAL_POSITION_NED.
    let odometry_ids = [331u32, 31, 32];
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut marks = (0u64, 0u64);
    let script = async {
        tokio::time::sleep(Duration::from_secs(9)).await;
        marks.0 = clock.now_us();
        for id in odometry_ids {
            mock.stop_stream(id).unwrap();
        }
        tokio::time::sleep(Duration::from_secs(3)).await;
        marks.1 = clock.now_us();
        for id in odometry_ids {
            mock.resume_stream(id).unwrap();
        }
        tokio::time::sleep(Duration::from_secs(4)).await;
    };
    rt.block_on(run(config, ctx, script)).unwrap();
    let (stop_us, resume_us) = marks;
    let texts: Vec<String> = statustexts_of(&mock.received());
    mock.stop();
    let mut reports = Vec::new();
    while let Ok(r) = rx.try_recv() {
        reports.push(r);
    }
    let before: Vec<_> = reports
        .iter()
        .filter(|r| r.t_us + 500_000 < stop_us && r.t_us + 2_000_000 > stop_us)
        .collect();
    let during: Vec<_> = reports
        .iter()
        // Estimate times are sample times: odometry sent just after the resume carries a
        // sample time up to its latency before `resume_us`, so the window ends 200 ms early.
        .filter(|r| r.t_us > stop_us + 800_000 && r.t_us + 200_000 < resume_us)
        .collect();
    let after: Vec<_> = reports
        .iter()
        .filter(|r| r.t_us > resume_us + 1_500_000)
        .collect();
    assert!(before.len() >= 10 && during.len() >= 15 && after.len() >= 15);
    assert!(
        before.iter().all(|r| r.is_ok()),
        "{:?}",
        before
            .iter()
            .map(|r| health::describe(r.health))
            .collect::<Vec<_>>()
    );
    for r in &during {
        assert!(r.health & health::ODOMETRY_STALE != 0, "{:b}", r.health);
        assert!(!r.is_ok(), "{:b}", r.health);
    }
    for r in &after {
        assert!(
            r.is_ok() && r.health & health::ODOMETRY_STALE == 0,
            "{:b}",
            r.health
        );
    }
    // The reset comes with the first odometry after the resume, whose sample time (the
    // estimate's time) may precede `resume_us` by the odometry latency and the mock's
    // step: as for `during`, 200 ms of slack.
    let resets: Vec<i64> = reports
        .iter()
        .filter(|r| r.health & health::RESET != 0)
        .map(|r| r.t_us as i64 - resume_us as i64)
        .collect();
    assert!(
        resets.iter().any(|&dt| dt > -200_000),
        "no RESET after recovery (RESET estimates at {resets:?} µs from the resume)"
    );
    assert!(
        texts.iter().any(|t| t.contains("odometry stale")),
        "STATUSTEXTs: {texts:?}"
    );
    assert!(
        texts.iter().any(|t| t.contains("recovered")),
        "STATUSTEXTs: {texts:?}"
    );
}

/// The stream watchdog (`link::streams`): the autopilot forgets every requested interval
/// without rebooting (its HEARTBEAT goes on, its clock does not restart), as when PX4
/// restarts a MAVLink instance; the daemon notices the silent streams and re-requests
/// them, once each. Then one stream stays silent although its requests are acknowledged
/// (a dead source): re-requested with back-off (1.5 s, then 3 s), counted.
#[test]
fn watchdog_rerequests_streams_the_autopilot_forgot() {
    use whiskerd::link::streams::msg_id;
    let _one = serial();
    let mut opts = DemoOptions::new(root().join("hil/scenarios/hover.toml"));
    opts.profile = ProfileKind::ArduPilot; // SRx = 0: nothing flows unless requested
    opts.whiskers = WhiskerSource::Mavlink;
    let Demo {
        mock,
        config,
        context: mut ctx,
        ..
    } = prepare(&opts).unwrap();
    ctx.status_period = None;
    let clock = ctx.clock;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    ctx.estimates = Some(tx);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let requested = [
        msg_id::ATTITUDE,
        msg_id::LOCAL_POSITION_NED,
        msg_id::SCALED_IMU,
        msg_id::SERVO_OUTPUT_RAW,
    ];
    let mut marks = (0.0, 0.0, 0u64);
    let script = async {
        tokio::time::sleep(Duration::from_secs(5)).await;
        marks.0 = mock.forget_intervals().unwrap();
        tokio::time::sleep(Duration::from_secs(4)).await;
        marks.2 = clock.now_us();
        marks.1 = mock.stop_stream(msg_id::SCALED_IMU).unwrap();
        tokio::time::sleep(Duration::from_secs(6)).await;
    };
    let summary = rt.block_on(run(config, ctx, script)).unwrap();
    let (forgot_t, muted_t, muted_us) = marks;
    let received = mock.received();
    mock.stop();
    let mut reports = Vec::new();
    while let Ok(r) = rx.try_recv() {
        reports.push(r);
    }
    // SET_MESSAGE_INTERVAL requests by stream, in simulation time.
    let requests = |id: u32, from: f64, to: f64| -> Vec<f64> {
        received
            .iter()
            .filter(|r| r.t >= from && r.t < to)
            .filter_map(|r| match &r.message {
                MavMessage::COMMAND_LONG(c)
                    if c.command == d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                        && c.param1 as u32 == id =>
                {
                    Some(r.t)
                }
                _ => None,
            })
            .collect()
    };
    for id in requested {
        // Requested once at the start, acknowledged, flowing.
        assert_eq!(requests(id, 0.0, forgot_t).len(), 1, "stream {id}");
        // Forgotten: re-requested once, 1 s (the stopped-stream timeout) to 2 s later
        // (one re-request per 100 ms poll, HEARTBEAT heard since), and flowing again.
        let again = requests(id, forgot_t, muted_t);
        assert_eq!(again.len(), 1, "stream {id}: {again:?}");
        let dt = again[0] - forgot_t;
        assert!(
            (0.95..2.0).contains(&dt),
            "stream {id} re-requested after {dt} s"
        );
    }
    // Muted (acknowledged but silent): re-requested with back-off.
    let imu = requests(msg_id::SCALED_IMU, muted_t, f64::MAX);
    assert_eq!(imu.len(), 3, "{imu:?}");
    let (g1, g2) = (imu[1] - imu[0], imu[2] - imu[1]);
    assert!(
        (1.3..1.8).contains(&g1) && (2.8..3.3).contains(&g2),
        "{imu:?}"
    );
    for id in [msg_id::ATTITUDE, msg_id::SERVO_OUTPUT_RAW] {
        assert!(requests(id, muted_t, f64::MAX).is_empty(), "stream {id}");
    }
    assert_eq!(summary.link.stream_stops, 5);
    assert_eq!(summary.link.stream_rerequests, 4 + 3);
    // The estimates came back after the forgetting and stay OK with the IMU muted (the
    // filter does not use it); the IMU_STALE flag says it is missing.
    let ok_before_mute = reports
        .iter()
        .filter(|r| r.t_us + 500_000 < muted_us && r.t_us + 1_500_000 > muted_us)
        .collect::<Vec<_>>();
    assert!(ok_before_mute.len() >= 8);
    assert!(
        ok_before_mute.iter().all(|r| r.is_ok()),
        "not OK before the mute"
    );
    let late: Vec<_> = reports
        .iter()
        .filter(|r| r.t_us > muted_us + 2_000_000)
        .collect();
    assert!(late.len() >= 20);
    for r in late {
        assert!(r.is_ok(), "{:b}", r.health);
        assert!(r.health & health::IMU_STALE != 0, "{:b}", r.health);
    }
}

/// Every input stream of the autopilot stops for 4 s (the autopilot hangs, a cable falls
/// out) while its HEARTBEAT goes on: the daemon still publishes, on its own clock, an
/// estimate with the stale bits at least every second, the first within 1 s of the loss, none
/// flagged OK; and a replay of its recording reproduces what it published during the
/// silence (the advances are recorded as WHISKERD_TIMELINE markers).
#[test]
fn silent_autopilot_gets_stale_health_on_the_wall_clock() {
    let _one = serial();
    let dir = std::env::temp_dir().join(format!("whiskerd-live-silent-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut opts = DemoOptions::new(root().join("hil/scenarios/hover.toml"));
    opts.whiskers = WhiskerSource::None;
    opts.record_dir = Some(dir.clone());
    let Demo {
        mock,
        config,
        context: mut ctx,
        ..
    } = prepare(&opts).unwrap();
    ctx.status_period = None;
    let clock = ctx.clock;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    ctx.estimates = Some(tx);
    // Every input stream of the PX4 profile: ODOMETRY, ATTITUDE_QUATERNION,
    // LOCAL_POSITION_NED, HIGHRES_IMU, SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS.
    let inputs = [331u32, 31, 32, 105, 36, 375];
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut marks = (0u64, 0u64);
    let script = async {
        tokio::time::sleep(Duration::from_secs(9)).await;
        marks.0 = clock.now_us();
        for id in inputs {
            let _ = mock.stop_stream(id);
        }
        tokio::time::sleep(Duration::from_secs(4)).await;
        marks.1 = clock.now_us();
        for id in inputs {
            let _ = mock.resume_stream(id);
        }
        tokio::time::sleep(Duration::from_secs(3)).await;
    };
    let summary = rt.block_on(run(config.clone(), ctx, script)).unwrap();
    let (stop_us, resume_us) = marks;
    mock.stop();
    let mut reports = Vec::new();
    while let Ok(r) = rx.try_recv() {
        reports.push(r);
    }
    // Estimate times are on the arrival timeline less the reorder window during the
    // silence: they say when each went out.
    let during: Vec<&Report> = reports
        .iter()
        .filter(|r| r.t_us > stop_us && r.t_us < resume_us)
        .collect();
    let late_inputs_us = 600_000; // the odometry timeout and the last inputs' latency
    for r in during.iter().filter(|r| r.t_us > stop_us + late_inputs_us) {
        assert!(
            !r.is_ok(),
            "OK during the silence: {}",
            health::describe(r.health)
        );
    }
    let first_stale = during
        .iter()
        .find(|r| r.health & health::ODOMETRY_STALE != 0)
        .expect("no stale health during the silence");
    let after_s = (first_stale.t_us - stop_us) as f64 * 1e-6;
    eprintln!("first stale health {after_s:.2} s after the streams stopped");
    assert!(after_s <= 1.0, "stale health after {after_s:.2} s");
    let mut t = stop_us;
    for r in &during {
        assert!(
            r.t_us - t <= 1_000_000,
            "no estimate for {} s",
            (r.t_us - t) as f64 * 1e-6
        );
        t = r.t_us;
    }
    assert!(resume_us - t <= 1_000_000);
    // Back: OK again within 2 s.
    assert!(
        reports
            .iter()
            .any(|r| r.t_us > resume_us && r.t_us < resume_us + 2_000_000 && r.is_ok()),
        "not OK within 2 s of the streams' return"
    );
    // The replay of the recording gives every published estimate, the silence's included.
    let records = replay::read_files(&summary.recording).unwrap();
    let markers = records
        .iter()
        .filter(|r| matches!(r.message, MavMessage::WHISKERD_TIMELINE(_)))
        .count();
    assert!(markers >= 10, "{markers} timeline markers recorded");
    let replayed = replay::run_records(&config, &[], &records).unwrap();
    let again = replayed.reports();
    for r in &during {
        assert!(
            again.iter().any(|x| x == *r),
            "the estimate at {} is not reproduced by the replay",
            r.t_us
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
