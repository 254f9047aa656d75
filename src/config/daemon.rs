//! The optional `[daemon]` section: links, whisker source, estimation loop (reorder window,
//! staleness, output rate, contact detection, degraded no-touch mode) and recording.
//!
//! Every key is optional; the documented defaults apply. Times are in seconds (or
//! milliseconds where the key says `_ms`), rates in Hz, forces in N.

use super::{ConfigError, Validator};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the whisker readings come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WhiskerSource {
    /// The MLX90393 chips on the companion computer's I2C bus (`sensor::sampler`).
    #[default]
    I2c,
    /// WHISKER_RAW messages from a sensor bridge on the autopilot link.
    Mavlink,
    /// No whiskers: wind and touch are not separable (or use `assume_no_touch`).
    None,
}

/// Which relative-airflow measurement the filter fuses (`[daemon] airflow`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AirflowChoice {
    /// The whisker measurement model (`eq:whisker_measurement`), the paper's model-based
    /// approach.
    #[default]
    WhiskerModel,
    /// The LSTM's v_air_b (`sec:learning_based`) through `eq:rel_airflow_in_body`, with a
    /// fallback to the whisker model while its inputs are incomplete.
    Lstm,
}

/// The optional `[daemon.signing]` section: MAVLink 2 message signing on every link.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SigningConfig {
    /// The file with the 32-byte secret key, raw or as 64 hex digits, relative to the
    /// configuration file. Only its owner may access it (mode 600 or 400); the key itself
    /// is never written in the configuration. Read when the daemon starts (and by
    /// `check-config`). Required.
    pub key_file: PathBuf,
    /// Links that also accept unsigned frames, by connection string exactly as written in
    /// `autopilot` or `outputs`; every other link accepts only frames signed with the key.
    /// Every link signs what it sends either way. Default none.
    #[serde(default)]
    pub accept_unsigned: Vec<String>,
}

