//! MAVLink 2 signing with a pymavlink peer: the daemon (`whiskerd::daemon::run`) with
//! `[daemon.signing]` on a signed-only `udpin:` autopilot link, and pymavlink
//! (`tests/gcs/test_signing.py`) playing an ArduPilot autopilot that signs with the same
//! key. The script checks that everything the daemon sends is signed and that it acts on
//! signed frames, then sends K unsigned frames, K signed with another key and K replays;
//! this side checks that the daemon dropped and counted every one of them, and that its
//! recording holds the signed frames it sent and none it dropped.
//!
//! Needs `python3` with `pymavlink` and `pytest`; see `tests/gcs/pytest.rs` for what
//! happens without them (a skip locally, a failure in CI). Also here, without them:
//! `whiskerd check-config` reads the key file as the daemon does.

use std::path::PathBuf;
use std::time::Duration;

use whiskerd::config::Config;
use whiskerd::daemon::run::{run, RunContext};
use whiskerd::dialect::MavMessage;

#[path = "gcs/pytest.rs"]
mod pytest;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn daemon_talks_signed_mavlink_to_pymavlink_and_drops_the_rest() {
    use std::os::unix::fs::PermissionsExt;
    if !pytest::available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("whiskerd-gcs-sign-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A key of this run (not a secret: a test key), mode 600.
    let seed = std::process::id() as u64 ^ 0x9e37_79b9_7f4a_7c15;
    let key: Vec<u8> = (0..32u64)
        .map(|i| (seed.wrapping_mul(i * 2 + 1).rotate_left(i as u32) >> 7) as u8)
        .collect();
    let key_hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    let key_file = dir.join("mavlink.key");
    std::fs::write(&key_file, &key).unwrap();
    std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o600)).unwrap();

    let port = hil::demo::free_udp_port().unwrap();
    let base = std::fs::read_to_string(root().join("config/hexarotor.toml")).unwrap();
    let toml = format!(
        "{base}\n[daemon]\nautopilot = \"udpin:127.0.0.1:{port}\"\nwhisker_source = \"none\"\n\
         record_dir = \"rec\"\n[daemon.signing]\nkey_file = \"mavlink.key\"\n"
    );
    let cfg_file = dir.join("whiskerd.toml");
    std::fs::write(&cfg_file, &toml).unwrap();
    let cfg = Config::load(&cfg_file).unwrap();
    assert!(cfg.daemon.signed_only(&cfg.daemon.autopilot));

    let result = dir.join("result.json");
    let port_s = port.to_string();
    let script = "tests/gcs/test_signing.py";
    let mut child = pytest::spawn(
        &root(),
        script,
        &[
            ("WHISKERD_SIGN_PORT", port_s.as_ref()),
            ("WHISKERD_SIGN_KEY", key_hex.as_ref()),
            ("WHISKERD_SIGN_RESULT", result.as_os_str()),
        ],
    );
    let mut ctx = RunContext::new(Some(cfg_file.clone()));
    ctx.status_period = None;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // The daemon runs until the script has ended (at most 3 minutes).
    let script_done = {
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = done.clone();
        let waiter = std::thread::spawn(move || {
            let start = std::time::Instant::now();
            while child.try_wait().unwrap().is_none() {
                if start.elapsed() > Duration::from_secs(180) {
                    let _ = child.kill();
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            flag.store(true, std::sync::atomic::Ordering::Relaxed);
            child
        });
        (done, waiter)
    };
    let done = script_done.0.clone();
    let summary = rt
        .block_on(run(cfg.clone(), ctx, async move {
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }))
        .unwrap();
    let child = script_done.1.join().unwrap();
    pytest::finish(child, script, 1);

    let sent: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&result).unwrap()).unwrap();
    let n = |k: &str| sent[k].as_u64().unwrap();
    let c = &summary.link;
    // 100 % of each kind dropped and counted; every signed frame accepted.
    assert_eq!(c.rx_unsigned, n("unsigned"), "{c:?}");
    assert_eq!(c.rx_bad_signature, n("wrong_key"), "{c:?}");
    assert_eq!(c.rx_replayed, n("replayed"), "{c:?}");
    // Every signed frame that reached the daemon was accepted (only those sent before its
    // first reply may have been lost before its socket was bound).
    let accepted = c.rx_frames - c.rx_signing_rejects();
    assert!(
        accepted <= n("signed") && accepted + n("signed_maybe_lost") >= n("signed"),
        "{accepted} of {} signed frames accepted: {c:?}",
        n("signed")
    );
    eprintln!(
        "signed-only link: dropped {}/{} unsigned, {}/{} wrong-key, {}/{} replayed; \
         accepted {accepted} of {} signed; {} frames of the daemon verified by pymavlink",
        c.rx_unsigned,
        n("unsigned"),
        c.rx_bad_signature,
        n("wrong_key"),
        c.rx_replayed,
        n("replayed"),
        n("signed"),
        n("received")
    );
    assert_eq!(c.rx_own_component, 0, "{c:?}");
    assert_eq!(c.rx_crc_errors + c.rx_truncated, 0, "{c:?}");
    assert!(c.tx_frames >= n("received"), "{c:?}");

    // The recording: the autopilot's signed frames as received (the dropped ones are not
    // there) and the daemon's own frames, signed as sent.
    let records = whiskerd::replay::read_files(&summary.recording).unwrap();
    let signed = |f: &[u8]| f[0] == 0xFD && f[2] & 1 == 1;
    let from_ap: Vec<_> = records
        .iter()
        .filter(|r| r.header.component_id == 1)
        .collect();
    assert_eq!(from_ap.len() as u64, accepted);
    assert!(from_ap.iter().all(|r| signed(&r.frame)));
    let own_sent: Vec<_> = records
        .iter()
        .filter(|r| {
            r.header.component_id == 191 && !matches!(r.message, MavMessage::WHISKERD_TIMELINE(_))
        })
        .collect();
    assert!(own_sent.len() as u64 >= n("received"));
    assert!(own_sent.iter().all(|r| signed(&r.frame)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn check_config_reads_the_key_file_as_the_daemon_does() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("whiskerd-cc-sign-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(root().join("config/hexarotor.toml")).unwrap();
    let cfg_file = dir.join("whiskerd.toml");
    std::fs::write(
        &cfg_file,
        format!("{base}\n[daemon]\n[daemon.signing]\nkey_file = \"mavlink.key\"\n"),
    )
    .unwrap();
    let key_file = dir.join("mavlink.key");
    let check = || {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_whiskerd"))
            .arg("check-config")
            .arg(&cfg_file)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // Missing, open to others, the wrong size, the all-zero key: refused, naming the key
    // and the file. The config itself parses without it (replay and sysid use it so).
    assert!(Config::load(&cfg_file).is_ok());
    let (code, err) = check();
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("daemon.signing.key_file") && err.contains("mavlink.key"));
    let write = |bytes: &[u8], mode: u32| {
        std::fs::write(&key_file, bytes).unwrap();
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(mode)).unwrap();
    };
    let hex = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n";
    write(hex.as_bytes(), 0o644);
    let (code, err) = check();
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("mode 644") && err.contains("chmod 600"),
        "{err}"
    );
    write(&hex.as_bytes()[..40], 0o600);
    let (code, err) = check();
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("holds 40 bytes"), "{err}");
    write(&[0; 32], 0o600);
    let (code, err) = check();
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("all-zero key"), "{err}");
    write(hex.as_bytes(), 0o600);
    let (code, err) = check();
    assert_eq!(code, Some(0), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
