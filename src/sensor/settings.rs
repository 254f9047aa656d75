//! The `[sensors]` section of the configuration file: chip settings, sampling rate,
//! outlier rejection, health and calibration. Every key is optional; the defaults are
//! documented per field (unit, default, range).
//!
//! ```toml
//! [sensors]
//! rate_hz = 50.0                # sampling rate of all whiskers [Hz], (0, 200]
//! gain_sel = 7                  # MLX90393 GAIN_SEL 0..=7
//! hallconf = 0xC                # 0x0 or 0xC
//! res = [2, 2, 2]               # RES_X/Y/Z 0..=3
//! osr = 1                       # OSR 0..=3
//! osr2 = 0                      # OSR2 0..=3
//! dig_filt = 3                  # DIG_FILT 0..=7
//! mux_address = 0x70            # TCA9548A address for sensors with i2c.mux_channel
//! outlier_threshold_ut = 1000.0 # reject if any |b_i − lowpass_i| exceeds this [µT]
//! outlier_lowpass_alpha = 0.5   # low-pass gain per sample, (0, 1]
//! fail_after = 5                # K consecutive failures mark a sensor failed
//! retry_backoff_max_s = 2.0     # longest wait between retries of a failed sensor [s]
//! stuck_window = 25             # identical raw readings while moving = stuck [samples]
//! calibration_file = "whisker-calibration.toml"
//! calibration_samples = 100     # readings averaged by `whiskerd calibrate`
//! calibration_max_spread_rad = 0.005  # per-axis σ of θ above this: vehicle moved
//! min_field_ut = 500.0          # |b| below this: no magnet, dead sensor [µT]
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::sensor::mlx90393::{self, Axes, HallConf, Resolution};

/// Sensor sampling and processing settings.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// Sampling rate of all whiskers [Hz]. Default 50 (the paper's rate); (0, 200].
    pub rate_hz: f64,
    /// MLX90393 GAIN_SEL, 0..=7. Default 7 (lowest gain, widest range).
    pub gain_sel: u8,
    /// HALLCONF, 0x0 or 0xC. Default 0xC.
    pub hallconf: u8,
    /// RES_X, RES_Y, RES_Z, each 0..=3. Default [2, 2, 2] (±19.7 mT XY, ±31.7 mT Z at gain 7).
    #[serde(deserialize_with = "crate::config::exact::array")]
    pub res: [u8; 3],
    /// Magnetic oversampling OSR, 0..=3. Default 1.
    pub osr: u8,
    /// Temperature oversampling OSR2, 0..=3. Default 0.
    pub osr2: u8,
    /// Digital filter DIG_FILT, 0..=7. Default 3 (4.9 ms for x, y, z, t with OSR 1).
    pub dig_filt: u8,
    /// TCA9548A address for sensors with `i2c.mux_channel`, 0x70..=0x77. Default 0x70.
    pub mux_address: u8,
    /// Outlier gate: a reading is rejected if any component differs from its low-pass
    /// value by more than this [µT]. Default 1000 (a 2 mT corruption spike in any direction
    /// has a component above it; a genuine 2 mT step passes on the 2nd sample); > 0.
    pub outlier_threshold_ut: f64,
    /// Low-pass gain α per sample (lp ← lp + α (b − lp)), (0, 1]. Default 0.5.
    pub outlier_lowpass_alpha: f64,
    /// K: consecutive failed readings after which a sensor is marked failed. Default 5; ≥ 1.
    pub fail_after: u32,
    /// Longest wait between retries of a failed sensor [s] (the wait doubles from one
    /// sample period). Default 2; > 0.
    pub retry_backoff_max_s: f64,
    /// Identical raw readings over this many samples while the vehicle moves mark the
    /// sensor stuck. Default 25 (0.5 s at 50 Hz); ≥ 2.
    pub stuck_window: u32,
    /// Offset calibration file (written by `whiskerd calibrate`, loaded by the daemon).
    /// Relative paths are relative to the configuration file. Default: none (zero offsets).
    pub calibration_file: Option<PathBuf>,
    /// Readings averaged per sensor for the calibration. Default 100; ≥ 10.
    pub calibration_samples: u32,
    /// A calibration is rejected if the standard deviation of θ_x or θ_y exceeds this
    /// [rad] (the vehicle moved). Default 0.005; > 0.
    pub calibration_max_spread_rad: f64,
    /// |b| below this means no magnet in view: a dead sensor [µT]. Default 500; ≥ 0.
    pub min_field_ut: f64,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsConfig {
            rate_hz: 50.0,
            gain_sel: 7,
            hallconf: 0xC,
            res: [2, 2, 2],
            osr: 1,
            osr2: 0,
            dig_filt: 3,
            mux_address: 0x70,
            outlier_threshold_ut: 1000.0,
            outlier_lowpass_alpha: 0.5,
            fail_after: 5,
            retry_backoff_max_s: 2.0,
            stuck_window: 25,
            calibration_file: None,
            calibration_samples: 100,
            calibration_max_spread_rad: 0.005,
            min_field_ut: 500.0,
        }
    }
}

