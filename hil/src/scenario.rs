//! Scenario files (`hil/scenarios/*.toml`): which truth vehicle flies, the config the
//! estimator is given, how this flight's vehicle differs from its truth vehicle, the wind,
//! the touch, the trajectory and the sensor rates of one simulated flight.
//!
//! The truth vehicle ([`crate::truth::TruthVehicle`], `hil/vehicles/*.toml`) is all the
//! world knows of the vehicle; the estimator's config is loaded for the estimator alone.
//!
//! Parsing uses serde with `deny_unknown_fields` everywhere, so a misspelt key is an error
//! that names it; [`Scenario::validate`] then checks every value and names the offending
//! key (`trajectory.execute[1].speeds[3]`, `wind[0].exit_speed`, …). Times in `wind` and
//! `touch` schedules are seconds since the simulator's boot (t = 0, on the ground).
//!
//! ```toml
//! name = "hover"
//! truth_vehicle = "hil/vehicles/hexa_guarded.toml"   # relative to the repository root
//! config = "config/hexarotor.toml"                   # what the estimator is given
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
use crate::truth::{TruthVehicle, TruthVehicleError};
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
    /// A file named by the scenario was not found.
    #[error(
        "{file}: key `{key}`: {path} not found relative to the scenario or any parent directory"
    )]
    NotFound {
        /// The scenario file.
        file: PathBuf,
        /// The key that names it (`config`, `truth_vehicle`).
        key: &'static str,
        /// The path as written.
        path: PathBuf,
    },
    /// The estimator's config is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The truth vehicle is invalid.
    #[error(transparent)]
    TruthVehicle(#[from] TruthVehicleError),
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
    /// The truth vehicle file: what the simulated vehicle really is (relative to the
    /// repository root, or absolute).
    pub truth_vehicle: PathBuf,
    /// The config the estimator is given (relative to the repository root, or absolute);
    /// never read by the simulated world.
    pub config: PathBuf,
    /// Seed of every random process (overridable from the command line).
    #[serde(default)]
    pub seed: u64,
    /// Integration settings.
    #[serde(default)]
    pub sim: SimConfig,
    /// How this flight's vehicle differs from its truth vehicle.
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
    /// Whisker truth parameters for this flight (see [`crate::whisker::params`]): when
    /// given, they replace the truth vehicle's `[whisker_physics]` as a whole.
    #[serde(default)]
    pub whiskers: Option<WhiskerTruthParams>,
}

/// A scenario with its truth vehicle and the estimator's config loaded.
#[derive(Debug, Clone)]
pub struct LoadedScenario {
    /// The scenario.
    pub scenario: Scenario,
    /// The truth vehicle it names, with the scenario's `[whiskers]` applied.
    pub truth: TruthVehicle,
    /// The config the estimator is given.
    pub config: Config,
    /// Where the scenario was read from.
    pub file: PathBuf,
    /// Where the truth vehicle was read from.
    pub truth_file: PathBuf,
    /// Where the estimator's config was read from.
    pub config_file: PathBuf,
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

    /// Reads a scenario, the truth vehicle and the estimator's config it names.
    pub fn load(path: impl AsRef<Path>) -> Result<LoadedScenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let scenario = Self::from_toml_str(&text, path)?;
        let truth_file = resolve(path, "truth_vehicle", &scenario.truth_vehicle)?;
        let config_file = resolve(path, "config", &scenario.config)?;
        let mut truth = TruthVehicle::load(&truth_file)?;
        if let Some(w) = &scenario.whiskers {
            truth.whisker_physics = w.clone();
        }
        for o in &truth.whisker_physics.sensors {
            if !truth.whiskers.iter().any(|w| w.id == o.id) {
                return Err(ScenarioError::Invalid {
                    file: path.to_path_buf(),
                    key: "whiskers.sensors.id".into(),
                    message: format!(
                        "no whisker with id {} on the truth vehicle {}",
                        o.id,
                        truth_file.display()
                    ),
                });
            }
        }
        let config = Config::load(&config_file)?;
        Ok(LoadedScenario {
            scenario,
            truth,
            config,
            file: path.to_path_buf(),
            truth_file,
            config_file,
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
        if let Some(w) = &self.whiskers {
            w.validate().map_err(|e| match e {
                WhiskerError::Param { key, message } => (format!("whiskers.{key}"), message),
                other => ("whiskers".to_string(), other.to_string()),
            })?;
        }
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

/// Finds a file a scenario names under `key`: absolute as written, else relative to the
/// first directory, from the scenario's own upwards, that contains it (so
/// `config/hexarotor.toml` resolves from `hil/scenarios/x.toml` to the repository root).
pub fn resolve(
    scenario_file: &Path,
    key: &'static str,
    path: &Path,
) -> Result<PathBuf, ScenarioError> {
    let not_found = || ScenarioError::NotFound {
        file: scenario_file.to_path_buf(),
        key,
        path: path.to_path_buf(),
    };
    if path.is_absolute() {
        return if path.is_file() {
            Ok(path.to_path_buf())
        } else {
            Err(not_found())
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
    start
        .ancestors()
        .map(|dir| dir.join(path))
        .find(|c| c.is_file())
        .ok_or_else(not_found)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
truth_vehicle = "hil/vehicles/hexa_guarded.toml"
config = "config/hexarotor.toml"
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
        assert_eq!(s.truth.rotor_drag, None);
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
    fn files_resolve_from_scenario_directory_upwards() {
        let s = Scenario::from_toml_str(MINIMAL, "t.toml").unwrap();
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/x.toml");
        let p = resolve(&here, "config", &s.config).unwrap();
        assert!(p.ends_with("config/hexarotor.toml") && p.is_file());
        let p = resolve(&here, "truth_vehicle", &s.truth_vehicle).unwrap();
        assert!(p.ends_with("hil/vehicles/hexa_guarded.toml") && p.is_file());
        let e = resolve(&here, "config", Path::new("config/nope.toml")).unwrap_err();
        assert!(matches!(e, ScenarioError::NotFound { key: "config", .. }));
        assert!(e.to_string().contains("key `config`"), "{e}");
    }
}
