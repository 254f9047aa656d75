//! Ground-station conformance against a live daemon (issue 5): the mock autopilot (PX4
//! profile, whiskers on the emulated I2C bus read in process) and the real daemon fly
//! `hil/scenarios/gcs_live.toml` in real time for 20 s, the daemon sending to a ground
//! station at `udpout:127.0.0.1:PORT` (`[daemon] outputs`). pymavlink listens there
//! (`tests/gcs/test_live.py`, the project XML compiled by pymavlink's mavgen) and checks
//! WIND_COV, WIND, DEBUG_VECT and AIRFLOW_ESTIMATE and their source ids, and the estimates
//! against the simulator's truth, which this side takes from the daemon's recording once
//! the flight is over and hands to the script as JSON; the script also reads that
//! recording (record counts by message as whiskerd's reader counts them).
//!
//! Needs `python3` with `pymavlink` and `pytest`; see `tests/gcs/pytest.rs` for what
//! happens without them (a skip locally, a failure in CI).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hil::demo::{free_udp_port, prepare, Demo, DemoOptions};
use serde_json::json;
use whiskerd::daemon::run;
use whiskerd::replay;

#[path = "gcs/pytest.rs"]
mod pytest;

/// Simulated (= real) seconds flown.
const FLIGHT_S: f64 = 20.0;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Waits until `path` exists; if pytest ends first, its report is the failure.
fn wait_ready(child: &mut std::process::Child, path: &Path) -> bool {
    let start = Instant::now();
    while !path.exists() {
        if child.try_wait().expect("pytest status").is_some() {
            return false;
        }
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "pytest never started listening"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    true
}

#[test]
fn pymavlink_decodes_a_live_daemon() {
    if !pytest::available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("whiskerd-gcs-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ready = dir.join("ready");
    let truth_file = dir.join("truth.json");
    let port = free_udp_port().unwrap();
    let port_s = port.to_string();
    let script = "tests/gcs/test_live.py";
    let mut child = pytest::spawn(
        &root(),
        script,
        &[
            ("WHISKERD_LIVE_PORT", port_s.as_ref()),
            ("WHISKERD_LIVE_READY", ready.as_os_str()),
            ("WHISKERD_LIVE_TRUTH", truth_file.as_os_str()),
        ],
    );
    if !wait_ready(&mut child, &ready) {
        pytest::finish(child, script, 6);
        panic!("pytest ended before listening");
    }

    let mut opts = DemoOptions::new(root().join("hil/scenarios/gcs_live.toml"));
    opts.record_dir = Some(dir.join("rec"));
    opts.outputs = vec![format!("udpout:127.0.0.1:{port}")];
    let Demo {
        mock,
        config: cfg,
        context: mut ctx,
        ..
    } = prepare(&opts).unwrap();
    ctx.status_period = None;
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
    let system_id = mock.system_id();
    mock.stop();
    assert!(summary.published > 0);

    // The truth on the estimates' timeline, from the daemon's recording.
    let records = replay::read_files(&summary.recording).unwrap();
    let replayed = replay::run_records(&cfg, &[[0.0; 2]; 4], &records).unwrap();
    let truth = &replayed.truth;
    assert!(
        truth.len() as f64 > 40.0 * FLIGHT_S,
        "{} truth samples",
        truth.len()
    );
    let sim_s = |t: &replay::TruthSample| t.sim_time_us as f64 * 1e-6;
    // Blowers on at t = 4 s: from 7 s on the wind is established.
    let wind_from_us = truth
        .iter()
        .find(|t| sim_s(t) >= 7.0)
        .map(|t| t.t_us)
        .unwrap();
    let mut recorded_counts = std::collections::BTreeMap::<&str, u64>::new();
    for r in &records {
        use mavlink_core::Message;
        *recorded_counts.entry(r.message.message_name()).or_default() += 1;
    }
    let v = |x: &nalgebra::Vector3<f64>| [x.x, x.y, x.z];
    let rows: Vec<_> = truth
        .iter()
        .map(|t| {
            json!({
                "t_us": t.t_us,
                "sim_s": sim_s(t),
                "wind": v(&t.v_wind_w),
                "touch": v(&t.f_touch_w),
                "drag": v(&t.f_drag_w),
                "v_air": v(&t.v_air_b),
            })
        })
        .collect();
    let doc = json!({
        "system_id": system_id,
        "component_id": cfg.daemon.component_id,
        "flight_s": FLIGHT_S,
        "wind_from_us": wind_from_us,
        // Sim-time windows [s]: blowers on for 4.5 s, no pull yet; pull held 3 s after
        // its 1 s ramp.
        "windows": {"wind": [8.5, 11.0], "pull": [15.0, FLIGHT_S - 0.5]},
        // Mean horizontal error of wind and drag, max horizontal error of the touch
        // force, over each window (the truth has 10 % turbulence the filter smooths; the
        // vertical axis carries the issue-7 model errors and is not checked here).
        "tolerances": {"wind_xy_mean": 0.6, "drag_xy_mean": 0.45, "touch_xy_max": 1.0},
        "truth": rows,
        "recording": summary.recording,
        "recorded_counts": recorded_counts,
    });
    let tmp = dir.join("truth.json.tmp");
    std::fs::write(&tmp, serde_json::to_vec(&doc).unwrap()).unwrap();
    std::fs::rename(&tmp, &truth_file).unwrap();

    if let Some(l) = replay::whisker_latency(&records, cfg.daemon.component_id) {
        eprint!("{}", replay::format_latency(&l));
    }
    let errors = dir.join("truth.json.errors.json");
    let result = std::panic::catch_unwind(|| pytest::finish(child, script, 6));
    if let Ok(e) = std::fs::read_to_string(&errors) {
        eprintln!("estimate errors by window (test_live.py): {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = result {
        std::panic::resume_unwind(e);
    }
}
