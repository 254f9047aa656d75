//! Scenario files (`hil/scenarios/*.toml`): which vehicle, how the truth differs from its
//! config, the wind, the touch, the trajectory and the sensor rates of one simulated
//! flight.
//!
//! Parsing uses serde with `deny_unknown_fields` everywhere, so a misspelt key is an error
//! that names it; [`Scenario::validate`] then checks every value and names the offending
//! key (`trajectory.execute[1].speeds[3]`, `wind[0].exit_speed`, …). Times in `wind` and
//! `touch` schedules are seconds since the simulator's boot (t = 0, on the ground).
//!
//! ```toml
//! name = "hover"
//! vehicle = "config/hexarotor.toml"   # relative to the repository root
//! seed = 1
//! [truth]
//! thrust_scale = 0.9
//! [trajectory]
//! altitude = 1.5
//! [[trajectory.execute]]
//! kind = "hover"
//! duration = 10.0
//! [[wind]]
//! kind = "constant"
//! velocity_ned = [2.0, 0.0, 0.0]
//! ```

use crate::controller::ControllerGains;
use crate::imu::ImuConfig;
use crate::odometry::OdometryConfig;
use crate::touch::TouchSpec;
use crate::trajectory::TrajectoryConfig;
use crate::vehicle::TruthConfig;
use crate::whisker::{WhiskerError, WhiskerTruthParams};
use crate::wind::WindSource;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use whiskerd::config::{Config, ConfigError};

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Io {
        /// The scenario file.
        file: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, wrong type, missing key.
    #[error("{file}: {message}")]
    Parse {
        /// The scenario file.
        file: PathBuf,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// A value is out of range.
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        /// The scenario file.
        file: PathBuf,
        /// Dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The vehicle config named by the scenario was not found.
    #[error(
        "{file}: key `vehicle`: {path} not found relative to the scenario or any parent directory"
    )]
    VehicleNotFound {
        /// The scenario file.
        file: PathBuf,
        /// The path as written.
        path: PathBuf,
    },
    /// The vehicle config is invalid.
    #[error(transparent)]
    Vehicle(#[from] ConfigError),
}

/// Integration settings (`[sim]`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics (RK4) rate [Hz], ≥ 500.
    pub rate_hz: f64,
    /// Flight-controller rate [Hz]; must divide `rate_hz`.
    pub controller_rate_hz: f64,
    /// Stop after this long even if the vehicle has not landed [s].
    pub max_duration: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            controller_rate_hz: 500.0,
            max_duration: 3600.0,
        }
    }
}

/// Sensor rates and noise (`[sensors]`).
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// The IMU.
    pub imu: ImuConfig,
    /// Odometry.
    pub odometry: OdometryConfig,
    /// Rate of the truth message in recordings [Hz] (≥ 50).
    pub truth_rate_hz: Option<f64>,
    /// Rate at which whisker readings are published (WHISKER_RAW) [Hz] (default 50, the
    /// paper's sensor driver rate).
    pub whisker_rate_hz: Option<f64>,
}

impl SensorsConfig {
    /// The truth message rate [Hz] (default 50).
    pub fn truth_rate(&self) -> f64 {
        self.truth_rate_hz.unwrap_or(50.0)
    }

    /// The whisker publication rate [Hz] (default 50).
    pub fn whisker_rate(&self) -> f64 {
        self.whisker_rate_hz.unwrap_or(50.0)
    }
}

/// One scenario file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What the flight is for.
    #[serde(default)]
    pub description: String,
    /// Vehicle config path, relative to the repository root (or absolute).
    pub vehicle: PathBuf,
    /// Seed of every random process (overridable from the command line).
    #[serde(default)]
    pub seed: u64,
    /// Integration settings.
    #[serde(default)]
    pub sim: SimConfig,
    /// How the truth vehicle differs from its config.
    #[serde(default)]
    pub truth: TruthConfig,
    /// Flight-controller gains.
    #[serde(default)]
    pub controller: ControllerGains,
    /// The flight.
    pub trajectory: TrajectoryConfig,
    /// Wind sources (superposed).
    #[serde(default)]
    pub wind: Vec<WindSource>,
    /// Interaction forces (superposed).
    #[serde(default)]
    pub touch: Vec<TouchSpec>,
    /// Sensor settings.
    #[serde(default)]
    pub sensors: SensorsConfig,
    /// Truth parameters of the whisker sensors (see [`crate::whisker::params`]).
    #[serde(default)]
    pub whiskers: WhiskerTruthParams,
}

