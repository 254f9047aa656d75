//! Truth vehicles (`hil/vehicles/*.toml`): what a simulated vehicle really is — its rigid
//! body, rotors, airframe drag, whisker mounting and whisker physics — kept apart from the
//! config the estimator is given. A scenario names one truth vehicle and, separately, the
//! estimator's config; nothing of the simulated world is ever read from the latter, so a
//! config written by `sysid` (or a user's mistake in it) moves the estimate, never the truth.
//!
//! The airframe sections use the same schema as a whiskerd config (`[vehicle]`, `[drag]`,
//! `[[rotors]]`, `[[whiskers]]`, checked by the same rules), read as the *real* values:
//! `thrust_max` is what the rotor really gives at full output, `[[whiskers]] coeff` the
//! rod's real c_i. The estimator-model keys of `[[whiskers]]` (`wash_coeff`, `rod_length`,
//! `mass_coeff`) are not used: the truth's rod, magnet and propeller wash are in
//! `[whisker_physics]` ([`WhiskerTruthParams`]). Two tables carry what the config schema
//! has no key for:
//!
//! ```toml
//! [airframe]
//! body_drag_share = 0.4        # share of the isotropic drag acting at the CoM [-]
//! motor_time_constant = 0.02   # rotor-speed time constant [s]
//! [whisker_physics]
//! natural_frequency_hz = 20.0  # any key of the whisker truth parameters
//! ```
//!
//! The simulated airframe's drag is isotropic (`eq:drag_force`) plus rotor drag
//! (`[drag] rotor_drag_coeff`); `quadratic = "body_axes"` is refused.

use crate::whisker::WhiskerTruthParams;
use serde::{Deserialize, Serialize};
use std::path::Path;
use whiskerd::config::{
    validate_airframe, ConfigError, DragConfig, QuadraticDrag, RotorConfig, VehicleConfig,
    WhiskerConfig,
};

/// The text of `hil/vehicles/hexa_guarded.toml`.
const HEXA_GUARDED: &str = include_str!("../vehicles/hexa_guarded.toml");

/// A truth vehicle file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthVehicle {
    /// What the vehicle is (free text).
    #[serde(default)]
    pub description: String,
    /// Real mass, inertia, gravity and air density.
    pub vehicle: VehicleConfig,
    /// Real airframe drag: isotropic μ1, μ2 and the rotor-drag coefficient.
    pub drag: DragConfig,
    /// The real rotors, in the autopilot's output order.
    pub rotors: Vec<RotorConfig>,
    /// The whiskers as mounted, with their real c_i.
    #[serde(default)]
    pub whiskers: Vec<WhiskerConfig>,
    /// Airframe truth the config schema has no key for.
    #[serde(default)]
    pub airframe: AirframeTruth,
    /// Rod, magnet, chip and propeller-wash truth of the whiskers.
    #[serde(default)]
    pub whisker_physics: WhiskerTruthParams,
}

/// `[airframe]`: airframe truth beyond the config schema.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct AirframeTruth {
    /// Share of the isotropic drag (μ1, μ2) acting on the central body [-], the rest split
    /// equally over the rotor units at their hubs (see [`crate::aero`]). Default 0.4: of a
    /// guarded hexarotor's frontal area the central body is about two fifths. Range 0–1.
    pub body_drag_share: f64,
    /// Motor (rotor speed) time constant τ_m [s]. Default 0.02, > 0.
    pub motor_time_constant: f64,
}

impl Default for AirframeTruth {
    fn default() -> Self {
        Self {
            body_drag_share: 0.4,
            motor_time_constant: 0.02,
        }
    }
}

/// Why a truth vehicle could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TruthVehicleError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Io {
        /// The file.
        file: std::path::PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, wrong type, missing key.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: std::path::PathBuf,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// A value is out of range (the config rules, or the keys of this file).
    #[error(transparent)]
    Invalid(#[from] ConfigError),
}

