//! Configuration from the autopilot, against the `hil` mock autopilot in both profiles, in
//! real time over loopback:
//! - the parameter exchange, byte for byte: PARAM_REQUEST_READ by name (index −1, the
//!   name NUL-padded) to the autopilot's ids, and PARAM_VALUE with each stack's integer
//!   encoding (PX4 an INT32's bytes in the float field, ArduPilot the integer as a float),
//!   decoded to the simulated vehicle's values;
//! - the daemon's start-up check: a 4-rotor config against the hexa mock and a wrong PWM
//!   range are reported in a STATUSTEXT naming both values;
//! - `whiskerd configure --from-autopilot` writes a config that `whiskerd check-config`
//!   accepts, whose rotor count, output channels, PWM range and curve equal the mock's and
//!   whose thrust_max, from the hover thrust, is the simulated rotors' real one.

use std::process::Command;
use std::time::Duration;

use hil::autopilot::{Endpoint, MockAutopilot, MockBuilder, Profile, ProfileKind};
use hil::demo::{prepare, DemoOptions};
use hil::scenario::Scenario;
use hil::vehicle::VehicleParams;
use whiskerd::config::{Config, WhiskerSource};
use whiskerd::dialect::*;
use whiskerd::link::task::{spawn, LinkConfig, LinkEvent};
use whiskerd::link::AutopilotParams;

/// Real-time flights one at a time (2-core CI machines).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn hexa() -> Config {
    Config::from_toml_str(
        include_str!("../config/hexarotor.toml"),
        "config/hexarotor.toml",
    )
    .unwrap()
}

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

fn hover() -> Scenario {
    Scenario::from_toml_str(include_str!("../hil/scenarios/hover.toml"), "hover.toml").unwrap()
}

fn profile(kind: ProfileKind) -> Profile {
    match kind {
        ProfileKind::Px4 => Profile::px4(),
        ProfileKind::ArduPilot => Profile::ardupilot(),
    }
}