/// A scenario with its vehicle config loaded.
#[derive(Debug, Clone)]
pub struct LoadedScenario {
    /// The scenario.
    pub scenario: Scenario,
    /// The vehicle config it names.
    pub vehicle: Config,
    /// Where the scenario was read from.
    pub file: PathBuf,
    /// Where the vehicle config was read from.
    pub vehicle_file: PathBuf,
}

impl Scenario {
    /// Parses and validates TOML text; `file` is used in error messages.
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let file = file.as_ref();
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        s.validate()
            .map_err(|(key, message)| ScenarioError::Invalid {
                file: file.to_path_buf(),
                key,
                message,
            })?;
        Ok(s)
    }

    /// Reads a scenario and the vehicle config it names.
    pub fn load(path: impl AsRef<Path>) -> Result<LoadedScenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let scenario = Self::from_toml_str(&text, path)?;
        let vehicle_file = scenario.resolve_vehicle(path)?;
        let vehicle = Config::load(&vehicle_file)?;
        Ok(LoadedScenario {
            scenario,
            vehicle,
            file: path.to_path_buf(),
            vehicle_file,
        })
    }

    /// Finds the vehicle config: absolute as written, else relative to the first
    /// directory, from the scenario's own upwards, that contains it (so
    /// `config/hexarotor.toml` resolves from `hil/scenarios/x.toml` to the repo root).
    pub fn resolve_vehicle(&self, scenario_file: &Path) -> Result<PathBuf, ScenarioError> {
        if self.vehicle.is_absolute() {
            return if self.vehicle.exists() {
                Ok(self.vehicle.clone())
            } else {
                Err(ScenarioError::VehicleNotFound {
                    file: scenario_file.to_path_buf(),
                    path: self.vehicle.clone(),
                })
            };
        }
        let start = scenario_file
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    p
                }
            })
            .unwrap_or(Path::new("."));
        let start = start.canonicalize().unwrap_or_else(|_| start.to_path_buf());
        for dir in start.ancestors() {
            let c = dir.join(&self.vehicle);
            if c.is_file() {
                return Ok(c);
            }
        }
        Err(ScenarioError::VehicleNotFound {
            file: scenario_file.to_path_buf(),
            path: self.vehicle.clone(),
        })
    }

    /// Checks every value; the error is (dotted key, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        if self.name.trim().is_empty() {
            return Err(("name".into(), "must not be empty".into()));
        }
        let s = &self.sim;
        if !(s.rate_hz.is_finite() && s.rate_hz >= 500.0) {
            return Err((
                "sim.rate_hz".into(),
                format!("must be ≥ 500 Hz, got {}", s.rate_hz),
            ));
        }
        if !(s.controller_rate_hz.is_finite() && s.controller_rate_hz > 0.0) {
            return Err(("sim.controller_rate_hz".into(), "must be > 0".into()));
        }
        let ratio = s.rate_hz / s.controller_rate_hz;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return Err((
                "sim.controller_rate_hz".into(),
                format!("must divide sim.rate_hz ({})", s.rate_hz),
            ));
        }
        if !(s.max_duration.is_finite() && s.max_duration > 0.0) {
            return Err(("sim.max_duration".into(), "must be > 0".into()));
        }
        self.truth.validate()?;
        self.controller.validate()?;
        self.trajectory.validate()?;
        for (i, w) in self.wind.iter().enumerate() {
            w.validate(&format!("wind[{i}]"))?;
        }
        for (i, t) in self.touch.iter().enumerate() {
            t.validate(&format!("touch[{i}]"))?;
        }
        self.sensors.imu.validate("sensors.imu")?;
        self.sensors.odometry.validate("sensors.odometry")?;
        for (k, r) in [
            ("sensors.imu.rate_hz", self.sensors.imu.rate_hz),
            ("sensors.odometry.rate_hz", self.sensors.odometry.rate_hz),
        ] {
            if r > s.rate_hz {
                return Err((
                    k.into(),
                    format!("must not exceed sim.rate_hz ({})", s.rate_hz),
                ));
            }
        }
        let wr = self.sensors.whisker_rate();
        if !(wr.is_finite() && wr > 0.0 && wr <= s.rate_hz) {
            return Err((
                "sensors.whisker_rate_hz".into(),
                format!("must be within (0, sim.rate_hz], got {wr}"),
            ));
        }
        self.whiskers.validate().map_err(|e| match e {
            WhiskerError::Param { key, message } => (format!("whiskers.{key}"), message),
            other => ("whiskers".to_string(), other.to_string()),
        })?;
        let tr = self.sensors.truth_rate();
        if !(tr.is_finite() && tr >= 50.0 && tr <= s.rate_hz) {
            return Err((
                "sensors.truth_rate_hz".into(),
                format!("must be within [50, sim.rate_hz], got {tr}"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
vehicle = "config/hexarotor.toml"
[trajectory]
[[trajectory.execute]]
kind = "hover"
duration = 2.0
"#;

    #[test]
    fn minimal_scenario_defaults() {
        let s = Scenario::from_toml_str(MINIMAL, "t.toml").unwrap();
        assert_eq!(s.sim.rate_hz, 1000.0);
        assert_eq!(s.truth.thrust_scale, 1.0);
        assert!(s.truth.rotor_drag > 0.0);
        assert_eq!(s.sensors.imu.rate_hz, 200.0);
        assert_eq!(s.sensors.truth_rate(), 50.0);
    }

    fn parse_err(text: &str) -> String {
        match Scenario::from_toml_str(text, "t.toml") {
            Err(ScenarioError::Parse { message, .. }) => message,
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    fn invalid_key(text: &str) -> String {
        match Scenario::from_toml_str(text, "t.toml") {
            Err(ScenarioError::Invalid { key, .. }) => key,
            other => panic!("expected an invalid value, got {other:?}"),
        }
    }

    #[test]
    fn typos_are_named() {
        let m = parse_err(&MINIMAL.replace("duration = 2.0", "duraton = 2.0"));
        assert!(m.contains("duraton"), "{m}");
        let m = parse_err(&format!("{MINIMAL}\n[truth]\nthrust_scal = 0.9\n"));
        assert!(m.contains("thrust_scal"), "{m}");
        let m = parse_err(&format!(
            "{MINIMAL}\n[[wind]]\nkind = \"blower\"\nposition_ned = [0.0, 0.0, 0.0]\ndirection_ned = [1.0, 0.0, 0.0]\nexit_speed = 40.0\nnozzle_diameter = 0.05\nspred = 0.1\n"
        ));
        assert!(m.contains("spred"), "{m}");
        let m = parse_err(&format!("{MINIMAL}\n[[wind]]\nkind = \"hurricane\"\n"));
        assert!(m.contains("hurricane"), "{m}");
        let m = parse_err(&format!("{MINIMAL}\n[sensors.imu]\nrate = 100.0\n"));
        assert!(m.contains("rate"), "{m}");
    }

    #[test]
    fn bad_values_are_named() {
        assert_eq!(
            invalid_key(&format!("{MINIMAL}\n[sim]\nrate_hz = 200.0\n")),
            "sim.rate_hz"
        );
        assert_eq!(
            invalid_key(&format!("{MINIMAL}\n[sim]\ncontroller_rate_hz = 300.0\n")),
            "sim.controller_rate_hz"
        );
        assert_eq!(
            invalid_key(&format!("{MINIMAL}\n[truth]\nthrust_scale = -0.9\n")),
            "truth.thrust_scale"
        );
        assert_eq!(
            invalid_key(&MINIMAL.replace("duration = 2.0", "duration = -2.0")),
            "trajectory.execute[0].duration"
        );
        let circle = MINIMAL.replace(
            "kind = \"hover\"\nduration = 2.0",
            "kind = \"circle\"\ncenter = [0.0, 0.0]\nradius = 1.0\nspeeds = [1.0, 5.0]\nlaps = 1.0",
        );
        assert_eq!(invalid_key(&circle), "trajectory.execute[0].speeds[1]");
        assert_eq!(
            invalid_key(
                &circle
                    .replace("laps = 1.0", "laps = 1.0\nduration = 3.0")
                    .replace("5.0]", "2.0]")
            ),
            "trajectory.execute[0].laps"
        );
        assert_eq!(
            invalid_key(&format!(
                "{MINIMAL}\n[[touch]]\nkind = \"ramp\"\ndirection_ned = [0.0, 1.0, 0.0]\nstart = 5.0\nduration = 0.0\nmagnitude = 4.0\n"
            )),
            "touch[0].duration"
        );
        assert_eq!(
            invalid_key(&format!("{MINIMAL}\n[sensors]\ntruth_rate_hz = 10.0\n")),
            "sensors.truth_rate_hz"
        );
    }

    #[test]
    fn vehicle_resolves_from_scenario_directory_upwards() {
        let s = Scenario::from_toml_str(MINIMAL, "t.toml").unwrap();
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/x.toml");
        let p = s.resolve_vehicle(&here).unwrap();
        assert!(p.ends_with("config/hexarotor.toml") && p.is_file());
        let mut s2 = s.clone();
        s2.vehicle = PathBuf::from("config/nope.toml");
        assert!(matches!(
            s2.resolve_vehicle(&here),
            Err(ScenarioError::VehicleNotFound { .. })
        ));
    }
}