impl TruthVehicle {
    /// Parses and checks TOML text; `file` is used in error messages.
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<Self, TruthVehicleError> {
        let file = file.as_ref();
        let t: TruthVehicle = toml::from_str(text).map_err(|e| TruthVehicleError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        t.validate(file)?;
        Ok(t)
    }

    /// The project's simulated hexarotor, `hil/vehicles/hexa_guarded.toml` (embedded).
    pub fn hexa_guarded() -> Result<Self, TruthVehicleError> {
        Self::from_toml_str(HEXA_GUARDED, "hil/vehicles/hexa_guarded.toml")
    }

    /// Reads and checks a truth vehicle file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, TruthVehicleError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| TruthVehicleError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Checks every value (the config's airframe rules, then this file's own keys).
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        validate_airframe(
            &self.vehicle,
            &self.drag,
            &self.rotors,
            &self.whiskers,
            file,
        )?;
        let bad = |key: &str, message: String| ConfigError::Invalid {
            file: file.to_path_buf(),
            key: key.to_string(),
            message,
        };
        if self.drag.quadratic != QuadraticDrag::Isotropic {
            return Err(bad(
                "drag.quadratic",
                "the simulated airframe's drag is isotropic; only \"isotropic\" is simulated"
                    .into(),
            ));
        }
        let a = &self.airframe;
        if !(a.body_drag_share.is_finite() && (0.0..=1.0).contains(&a.body_drag_share)) {
            return Err(bad(
                "airframe.body_drag_share",
                format!("must be within [0, 1], got {}", a.body_drag_share),
            ));
        }
        if !(a.motor_time_constant.is_finite() && a.motor_time_constant > 0.0) {
            return Err(bad(
                "airframe.motor_time_constant",
                format!("must be a finite number > 0, got {}", a.motor_time_constant),
            ));
        }
        self.whisker_physics
            .validate()
            .map_err(|e| bad("whisker_physics", e.to_string()))?;
        Ok(())
    }

    /// The inertia tensor J as a matrix [kg m²].
    pub fn inertia(&self) -> nalgebra::Matrix3<f64> {
        self.vehicle.inertia()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = HEXA_GUARDED;

    #[test]
    fn the_shipped_truth_vehicle_loads() {
        let t = TruthVehicle::from_toml_str(SHIPPED, "hexa_guarded.toml").unwrap();
        assert_eq!(t.rotors.len(), 6);
        assert_eq!(t.whiskers.len(), 4);
        assert_eq!((t.drag.mu1, t.drag.mu2), (0.20, 0.07));
    }

    #[test]
    fn every_truth_vehicle_in_the_repository_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("vehicles");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let t = TruthVehicle::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert!(!t.description.is_empty(), "{}", p.display());
                n += 1;
            }
        }
        assert!(n >= 2, "{n} truth vehicles");
        // SITL's hexa: its hover output 0.39 on its curve holds its 3 kg.
        let t = TruthVehicle::load(dir.join("ardupilot_sitl_hexa.toml")).unwrap();
        let f = t.rotors[0].thrust_model_factor;
        let hover: f64 = t
            .rotors
            .iter()
            .map(|r| r.thrust_max * ((1.0 - f) * 0.39 + f * 0.39 * 0.39))
            .sum();
        assert!((hover - 3.0 * 9.80665).abs() < 0.01, "{hover}");
    }

    #[test]
    fn its_errors_name_the_key() {
        for (from, to, key) in [
            (
                "body_drag_share = 0.4",
                "body_drag_share = 1.5",
                "airframe.body_drag_share",
            ),
            ("mass = 1.31", "mass = -1.0", "vehicle.mass"),
            ("[airframe]", "[airframe]\nfilter_gain = 1.0", "filter_gain"),
            (
                "quadratic = \"isotropic\"",
                "quadratic = \"body_axes\"",
                "drag.quadratic",
            ),
        ] {
            assert!(SHIPPED.contains(from), "{from}");
            let e = TruthVehicle::from_toml_str(&SHIPPED.replace(from, to), "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{to}: {e}");
        }
    }
}