impl SensorsConfig {
    /// The chip configuration these settings describe (burst settings unused by the
    /// synchronous sampler: burst every sample period).
    pub fn chip_config(&self) -> Result<mlx90393::Config, String> {
        let hallconf = HallConf::from_bits(u16::from(self.hallconf))
            .ok_or_else(|| format!("hallconf must be 0x0 or 0xC, got 0x{:X}", self.hallconf))?;
        if self.res.iter().any(|&r| r > 3) {
            return Err("res entries must be 0..=3".into());
        }
        let c = mlx90393::Config {
            gain_sel: self.gain_sel,
            hallconf,
            res: self.res.map(|r| Resolution::from_bits(u16::from(r))),
            osr: self.osr,
            osr2: self.osr2,
            dig_filt: self.dig_filt,
            burst_data_rate: 1,
            burst_axes: Axes::XYZT,
        };
        c.validate().map_err(str::to_string)?;
        Ok(c)
    }

    /// The sample period [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The calibration file resolved against the configuration file's directory.
    pub fn calibration_path(&self, config_file: &Path) -> Option<PathBuf> {
        self.calibration_file.as_ref().map(|p| {
            if p.is_absolute() {
                p.clone()
            } else {
                config_file
                    .parent()
                    .unwrap_or_else(|| Path::new("."))
                    .join(p)
            }
        })
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let fail = |key: &str, message: String| {
            Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                key: format!("sensors.{key}"),
                message,
            })
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.rate_hz) && self.rate_hz <= 200.0) {
            return fail(
                "rate_hz",
                format!("must be within (0, 200], got {}", self.rate_hz),
            );
        }
        if self.gain_sel > 7 {
            return fail("gain_sel", format!("must be 0..=7, got {}", self.gain_sel));
        }
        if self.hallconf != 0x0 && self.hallconf != 0xC {
            return fail(
                "hallconf",
                format!("must be 0x0 or 0xC, got 0x{:X}", self.hallconf),
            );
        }
        if let Some(r) = self.res.iter().find(|&&r| r > 3) {
            return fail("res", format!("entries must be 0..=3, got {r}"));
        }
        if self.osr > 3 {
            return fail("osr", format!("must be 0..=3, got {}", self.osr));
        }
        if self.osr2 > 3 {
            return fail("osr2", format!("must be 0..=3, got {}", self.osr2));
        }
        if self.dig_filt > 7 {
            return fail("dig_filt", format!("must be 0..=7, got {}", self.dig_filt));
        }
        let chip = match self.chip_config() {
            Ok(c) => c,
            Err(m) => return fail("dig_filt", m),
        };
        let conv_s = f64::from(chip.conversion_time_us(Axes::XYZT)) * 1e-6;
        // The cycle needs the conversion plus bus time for starting and reading every
        // chip; keep the conversion under 80 % of the period.
        if conv_s > 0.8 * self.period_s() {
            return fail(
                "rate_hz",
                format!(
                    "a conversion with osr = {}, dig_filt = {} takes {:.1} ms, too long for \
                     {} Hz (period {:.1} ms): lower osr/dig_filt or rate_hz",
                    self.osr,
                    self.dig_filt,
                    conv_s * 1e3,
                    self.rate_hz,
                    self.period_s() * 1e3
                ),
            );
        }
        if !(0x70..=0x77).contains(&self.mux_address) {
            return fail(
                "mux_address",
                format!(
                    "0x{:02X} is not a TCA9548A address (0x70–0x77)",
                    self.mux_address
                ),
            );
        }
        if !pos(self.outlier_threshold_ut) {
            return fail(
                "outlier_threshold_ut",
                format!("must be > 0, got {}", self.outlier_threshold_ut),
            );
        }
        let a = self.outlier_lowpass_alpha;
        if !(a.is_finite() && a > 0.0 && a <= 1.0) {
            return fail(
                "outlier_lowpass_alpha",
                format!("must be within (0, 1], got {a}"),
            );
        }
        if self.fail_after == 0 {
            return fail("fail_after", "must be ≥ 1".into());
        }
        if !pos(self.retry_backoff_max_s) {
            return fail(
                "retry_backoff_max_s",
                format!("must be > 0, got {}", self.retry_backoff_max_s),
            );
        }
        if self.stuck_window < 2 {
            return fail(
                "stuck_window",
                format!("must be ≥ 2, got {}", self.stuck_window),
            );
        }
        if self.calibration_samples < 10 {
            return fail(
                "calibration_samples",
                format!("must be ≥ 10, got {}", self.calibration_samples),
            );
        }
        if !pos(self.calibration_max_spread_rad) {
            return fail(
                "calibration_max_spread_rad",
                format!("must be > 0, got {}", self.calibration_max_spread_rad),
            );
        }
        if !(self.min_field_ut.is_finite() && self.min_field_ut >= 0.0) {
            return fail(
                "min_field_ut",
                format!("must be ≥ 0, got {}", self.min_field_ut),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    const SHIPPED: &str = include_str!("../../config/hexarotor.toml");

    fn with_sensors(section: &str) -> Result<Config, ConfigError> {
        Config::from_toml_str(&format!("{SHIPPED}\n[sensors]\n{section}\n"), "t.toml")
    }

    fn key(r: Result<Config, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn absent_section_gives_documented_defaults() {
        let c = Config::from_toml_str(SHIPPED, "t.toml").unwrap();
        assert_eq!(c.sensors, SensorsConfig::default());
        assert_eq!(c.sensors.rate_hz, 50.0);
        assert_eq!(c.sensors.fail_after, 5);
        let chip = c.sensors.chip_config().unwrap();
        assert_eq!(
            chip,
            mlx90393::Config {
                burst_data_rate: 1,
                ..mlx90393::Config::default()
            }
        );
        // 4998 µs conversion fits the 20 ms period.
        assert_eq!(chip.conversion_time_us(Axes::XYZT), 4998);
    }

    #[test]
    fn values_are_read() {
        let c = with_sensors("rate_hz = 25.0\ngain_sel = 4\nres = [0, 1, 3]\nhallconf = 0x0\ncalibration_file = \"cal.toml\"").unwrap();
        assert_eq!(c.sensors.rate_hz, 25.0);
        let chip = c.sensors.chip_config().unwrap();
        assert_eq!(
            chip.res,
            [Resolution::Res0, Resolution::Res1, Resolution::Res3]
        );
        assert_eq!(chip.hallconf, HallConf::Hc0);
        assert_eq!(
            c.sensors
                .calibration_path(Path::new("/etc/whiskerd/vehicle.toml")),
            Some(PathBuf::from("/etc/whiskerd/cal.toml"))
        );
    }

    #[test]
    fn typo_is_named() {
        match with_sensors("rate_hzz = 50.0") {
            Err(ConfigError::Parse { message, .. }) => {
                assert!(message.contains("rate_hzz"), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn invalid_values_name_their_key() {
        assert_eq!(key(with_sensors("rate_hz = 0.0")), "sensors.rate_hz");
        assert_eq!(key(with_sensors("rate_hz = nan")), "sensors.rate_hz");
        assert_eq!(key(with_sensors("gain_sel = 8")), "sensors.gain_sel");
        assert_eq!(key(with_sensors("hallconf = 5")), "sensors.hallconf");
        assert_eq!(key(with_sensors("res = [2, 4, 2]")), "sensors.res");
        assert_eq!(
            key(with_sensors("osr = 0\ndig_filt = 1")),
            "sensors.dig_filt"
        );
        assert_eq!(
            key(with_sensors("mux_address = 0x60")),
            "sensors.mux_address"
        );
        assert_eq!(
            key(with_sensors("outlier_threshold_ut = -1.0")),
            "sensors.outlier_threshold_ut"
        );
        assert_eq!(
            key(with_sensors("outlier_lowpass_alpha = 1.5")),
            "sensors.outlier_lowpass_alpha"
        );
        assert_eq!(key(with_sensors("fail_after = 0")), "sensors.fail_after");
        assert_eq!(
            key(with_sensors("stuck_window = 1")),
            "sensors.stuck_window"
        );
        assert_eq!(
            key(with_sensors("calibration_samples = 3")),
            "sensors.calibration_samples"
        );
        assert_eq!(
            key(with_sensors("min_field_ut = -3.0")),
            "sensors.min_field_ut"
        );
    }

    #[test]
    fn conversion_must_fit_the_period() {
        // OSR 3, DIG_FILT 7: 3 · (67 + 512 · 130) µs ≈ 200 ms per reading.
        let r = with_sensors("osr = 3\ndig_filt = 7");
        match r {
            Err(ConfigError::Invalid { key, message, .. }) => {
                assert_eq!(key, "sensors.rate_hz");
                assert!(message.contains("too long"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        // …but fine at 2 Hz (205 ms < 0.8 · 500 ms).
        assert!(with_sensors("osr = 3\ndig_filt = 7\nrate_hz = 2.0").is_ok());
    }
}