/// The link reads the mock's parameters; returns them with the raw PARAM_VALUE frames
/// received (name → frame bytes) and the mock.
async fn read(kind: ProfileKind) -> (AutopilotParams, Vec<(String, Vec<u8>)>, MockAutopilot) {
    let mut lc = LinkConfig::autopilot("udpin:127.0.0.1:0".parse().unwrap());
    lc.forward_frames = true;
    let mut link = spawn(lc);
    let mut addr = None;
    for _ in 0..200 {
        addr = link.status().local_addr.filter(|a| a.port() != 0);
        if addr.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let mock = MockBuilder::new(hover(), truth(), hexa())
        .profile(profile(kind))
        .seed(3)
        .max_duration(20.0)
        .send_to(addr.expect("the link did not bind"))
        .start()
        .unwrap();
    let mut frames = Vec::new();
    let end = tokio::time::Instant::now() + Duration::from_secs(15);
    let params = loop {
        match tokio::time::timeout_at(end, link.events.recv()).await {
            Ok(Some(LinkEvent::Received(f))) => {
                if let MavMessage::PARAM_VALUE(p) = &f.msg {
                    let name = whiskerd::link::params::param_name(&p.param_id).unwrap();
                    frames.push((name, f.raw.clone()));
                }
            }
            Ok(Some(LinkEvent::Params(p))) => break p,
            Ok(Some(_)) => {}
            other => panic!("no parameters from the {kind} mock: {other:?}"),
        }
    };
    let counters = link.counters();
    assert_eq!(counters.params_read, params.values.len() as u64);
    assert_eq!(counters.params_missing, 0);
    link.shutdown().await;
    (params, frames, mock)
}

/// The payload of a MAVLink 2 frame (10-byte header).
fn payload(raw: &[u8]) -> &[u8] {
    assert_eq!(raw[0], 0xFD, "not a MAVLink 2 frame");
    let len = usize::from(raw[1]);
    &raw[10..10 + len]
}

#[test]
fn parameter_exchange_is_exact_for_both_stacks() {
    let _g = serial();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    for kind in [ProfileKind::ArduPilot, ProfileKind::Px4] {
        let (p, frames, mock) = rt.block_on(read(kind));
        assert!(!p.no_answer && p.missing.is_empty(), "{kind}: {p:?}");
        // The requests: PARAM_REQUEST_READ (#20) to (1, 1), by name.
        let reqs: Vec<PARAM_REQUEST_READ_DATA> = mock
            .received_of(20)
            .into_iter()
            .filter_map(|r| match r.message {
                MavMessage::PARAM_REQUEST_READ(q) => Some(q),
                _ => None,
            })
            .collect();
        let first = match kind {
            ProfileKind::ArduPilot => "FRAME_CLASS",
            ProfileKind::Px4 => "CA_ROTOR_COUNT",
        };
        let q = reqs
            .iter()
            .find(|q| whiskerd::link::params::param_name(&q.param_id).as_deref() == Some(first))
            .unwrap_or_else(|| panic!("{kind}: no request for {first}"));
        assert_eq!(
            (q.target_system, q.target_component, q.param_index),
            (1, 1, -1)
        );
        let mut id = [0u8; 16];
        id[..first.len()].copy_from_slice(first.as_bytes());
        assert_eq!(*q.param_id, id);
        // Every name asked for once (the loopback loses nothing): no retries.
        assert_eq!(reqs.len(), p.values.len(), "{kind}");
        mock.stop();

        let frame = |name: &str| {
            &frames
                .iter()
                .find(|(n, _)| n == name)
                .unwrap_or_else(|| panic!("{kind}: no PARAM_VALUE {name}"))
                .1
        };
        let g = |n: &str| p.get(n).unwrap_or_else(|| panic!("{kind}: {n} not read"));
        match kind {
            ProfileKind::ArduPilot => {
                // FRAME_CLASS 2 (INT8 = 2) as the float 2.0: bytes 00 00 00 40.
                let pl = payload(frame("FRAME_CLASS"));
                assert_eq!(&pl[..4], &2.0f32.to_le_bytes());
                assert_eq!(pl[24], MavParamType::MAV_PARAM_TYPE_INT8 as u8);
                assert_eq!(g("FRAME_CLASS"), 2.0);
                assert_eq!(g("FRAME_TYPE"), 1.0);
                assert_eq!((g("MOT_PWM_MIN"), g("MOT_PWM_MAX")), (1000.0, 2000.0));
                for ch in 1..=6 {
                    assert_eq!(g(&format!("SERVO{ch}_FUNCTION")), 32.0 + f64::from(ch));
                }
                assert_eq!(g("SERVO7_FUNCTION"), 0.0);
                assert!((g("MOT_THST_EXPO") - 0.5).abs() < 1e-7);
            }
            ProfileKind::Px4 => {
                // CA_ROTOR_COUNT 6 (INT32) bytewise: 06 00 00 00 in the float field.
                let pl = payload(frame("CA_ROTOR_COUNT"));
                assert_eq!(&pl[..4], &[6, 0, 0, 0]);
                assert_eq!(pl[24], MavParamType::MAV_PARAM_TYPE_INT32 as u8);
                assert_eq!(g("CA_ROTOR_COUNT"), 6.0);
                let pl = payload(frame("PWM_MAIN_MAX3"));
                assert_eq!(&pl[..4], &2000i32.to_le_bytes());
                assert_eq!(g("PWM_MAIN_MIN3"), 1000.0);
                assert_eq!(g("PWM_MAIN_FUNC3"), 103.0);
                // Rotor 1 (motor 2): (0, -0.25, -0.03), counter-clockwise.
                assert!((g("CA_ROTOR1_PY") + 0.25).abs() < 1e-7);
                assert!((g("CA_ROTOR1_PZ") + 0.03).abs() < 1e-7);
                assert!((g("CA_ROTOR1_KM") - 0.016).abs() < 1e-7);
                assert!((g("CA_ROTOR0_KM") + 0.016).abs() < 1e-7);
                assert!((g("THR_MDL_FAC") - 0.5).abs() < 1e-7);
            }
        }
        // The hover thrust demand carries the simulated weight on the real rotors
        // (hover.toml: 10 % less thrust than configured): 1.31 g / (0.9 x 33 N).
        let hover_name = match kind {
            ProfileKind::ArduPilot => "MOT_THST_HOVER",
            ProfileKind::Px4 => "MPC_THR_HOVER",
        };
        let want = 1.31 * 9.80665 / (0.9 * 33.0);
        assert!(
            (g(hover_name) - want).abs() < 1e-6,
            "{kind}: {}",
            g(hover_name)
        );
    }
}

/// Runs the daemon with `cfg` against the demo's mock of `kind` until the start-up
/// check's STATUSTEXT arrives (or 20 s); returns the texts the mock received.
fn daemon_texts(kind: ProfileKind, edit: impl FnOnce(&mut Config)) -> Vec<String> {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut opts = DemoOptions::new(root.join("hil/scenarios/hover.toml"));
    opts.profile = kind;
    opts.whiskers = WhiskerSource::None;
    let demo = prepare(&opts).unwrap();
    let mut cfg = demo.config.clone();
    cfg.daemon.assume_no_touch = true;
    edit(&mut cfg);
    let mut ctx = demo.context;
    ctx.status_period = None;
    let mock = demo.mock;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let summary = rt
        .block_on(whiskerd::daemon::run(cfg, ctx, async {
            mock.wait_for_received_async(Duration::from_secs(20), |r| {
                matches!(&r.message, MavMessage::STATUSTEXT(s)
                    if String::from_utf8_lossy(&s.text[..]).contains("whiskerd config"))
            })
            .await;
            // The rest of a chunked text.
            tokio::time::sleep(Duration::from_millis(300)).await;
        }))
        .unwrap();
    assert!(summary.link.params_read > 20, "{:?}", summary.link);
    let texts = mock
        .received_texts()
        .into_iter()
        .filter(|t| t.severity == MavSeverity::MAV_SEVERITY_WARNING)
        .map(|t| t.text)
        .collect();
    mock.stop();
    texts
}

#[test]
fn start_up_check_reports_rotor_count_and_pwm_range() {
    let _g = serial();
    // A quad's config (the hexa's first four rotors) against the hexa ArduCopter.
    let texts = daemon_texts(ProfileKind::ArduPilot, |c| c.rotors.truncate(4));
    let want = "whiskerd config rotors: config has 4 rotors, autopilot has 6 \
                (ArduCopter FRAME_CLASS 2 (hexa), FRAME_TYPE 1 (X))";
    assert!(texts.iter().any(|t| t.starts_with(want)), "{texts:#?}");
    // A PWM range of 1100-1900 us against PX4's 1000-2000 us.
    let texts = daemon_texts(ProfileKind::Px4, |c| {
        for r in &mut c.rotors {
            r.pwm_min = 1100;
            r.pwm_max = 1900;
        }
    });
    let want = "whiskerd config rotors[0,1,2,3,4,5].pwm_min/pwm_max: 1100-1900 us, the \
                autopilot's zero-to-full-thrust range is 1000-2000 us (PWM_MAIN_MINn/MAXn)";
    assert!(texts.iter().any(|t| t == want), "{texts:#?}");
}

#[test]
fn configure_from_the_mock_writes_a_config_check_config_accepts() {
    let _g = serial();
    let dir = std::env::temp_dir().join(format!("whiskerd-configure-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let vehicle = truth();
    let truth = VehicleParams::from_truth(&vehicle, &hover().truth).unwrap();
    for kind in [ProfileKind::ArduPilot, ProfileKind::Px4] {
        let mock = MockBuilder::new(hover(), vehicle.clone(), hexa())
            .profile(profile(kind))
            .seed(5)
            .max_duration(30.0)
            .endpoint(Endpoint::TcpIn("127.0.0.1:0".into()))
            .start()
            .unwrap();
        let url = mock.daemon_endpoint().unwrap();
        let out = dir.join(format!("{kind}.toml"));
        let run = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
            .args(["configure", "--from-autopilot", &url, "--out"])
            .arg(&out)
            .args(["--timeout", "20"])
            .output()
            .unwrap();
        mock.stop();
        assert!(run.status.success(), "{kind}: {run:?}");
        let check = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
            .arg("check-config")
            .arg(&out)
            .output()
            .unwrap();
        assert!(check.status.success(), "{kind}: {check:?}");
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(
            text.contains("NOMINAL"),
            "{kind}: the nominal values are not marked"
        );
        let cfg = Config::load(&out).unwrap();
        assert_eq!(cfg.daemon.autopilot, url);
        assert_eq!(cfg.rotors.len(), vehicle.rotors.len(), "{kind}");
        for (i, (a, b)) in cfg.rotors.iter().zip(vehicle.rotors.iter()).enumerate() {
            assert_eq!(a.output_channel, b.output_channel, "{kind} rotor {i}");
            assert_eq!(
                (a.pwm_min, a.pwm_max),
                (b.pwm_min, b.pwm_max),
                "{kind} rotor {i}"
            );
            assert_eq!(a.spin, b.spin, "{kind} rotor {i}");
            assert!((a.thrust_model_factor - b.thrust_model_factor).abs() < 1e-6);
            for k in 0..3 {
                assert!(
                    (a.position_b[k] - b.position_b[k]).abs() < 1e-5,
                    "{kind} rotor {i}"
                );
            }
            // From the hover thrust: the simulated rotors' real thrust (4.95 N, not the
            // configured 5.5 N), within the f32 of the parameter.
            let real = truth.rotors[i].thrust_max;
            assert!(
                (a.thrust_max - real).abs() < 1e-3 * real,
                "{kind} rotor {i}: thrust_max {} vs the real {real}",
                a.thrust_max
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
