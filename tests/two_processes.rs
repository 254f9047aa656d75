//! The deployment an integrator runs, as separate OS processes talking MAVLink 2 over UDP
//! loopback only: the autopilot with a whisker bridge (the mock PX4 of `hil live --bridge
//! --truth`, here this test binary re-executed as its ignored `mock_autopilot_process`
//! entry, so it needs no other binary) and the real `whiskerd run --config FILE`. Nothing
//! is shared in memory: the daemon learns the autopilot from its HEARTBEAT, reads the
//! bridge's WHISKER_RAW (component 158), zeroes the whiskers on the ground, and records.
//! Its recording, replayed, must reproduce what it published, and the hover estimates
//! must match the simulator's truth that the mock sent along.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use whiskerd::config::{Config, WhiskerSource};
use whiskerd::dialect::MavMessage;

/// Arguments of `hil live` for the child, unit-separator joined.
const CHILD_ARGS: &str = "WHISKERD_TEST_LIVE_ARGS";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The mock autopilot process (run by `two_processes_over_udp`, not on its own).
#[test]
#[ignore = "entry point of the mock-autopilot child process of two_processes_over_udp"]
fn mock_autopilot_process() {
    let args: Vec<String> = std::env::var(CHILD_ARGS)
        .expect("run by two_processes_over_udp")
        .split('\u{1f}')
        .map(String::from)
        .collect();
    let a = hil::autopilot::live::parse_live(&args).unwrap();
    hil::autopilot::live::run_live(&a).unwrap();
}

/// Kills a child on every exit path of the test.
struct Reap(Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn two_processes_over_udp() {
    let dir = std::env::temp_dir().join(format!("whiskerd-two-proc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let port = hil::demo::free_udp_port().unwrap();

    // The shipped vehicle config, pointed at the autopilot and the bridge.
    let mut cfg = Config::load(root().join("config/hexarotor.toml")).unwrap();
    cfg.daemon.autopilot = format!("udpin:127.0.0.1:{port}");
    cfg.daemon.whisker_source = WhiskerSource::Mavlink;
    cfg.daemon.record_dir = Some(dir.join("rec"));
    let cfg_path = dir.join("whiskerd.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg).unwrap()).unwrap();

    let daemon = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .args(["run", "--config"])
        .arg(&cfg_path)
        .env("RUST_LOG", "warn")
        .env_remove("NOTIFY_SOCKET")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut daemon = Reap(daemon);
    // Give the daemon its socket before the autopilot starts sending.
    std::thread::sleep(Duration::from_millis(300));
    let scenario = root().join("hil/scenarios/daemon_check.toml");
    let live_args = [
        scenario.to_str().unwrap(),
        "--autopilot",
        &format!("udpout:127.0.0.1:{port}"),
        "--bridge",
        "--truth",
    ]
    .join("\u{1f}");
    let mock = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "mock_autopilot_process",
            "--nocapture",
        ])
        .env(CHILD_ARGS, live_args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mock = Reap(mock);

    // 3 s on the ground, take-off, hover from ~6 s; the blowers start at 10 s sim time.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        assert!(
            daemon.0.try_wait().unwrap().is_none(),
            "whiskerd exited early"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let term = Command::new("kill")
        .args(["-TERM", &daemon.0.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let t_term = Instant::now();
    let status = loop {
        if let Some(s) = daemon.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t_term.elapsed() < Duration::from_secs(10),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    drop(mock);
    let stderr = {
        use std::io::Read;
        let mut s = String::new();
        daemon
            .0
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut s)
            .unwrap();
        s
    };
    assert!(status.success(), "exit {status:?}\n{stderr}");

    // The daemon's recording: the bridge's readings, the autopilot's truth, the estimates.
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no recording\n{stderr}");
    let records = whiskerd::replay::read_files(&files).unwrap();
    let count =
        |f: &dyn Fn(&whiskerd::record::Record) -> bool| records.iter().filter(|r| f(r)).count();
    let raw =
        count(&|r| r.header.component_id == 158 && matches!(r.message, MavMessage::WHISKER_RAW(_)));
    let published = count(&|r| {
        r.header.component_id == cfg.daemon.component_id
            && matches!(r.message, MavMessage::AIRFLOW_ESTIMATE(_))
    });
    // 4 sensors at 50 Hz and 10 Hz estimates over most of the 10 s.
    assert!(
        raw > 4 * 50 * 6,
        "{raw} WHISKER_RAW from the bridge\n{stderr}"
    );
    assert!(published > 10 * 6, "{published} AIRFLOW_ESTIMATE\n{stderr}");

    let run = whiskerd::replay::run_records(&cfg, &[], &records).unwrap();
    assert!(
        run.truth.len() > 50 * 6,
        "{} truth samples",
        run.truth.len()
    );
    // Replay reproduces every AIRFLOW_ESTIMATE the daemon published, byte for byte (one
    // pipeline; NaN fields before initialisation compare equal as bytes).
    let replayed = run.estimate_messages();
    let bytes = |x: &whiskerd::dialect::AIRFLOW_ESTIMATE_DATA| {
        whiskerd::link::framing::encode_v2(
            mavlink_core::MavHeader::default(),
            &MavMessage::AIRFLOW_ESTIMATE(x.clone()),
        )
    };
    assert_eq!(run.recorded_estimates.len(), published);
    for m in &run.recorded_estimates {
        let r = replayed
            .iter()
            .find(|x| x.time_usec == m.time_usec)
            .unwrap_or_else(|| panic!("no replayed estimate at {}", m.time_usec));
        assert_eq!(bytes(r), bytes(m), "replay differs at {}", m.time_usec);
    }
    // Hover before the blowers (sim time 7-10 s): wind, touch and vertical wind near zero.
    let t_of = |sim_s: f64| {
        let k = run
            .truth
            .partition_point(|t| (t.sim_time_us as f64) < sim_s * 1e6);
        run.truth[k.min(run.truth.len() - 1)].t_us
    };
    let (hover, n) = whiskerd::replay::rmse(&run, t_of(7.0), t_of(9.8))
        .unwrap_or_else(|| panic!("no airborne estimates in the hover\n{stderr}"));
    eprintln!("hover RMSE over {n}: {hover:?}");
    assert!(n >= 15, "{n} hover estimates");
    // [quantity][axis]: 1 v_wind_w, 3 f_touch_w.
    assert!(hover[1][0] < 0.2 && hover[1][1] < 0.2, "wind {hover:?}");
    assert!(
        hover[1][2] < 0.35,
        "vertical wind {hover:?} (whiskers not zeroed?)"
    );
    assert!(hover[3].iter().all(|e| *e < 0.3), "touch {hover:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