/// The `[daemon]` section.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Autopilot connection string (`udpin:`, `udpout:`, `tcpin:`, `tcpout:`,
    /// `serial:PORT:BAUD`). Default `udpin:0.0.0.0:14540`.
    pub autopilot: String,
    /// Extra output endpoints (a GCS), e.g. `["udpout:127.0.0.1:14550"]`. Default none.
    pub outputs: Vec<String>,
    /// Our MAVLink system id; default: the autopilot's (learned from its HEARTBEAT).
    pub system_id: Option<u8>,
    /// Our MAVLink component id. Default 191 (MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// Autopilot system id to accept; default: any flight controller, the first one heard
    /// until another one streams inputs while it has sent none for 2 s.
    pub autopilot_system_id: Option<u8>,
    /// Autopilot component id to accept; default: any, as for `autopilot_system_id`.
    pub autopilot_component_id: Option<u8>,
    /// Request the input streams with MAV_CMD_SET_MESSAGE_INTERVAL. Default true.
    pub request_streams: bool,
    /// Requested odometry rate [Hz]. Default 50.
    pub odometry_rate_hz: f64,
    /// Requested IMU rate [Hz]. Default 200.
    pub imu_rate_hz: f64,
    /// Requested motor-output rate [Hz]. Default 50.
    pub motors_rate_hz: f64,
    /// Whisker source. Default `i2c`.
    pub whisker_source: WhiskerSource,
    /// Component id of the whisker bridge (whisker source `mavlink`), same system as the
    /// autopilot. Default 158 (MAV_COMP_ID_PERIPHERAL).
    pub whisker_bridge_component: u8,
    /// Estimate outputs per second, on the event timeline. Default 10 Hz.
    pub output_rate_hz: f64,
    /// Inputs are processed in time order after waiting this long for late ones [ms].
    /// Default 20 ms.
    pub reorder_window_ms: f64,
    /// Odometry older than this sets ODOMETRY_STALE and holds the filter [s]. Default 0.5.
    pub odometry_timeout_s: f64,
    /// Motor outputs older than this set MOTORS_STALE and hold the filter [s]. Default 0.5.
    pub motors_timeout_s: f64,
    /// IMU older than this sets IMU_STALE (informative; the filter does not use it) [s].
    /// Default 1.0.
    pub imu_timeout_s: f64,
    /// Whisker cycles older than this set WHISKERS_STALE [s]. Default 0.5.
    pub whiskers_timeout_s: f64,
    /// Contact is declared when `|f_touch| − contact_sigmas·σ > contact_threshold_n` for
    /// `contact_hold_s`. Default 2.0 N.
    pub contact_threshold_n: f64,
    /// Confidence multiplier of the contact test. Default 2.
    pub contact_sigmas: f64,
    /// Time the contact test must hold before a change is declared [s]. Default 0.3.
    pub contact_hold_s: f64,
    /// Contact ends when `|f_touch|` stays below this fraction of the threshold for
    /// `contact_hold_s` (hysteresis). Default 0.5, range (0, 1].
    pub contact_release_fraction: f64,
    /// Degraded mode / baseline: assume no interaction force, so the wind comes from the
    /// drag model alone (whiskers are not fused). Default false.
    pub assume_no_touch: bool,
    /// Airflow measurement: `"whisker_model"` (default) or `"lstm"`.
    pub airflow: AirflowChoice,
    /// The LSTM model file (`whiskerd train` output, `.safetensors`), relative to the
    /// configuration file; required by `airflow = "lstm"` and checked to load.
    pub lstm_model: Option<PathBuf>,
    /// On-ground whisker zero (`pipeline::ground_zero`): after the vehicle has stood still
    /// with its motors off for this long, each whisker's offset becomes its mean reading
    /// there (and follows it until the motors spin up) [s]. 0 disables it (offsets from the
    /// calibration file only). Default 0.5. Wind on the ground is zeroed away too: shield
    /// the whiskers at boot outdoors, or disable this and calibrate.
    pub ground_zero_s: f64,
    /// Directory for `.tlog` recordings; default: no recording.
    pub record_dir: Option<PathBuf>,
    /// Rotate the recording at this size [MB]. Default 256.
    pub record_max_mb: f64,
    /// MAVLink 2 signing; default: none (frames unsigned, signatures not checked).
    pub signing: Option<SigningConfig>,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            autopilot: "udpin:0.0.0.0:14540".into(),
            outputs: Vec::new(),
            system_id: None,
            component_id: 191,
            autopilot_system_id: None,
            autopilot_component_id: None,
            request_streams: true,
            odometry_rate_hz: 50.0,
            imu_rate_hz: 200.0,
            motors_rate_hz: 50.0,
            whisker_source: WhiskerSource::I2c,
            whisker_bridge_component: 158,
            output_rate_hz: 10.0,
            reorder_window_ms: 20.0,
            odometry_timeout_s: 0.5,
            motors_timeout_s: 0.5,
            imu_timeout_s: 1.0,
            whiskers_timeout_s: 0.5,
            contact_threshold_n: 2.0,
            contact_sigmas: 2.0,
            contact_hold_s: 0.3,
            contact_release_fraction: 0.5,
            assume_no_touch: false,
            airflow: AirflowChoice::WhiskerModel,
            lstm_model: None,
            ground_zero_s: 0.5,
            record_dir: None,
            record_max_mb: 256.0,
            signing: None,
        }
    }
}

