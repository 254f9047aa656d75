//! The Debian package's starting configuration (`pkg/whiskerd.toml`, installed as
//! `/etc/whiskerd/whiskerd.toml`) against the schema, the systemd unit and the physics of
//! the frame it describes.

use std::path::PathBuf;
use whiskerd::config::{Config, WhiskerSource};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn packaged() -> Config {
    Config::load(root().join("pkg/whiskerd.toml")).expect("the packaged configuration is valid")
}

/// The unit runs `--config /etc/whiskerd/whiskerd.toml` and may write only to
/// /var/lib/whiskerd: the packaged configuration must record there and read the I2C chips.
#[test]
fn packaged_config_fits_the_service() {
    let cfg = packaged();
    let unit = std::fs::read_to_string(root().join("config/whiskerd.service")).unwrap();
    let line = |key: &str| {
        unit.lines()
            .find_map(|l| l.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in the unit"))
            .to_string()
    };
    assert_eq!(
        line("ExecStart="),
        "/usr/bin/whiskerd run --config /etc/whiskerd/whiskerd.toml"
    );
    assert_eq!(line("ReadWritePaths="), "/var/lib/whiskerd");
    assert_eq!(line("User="), "whiskerd");
    assert_eq!(
        cfg.daemon.record_dir.as_deref(),
        Some(std::path::Path::new("/var/lib/whiskerd"))
    );
    assert_eq!(cfg.daemon.whisker_source, WhiskerSource::I2c);
    assert!(
        cfg.daemon.autopilot.starts_with("serial:"),
        "{}",
        cfg.daemon.autopilot
    );
}

/// The placeholder frame is a Quad X in the autopilots' motor order (1 front-right CCW,
/// 2 rear-left CCW, 3 front-left CW, 4 rear-right CW), as its comments say: each motor sits
/// in its quadrant and equal thrusts give no roll, pitch or yaw moment.
#[test]
fn packaged_frame_is_a_balanced_quad_x() {
    let cfg = packaged();
    assert_eq!(cfg.rotors.len(), 4);
    let quadrant = [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)];
    let mut moment = nalgebra::Vector3::zeros();
    for (i, r) in cfg.rotors.iter().enumerate() {
        assert_eq!(usize::from(r.output_channel), i + 1);
        let p = nalgebra::Vector3::from(r.position_b);
        assert_eq!(
            (p.x.signum(), p.y.signum()),
            quadrant[i],
            "motor {} at {p:?}",
            i + 1
        );
        // 1 N of thrust along -z_B at the hub plus its reaction torque about z_B.
        let thrust_b = nalgebra::Vector3::new(0.0, 0.0, -1.0);
        moment += p.cross(&thrust_b);
        moment.z += r.spin.yaw_sign() * r.yaw_torque_coeff;
        let yaw_sign_expected = if i < 2 { 1.0 } else { -1.0 }; // CCW: positive about z_B
        assert_eq!(r.spin.yaw_sign(), yaw_sign_expected, "motor {} spin", i + 1);
    }
    assert!(
        moment.norm() < 1e-5,
        "net moment {moment:?} N m at 1 N per rotor"
    );
}
