//! `whiskerd run --config FILE` as a process (issue 5, "Running it"): against the mock
//! autopilot (PX4 profile, whisker bridge) over UDP loopback, under a stand-in for systemd
//! (`NOTIFY_SOCKET`, `WATCHDOG_USEC`), stopped with SIGTERM as systemd stops it. It
//! notifies READY=1, WATCHDOG=1 at half the watchdog period and STOPPING=1, in that order.
//! The process exits with success, reports its summary, and its
//! recording is complete: it reads back clean, and every message the autopilot received
//! from the daemon (HEARTBEAT, stream requests, every AIRFLOW_ESTIMATE up to the signal)
//! is in it, as is the autopilot's traffic up to the end.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hil::demo::{prepare, Demo, DemoOptions};
use mavlink_core::Message;
use whiskerd::config::WhiskerSource;
use whiskerd::dialect::{self as d, MavMessage};
use whiskerd::record::TlogReader;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn run_command_stops_on_sigterm_with_a_complete_recording() {
    let dir = std::env::temp_dir().join(format!("whiskerd-cli-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut opts = DemoOptions::new(root().join("hil/scenarios/hover.toml"));
    opts.whiskers = WhiskerSource::Mavlink;
    opts.record_dir = Some(dir.join("rec"));
    let Demo { mock, config, .. } = prepare(&opts).unwrap();
    let cfg_path = dir.join("whiskerd.toml");
    std::fs::write(&cfg_path, toml::to_string(&config).unwrap()).unwrap();

    // systemd's side of sd_notify: a datagram socket, WATCHDOG_USEC = 1 s.
    let notify_path = dir.join("notify.sock");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let listener = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut got: Vec<(Instant, String)> = Vec::new();
            let mut buf = [0u8; 512];
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(n) = notify.recv(&mut buf) {
                    got.push((
                        Instant::now(),
                        String::from_utf8_lossy(&buf[..n]).into_owned(),
                    ));
                }
            }
            got
        })
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .arg("run")
        .arg("--config")
        .arg(&cfg_path)
        .env("RUST_LOG", "warn")
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "1000000")
        .env_remove("WATCHDOG_PID")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Fly until the autopilot has had 3 s of estimates.
    let start = Instant::now();
    while mock.received_count(d::AIRFLOW_ESTIMATE_ID) < 30 {
        if start.elapsed() > Duration::from_secs(40) || child.try_wait().unwrap().is_some() {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "no estimates from `whiskerd run`:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let kill_unix_us = whiskerd::record::now_us();
    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let t_term = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t_term.elapsed() < Duration::from_secs(10),
            "whiskerd did not stop within 10 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let anything still in flight to the mock arrive before reading what it got.
    std::thread::sleep(Duration::from_millis(200));
    let received = mock.received();
    mock.stop();
    let stderr = {
        use std::io::Read;
        let mut s = String::new();
        child.stderr.take().unwrap().read_to_string(&mut s).unwrap();
        s
    };
    assert!(status.success(), "exit {status:?}\n{stderr}");
    assert!(stderr.contains("whiskerd: "), "no summary:\n{stderr}");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let notes = listener.join().unwrap();
    let texts: Vec<&str> = notes.iter().map(|(_, t)| t.as_str()).collect();
    assert!(
        texts.first().is_some_and(|t| t.starts_with("READY=1")),
        "{texts:?}"
    );
    assert_eq!(texts.last(), Some(&"STOPPING=1"), "{texts:?}");
    assert_eq!(texts.iter().filter(|t| t.starts_with("READY=1")).count(), 1);
    // WATCHDOG=1 every 0.5 s (the daemon checks every 250 ms): never a gap of 1 s, the
    // watchdog timeout after which systemd would kill it.
    let dogs: Vec<Instant> = notes
        .iter()
        .filter(|(_, t)| t == "WATCHDOG=1")
        .map(|(at, _)| *at)
        .collect();
    // systemd's view: the first WATCHDOG=1 within the timeout after READY=1, never a gap
    // of the timeout between two, and the last one within the timeout before SIGTERM.
    // (Not a cadence test: a loaded CI machine may stretch the 0.5 s period.)
    assert!(dogs.len() >= 2, "{} WATCHDOG=1", dogs.len());
    let first = (dogs[0] - notes[0].0).as_secs_f64();
    assert!(first < 1.0, "first WATCHDOG=1 {first:.2} s after READY=1");
    let last = (t_term - *dogs.last().unwrap()).as_secs_f64();
    assert!(last < 1.0, "last WATCHDOG=1 {last:.2} s before SIGTERM");
    for w in dogs.windows(2) {
        let gap = (w[1] - w[0]).as_secs_f64();
        assert!((0.4..1.0).contains(&gap), "watchdog gap {gap} s");
    }

    // The recording: one segment, clean.
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "tlog"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let mut reader = TlogReader::open(&files[0]).unwrap();
    let mut records = Vec::new();
    while let Some(r) = reader.next_record().unwrap() {
        records.push(r);
    }
    assert!(reader.stats().is_clean(), "{:?}", reader.stats());
    let ours = |r: &whiskerd::record::Record| r.header.component_id == 191;
    // Every estimate the autopilot received is in the recording (by its time).
    let recorded: std::collections::BTreeSet<u64> = records
        .iter()
        .filter(|r| ours(r))
        .filter_map(|r| match &r.message {
            MavMessage::AIRFLOW_ESTIMATE(m) => Some(m.time_usec),
            _ => None,
        })
        .collect();
    let got: Vec<u64> = received
        .iter()
        .filter(|r| r.header.component_id == 191)
        .filter_map(|r| match &r.message {
            MavMessage::AIRFLOW_ESTIMATE(m) => Some(m.time_usec),
            _ => None,
        })
        .collect();
    assert!(got.len() >= 30);
    for t in &got {
        assert!(recorded.contains(t), "estimate {t} sent but not recorded");
    }
    // Every message of ours the autopilot got, by type, was recorded as sent.
    let count = |id: u32, from_recording: bool| -> usize {
        if from_recording {
            records
                .iter()
                .filter(|r| ours(r) && r.message.message_id() == id)
                .count()
        } else {
            received
                .iter()
                .filter(|r| r.header.component_id == 191 && r.message.message_id() == id)
                .count()
        }
    };
    for id in [0u32, 76, 231, 168, 250, d::AIRFLOW_ESTIMATE_ID] {
        assert!(
            count(id, true) >= count(id, false),
            "message {id}: {} recorded, {} received by the autopilot",
            count(id, true),
            count(id, false)
        );
    }
    // The autopilot's traffic was recorded up to the signal (the daemon's clock is the
    // UNIX time of its start plus monotonic time: the same as this process's within a
    // few ms).
    let last_ap = records
        .iter()
        .rev()
        .find(|r| r.header.component_id == 1)
        .unwrap()
        .timestamp_us;
    assert!(
        last_ap + 300_000 > kill_unix_us && last_ap < kill_unix_us + 2_000_000,
        "last autopilot frame recorded at {last_ap}, SIGTERM at {kill_unix_us}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