impl DaemonConfig {
    /// Checks ranges; errors name the key (`daemon.…`).
    pub(super) fn validate(&self, v: &mut Validator<'_>) -> Result<(), ConfigError> {
        for (key, x) in [
            ("daemon.odometry_rate_hz", self.odometry_rate_hz),
            ("daemon.imu_rate_hz", self.imu_rate_hz),
            ("daemon.motors_rate_hz", self.motors_rate_hz),
            ("daemon.output_rate_hz", self.output_rate_hz),
            ("daemon.odometry_timeout_s", self.odometry_timeout_s),
            ("daemon.motors_timeout_s", self.motors_timeout_s),
            ("daemon.imu_timeout_s", self.imu_timeout_s),
            ("daemon.whiskers_timeout_s", self.whiskers_timeout_s),
            ("daemon.contact_threshold_n", self.contact_threshold_n),
            ("daemon.contact_sigmas", self.contact_sigmas),
            (
                "daemon.contact_release_fraction",
                self.contact_release_fraction,
            ),
            ("daemon.record_max_mb", self.record_max_mb),
        ] {
            v.positive(key, x)?;
        }
        v.non_negative("daemon.reorder_window_ms", self.reorder_window_ms)?;
        v.non_negative("daemon.contact_hold_s", self.contact_hold_s)?;
        v.non_negative("daemon.ground_zero_s", self.ground_zero_s)?;
        for (key, x, lo, hi, unit) in [
            (
                "daemon.odometry_rate_hz",
                self.odometry_rate_hz,
                0.1,
                1000.0,
                "Hz",
            ),
            ("daemon.imu_rate_hz", self.imu_rate_hz, 0.1, 1000.0, "Hz"),
            (
                "daemon.motors_rate_hz",
                self.motors_rate_hz,
                0.1,
                1000.0,
                "Hz",
            ),
            (
                "daemon.contact_threshold_n",
                self.contact_threshold_n,
                0.0,
                1e4,
                "N",
            ),
            ("daemon.contact_sigmas", self.contact_sigmas, 0.0, 100.0, ""),
            ("daemon.contact_hold_s", self.contact_hold_s, 0.0, 60.0, "s"),
            ("daemon.ground_zero_s", self.ground_zero_s, 0.0, 60.0, "s"),
            // A segment of at least 1 MB (~30 s of inputs): smaller rotates files by the
            // hundred per minute.
            ("daemon.record_max_mb", self.record_max_mb, 1.0, 1e6, "MB"),
        ] {
            v.within(key, x, lo, hi, unit)?;
        }
        if self.output_rate_hz > 1000.0 {
            return v.fail("daemon.output_rate_hz", "must be at most 1000 Hz");
        }
        if self.reorder_window_ms > 1000.0 {
            return v.fail("daemon.reorder_window_ms", "must be at most 1000 ms");
        }
        if self.contact_release_fraction > 1.0 {
            return v.fail("daemon.contact_release_fraction", "must be within (0, 1]");
        }
        // Stale timeouts beyond the longest prediction would let the filter integrate
        // over gaps it rejects.
        for (key, x) in [
            ("daemon.odometry_timeout_s", self.odometry_timeout_s),
            ("daemon.motors_timeout_s", self.motors_timeout_s),
        ] {
            if x > 1.0 {
                return v.fail(key, "must be at most 1 s (the longest filter prediction)");
            }
        }
        for (key, ep) in std::iter::once(("daemon.autopilot".to_string(), &self.autopilot)).chain(
            self.outputs
                .iter()
                .enumerate()
                .map(|(i, e)| (format!("daemon.outputs[{i}]"), e)),
        ) {
            if let Err(msg) = check_endpoint_syntax(ep) {
                return v.fail(&key, &msg);
            }
        }
        if self.component_id == 0 {
            return v.fail("daemon.component_id", "must be 1..=255");
        }
        if self.system_id == Some(0) {
            return v.fail("daemon.system_id", "must be 1..=255");
        }
        if let Some(sc) = &self.signing {
            // The key itself is read by `run` and `check-config` only: replay, sysid and
            // the other tools use the configuration without it.
            for (i, ep) in sc.accept_unsigned.iter().enumerate() {
                if *ep != self.autopilot && !self.outputs.contains(ep) {
                    return v.fail(
                        &format!("daemon.signing.accept_unsigned[{i}]"),
                        &format!("`{ep}` is neither the autopilot link nor one of the outputs"),
                    );
                }
            }
        }
        if self.airflow == AirflowChoice::Lstm {
            let Some(path) = &self.lstm_model else {
                return v.fail(
                    "daemon.lstm_model",
                    "airflow = \"lstm\" needs the model file (whiskerd train --out FILE)",
                );
            };
            if let Err(e) = crate::lstm::LstmModel::load(path) {
                return v.fail("daemon.lstm_model", &e.to_string());
            }
        }
        Ok(())
    }

    /// Makes a relative `lstm_model` and `signing.key_file` relative to the configuration file's directory (done
    /// once, when the file is parsed).
    pub(super) fn resolve_paths(&mut self, config_file: &Path) {
        let dir = config_file.parent().unwrap_or(Path::new("."));
        for p in self
            .lstm_model
            .iter_mut()
            .chain(self.signing.iter_mut().map(|s| &mut s.key_file))
        {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
    }

    /// Whether the link on `endpoint` accepts only signed frames (signing configured and
    /// the endpoint not in `accept_unsigned`).
    pub fn signed_only(&self, endpoint: &str) -> bool {
        self.signing
            .as_ref()
            .is_some_and(|s| !s.accept_unsigned.iter().any(|e| e == endpoint))
    }

    /// Reorder window [µs].
    pub fn reorder_window_us(&self) -> u64 {
        (self.reorder_window_ms * 1e3).round() as u64
    }

    /// Output period [µs].
    pub fn output_period_us(&self) -> u64 {
        ((1e6 / self.output_rate_hz).round() as u64).max(1)
    }

    /// The recording directory resolved against the configuration file's directory.
    pub fn record_dir_for(&self, config_file: &Path) -> Option<PathBuf> {
        let d = self.record_dir.as_ref()?;
        Some(if d.is_absolute() {
            d.clone()
        } else {
            config_file.parent().unwrap_or(Path::new(".")).join(d)
        })
    }
}

/// A light syntax check of a connection string (the link module parses it fully).
fn check_endpoint_syntax(s: &str) -> Result<(), String> {
    const SCHEMES: [&str; 5] = ["udpin:", "udpout:", "tcpin:", "tcpout:", "serial:"];
    let Some(scheme) = SCHEMES.iter().find(|p| s.starts_with(*p)) else {
        return Err(format!(
            "`{s}` is not a connection string (udpin:/udpout:/tcpin:/tcpout:HOST:PORT or serial:PORT:BAUD)"
        ));
    };
    let rest = &s[scheme.len()..];
    let Some((head, tail)) = rest.rsplit_once(':') else {
        return Err(format!("`{s}`: missing `:PORT` (or `:BAUD`)"));
    };
    if head.is_empty() || tail.parse::<u32>().map_or(true, |p| p == 0) {
        return Err(format!(
            "`{s}`: expected HOST:PORT (or PORT:BAUD) with a number > 0"
        ));
    }
    if *scheme != "serial:" && tail.parse::<u16>().is_err() {
        return Err(format!("`{s}`: port must be 1..=65535"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ConfigError};
    use std::path::Path;

    const BASE: &str = include_str!("../../config/hexarotor.toml");

    fn with_daemon(section: &str) -> Result<Config, ConfigError> {
        Config::from_toml_str(&format!("{BASE}\n[daemon]\n{section}\n"), "t.toml")
    }

    fn key_of(r: Result<Config, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { key, .. }) => key,
            Err(ConfigError::Parse { message, .. }) => format!("parse: {message}"),
            other => panic!("expected an error, got {other:?}"),
        }
    }

    #[test]
    fn section_is_optional_with_documented_defaults() {
        let c = Config::from_toml_str(BASE, "t.toml").unwrap();
        assert_eq!(c.daemon, super::DaemonConfig::default());
        assert_eq!(c.daemon.output_period_us(), 100_000);
        assert_eq!(c.daemon.reorder_window_us(), 20_000);
        assert_eq!(c.daemon.component_id, 191);
    }

    #[test]
    fn keys_parse() {
        let c = with_daemon(
            "autopilot = \"tcpout:127.0.0.1:5760\"\noutputs = [\"udpout:127.0.0.1:14550\"]\n\
             whisker_source = \"mavlink\"\noutput_rate_hz = 20\nassume_no_touch = true\n\
             record_dir = \"rec\"",
        )
        .unwrap();
        assert_eq!(c.daemon.whisker_source, super::WhiskerSource::Mavlink);
        assert_eq!(c.daemon.output_period_us(), 50_000);
        assert!(c.daemon.assume_no_touch);
        assert_eq!(
            c.daemon
                .record_dir_for(std::path::Path::new("/etc/whiskerd/x.toml")),
            Some("/etc/whiskerd/rec".into())
        );
    }

    #[test]
    fn signing_section_resolved_and_endpoints_named() {
        // No key file is read here (replay and sysid use the configuration without it).
        let file = Path::new("/etc/whiskerd/whiskerd.toml");
        let parse =
            |section: &str| Config::from_toml_str(&format!("{BASE}\n[daemon]\n{section}\n"), file);
        // Relative to the configuration file; both links signed-only by default.
        let c = parse(
            "outputs = [\"udpout:127.0.0.1:14550\"]\n[daemon.signing]\nkey_file = \"mavlink.key\"",
        )
        .unwrap();
        assert_eq!(
            c.daemon.signing.as_ref().unwrap().key_file,
            Path::new("/etc/whiskerd/mavlink.key")
        );
        assert!(c.daemon.signed_only(&c.daemon.autopilot));
        assert!(c.daemon.signed_only("udpout:127.0.0.1:14550"));
        let c = parse(
            "outputs = [\"udpout:127.0.0.1:14550\"]\n[daemon.signing]\nkey_file = \"/k\"\n\
             accept_unsigned = [\"udpout:127.0.0.1:14550\"]",
        )
        .unwrap();
        assert_eq!(c.daemon.signing.as_ref().unwrap().key_file, Path::new("/k"));
        assert!(c.daemon.signed_only(&c.daemon.autopilot));
        assert!(!c.daemon.signed_only("udpout:127.0.0.1:14550"));
        assert!(!parse("").unwrap().daemon.signed_only("udpin:0.0.0.0:14540"));
        // Refused: no key file, an unknown endpoint, a key in the configuration itself.
        assert!(key_of(parse("[daemon.signing]")).contains("key_file"));
        assert_eq!(
            key_of(parse(
                "[daemon.signing]\nkey_file = \"k\"\naccept_unsigned = [\"udpout:1.2.3.4:5\"]"
            )),
            "daemon.signing.accept_unsigned[0]"
        );
        assert!(
            key_of(parse("[daemon.signing]\nkey_file = \"k\"\nkey = \"0102\""))
                .contains("unknown field")
        );
    }

    #[test]
    fn each_class_of_error_names_its_key() {
        assert!(key_of(with_daemon("output_rate = 10")).contains("unknown field"));
        assert!(key_of(with_daemon("whisker_source = \"spi\"")).contains("unknown variant"));
        assert_eq!(
            key_of(with_daemon("output_rate_hz = 0")),
            "daemon.output_rate_hz"
        );
        assert_eq!(
            key_of(with_daemon("output_rate_hz = nan")),
            "daemon.output_rate_hz"
        );
        assert_eq!(
            key_of(with_daemon("reorder_window_ms = -1")),
            "daemon.reorder_window_ms"
        );
        assert_eq!(
            key_of(with_daemon("odometry_timeout_s = 5")),
            "daemon.odometry_timeout_s"
        );
        assert_eq!(
            key_of(with_daemon("contact_release_fraction = 1.5")),
            "daemon.contact_release_fraction"
        );
        assert_eq!(
            key_of(with_daemon("autopilot = \"udp:1.2.3.4:5\"")),
            "daemon.autopilot"
        );
        assert_eq!(
            key_of(with_daemon("autopilot = \"udpin:0.0.0.0:70000\"")),
            "daemon.autopilot"
        );
        assert_eq!(
            key_of(with_daemon("outputs = [\"udpout:host\"]")),
            "daemon.outputs[0]"
        );
        assert_eq!(
            key_of(with_daemon("component_id = 0")),
            "daemon.component_id"
        );
    }
}
