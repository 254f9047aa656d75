//! Vehicle and filter configuration: the TOML schema, parsing and validation.
//!
//! One file (e.g. `config/hexarotor.toml`) describes the vehicle (mass, inertia, drag,
//! rotors, whiskers) and the filter tuning. Parsing uses serde with `deny_unknown_fields`,
//! so a typo in a key is an error that names the key; after parsing, [`Config::validate`]
//! checks the physics (positive mass, finite numbers, covariances > 0, unique sensor ids…).
//! Every error names the file, the key and what is wrong.
//!
//! Frames: body FRD, world NED, sensor frame S (z along the rod, base to tip). SI units.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod daemon;
pub mod exact;
pub use daemon::{AirflowChoice, DaemonConfig, SigningConfig, WhiskerSource};

/// A configuration error: which file, which key, what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Io {
        /// Path of the file.
        file: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, wrong type or missing key.
    #[error("{file}: {message}")]
    Parse {
        /// Path of the file.
        file: PathBuf,
        /// The TOML parser's message (names the key and the line).
        message: String,
    },
    /// The file parsed but a value is physically invalid.
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        /// Path of the file.
        file: PathBuf,
        /// Dotted key, e.g. `rotors[2].thrust_max`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// The whole configuration file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Rigid-body parameters.
    pub vehicle: VehicleConfig,
    /// Aerodynamic drag model (`eq:drag_force`).
    pub drag: DragConfig,
    /// The rotors, in the autopilot's output order.
    pub rotors: Vec<RotorConfig>,
    /// The whisker airflow sensors.
    #[serde(default)]
    pub whiskers: Vec<WhiskerConfig>,
    /// Filter tuning.
    pub filter: FilterConfig,
    /// Whisker sensor sampling and processing (optional; documented defaults).
    #[serde(default)]
    pub sensors: crate::sensor::settings::SensorsConfig,
    /// Daemon: links, estimation loop, recording (optional, see [`DaemonConfig`]).
    #[serde(default)]
    pub daemon: DaemonConfig,
}

/// Rigid-body parameters of the vehicle (`eq:mav_dynamic_model`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Free-text name.
    #[serde(default)]
    pub name: String,
    /// Mass m [kg].
    pub mass: f64,
    /// Inertia tensor J in body FRD [kg m²], row-major 3×3.
    #[serde(deserialize_with = "exact::matrix")]
    pub inertia: [[f64; 3]; 3],
    /// Gravitational acceleration g [m/s²].
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Air density ρ [kg/m³].
    #[serde(default = "default_air_density")]
    pub air_density: f64,
}

fn default_gravity() -> f64 {
    9.80665
}
fn default_air_density() -> f64 {
    1.225
}

/// Aerodynamic drag of the airframe.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DragConfig {
    /// Linear isotropic drag coefficient μ1 [N/(m/s)] (`eq:drag_force`).
    pub mu1: f64,
    /// Quadratic isotropic drag coefficient μ2 [N/(m/s)²] (`eq:drag_force`).
    pub mu2: f64,
    /// Rotor (momentum) drag coefficient k_rd [N/(N·m/s)] (issue 7, PX4's MCOEF): in-plane
    /// force per newton of total thrust per m/s of in-plane airflow
    /// ([`crate::model::rotor_drag_w`]). 0 gives the paper's isotropic-only model.
    #[serde(default)]
    pub rotor_drag_coeff: f64,
    /// The form of the μ2 term ([`QuadraticDrag`]); default the paper's isotropic form.
    #[serde(default)]
    pub quadratic: QuadraticDrag,
}

/// The form of the quadratic (bluff-body) drag term.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QuadraticDrag {
    /// Along the relative airflow, `μ2 |v_inf| v_inf` (`eq:drag_force`): a body whose
    /// frontal area is the same from every direction.
    #[default]
    Isotropic,
    /// Per body axis, `μ2 (v_x |v_x|, v_y |v_y|, v_z |v_z|)` of the body-frame airflow: the
    /// form of ArduPilot's EKF3 and PX4's ekf2 ballistic-coefficient drag models (and of
    /// ArduPilot's SITL airframe), a box-like body whose drag force leans towards its axes.
    BodyAxes,
}

/// Spin direction of a rotor seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Clockwise seen from above: reaction torque is negative about z_B (FRD).
    Cw,
    /// Counter-clockwise seen from above: reaction torque is positive about z_B (FRD).
    Ccw,
}

impl Spin {
    /// Sign of the yaw reaction torque about +z_B (down) per unit thrust.
    pub fn yaw_sign(self) -> f64 {
        match self {
            Spin::Cw => -1.0,
            Spin::Ccw => 1.0,
        }
    }
}

/// One rotor: geometry, thrust curve and PWM range.
///
/// Thrust from normalized throttle u ∈ [0, 1] follows PX4's `THR_MDL_FAC` model:
/// `T(u) = thrust_max · ((1 − f) u + f u²)` with `f = thrust_model_factor`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RotorConfig {
    /// Rotor hub position in body FRD [m].
    #[serde(deserialize_with = "exact::array")]
    pub position_b: [f64; 3],
    /// Spin direction seen from above.
    pub spin: Spin,
    /// Thrust at full throttle [N].
    pub thrust_max: f64,
    /// Thrust-curve shape factor f ∈ [0, 1] (0: linear, 1: quadratic in throttle).
    pub thrust_model_factor: f64,
    /// Yaw reaction torque per unit thrust k_m [m] (N·m per N).
    pub yaw_torque_coeff: f64,
    /// PWM pulse width at zero throttle [µs].
    #[serde(default = "default_pwm_min")]
    pub pwm_min: u16,
    /// PWM pulse width at full throttle [µs].
    #[serde(default = "default_pwm_max")]
    pub pwm_max: u16,
    /// Autopilot output channel (1-based, as in SERVO_OUTPUT_RAW servoN_raw).
    pub output_channel: u8,
}

fn default_pwm_min() -> u16 {
    1000
}
fn default_pwm_max() -> u16 {
    2000
}

/// Which magnet pole faces the rod (`eq:from_b_to_theta`: south up means use −b).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MagnetPolarity {
    /// North pole faces the rod: b_z > 0 at rest.
    NorthUp,
    /// South pole faces the rod: b_z < 0 at rest, −b is used.
    SouthUp,
}

impl MagnetPolarity {
    /// The factor applied to b before `eq:from_b_to_theta`.
    pub fn sign(self) -> f64 {
        match self {
            MagnetPolarity::NorthUp => 1.0,
            MagnetPolarity::SouthUp => -1.0,
        }
    }
}

/// Orientation of a sensor frame S relative to the body: R_B^S (S → B).
///
/// Give either both axes of S expressed in body FRD (`x_axis_b`, `z_axis_b`; y follows
/// right-handed) or a Hamilton quaternion `quat_wxyz` rotating S → B.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// The sensor's x axis expressed in body FRD: the direction towards which a tip tilt
    /// gives `θ_y > 0` (`eq:from_b_to_theta`). The magnetometer chip's own x axis is −x_S: it
    /// sits under the magnet, which swings opposite to the rod, so it is mounted turned by
    /// 180° about the rod ([`crate::model::earth_field_chip_ut`]).
    #[serde(default, deserialize_with = "exact::option_array")]
    pub x_axis_b: Option<[f64; 3]>,
    /// The sensor's z axis (the rod, base to tip) expressed in body FRD.
    #[serde(default, deserialize_with = "exact::option_array")]
    pub z_axis_b: Option<[f64; 3]>,
    /// Hamilton quaternion (w, x, y, z) rotating S → B.
    #[serde(default, deserialize_with = "exact::option_array")]
    pub quat_wxyz: Option<[f64; 4]>,
}

/// I2C location of a whisker's magnetometer.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct I2cLocation {
    /// Linux I2C device, e.g. `/dev/i2c-1`.
    pub bus: String,
    /// TCA9548A channel (0–7) if the sensor sits behind a mux.
    pub mux_channel: Option<u8>,
    /// 7-bit I2C address of the MLX90393 (0x0C–0x0F).
    pub address: u8,
}

/// One whisker airflow sensor.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WhiskerConfig {
    /// Unique sensor id (0-based; used in WHISKER_RAW.sensor_id).
    pub id: u8,
    /// Free-text name.
    #[serde(default)]
    pub name: String,
    /// Position of the sensor base (the spring's pivot) in body FRD, r_S_b [m].
    #[serde(deserialize_with = "exact::array")]
    pub position_b: [f64; 3],
    /// Orientation R_B^S.
    pub rotation: RotationSpec,
    /// Lumped coefficient c_i = ρ/2 c_D a_xy / (k l) [rad/(m/s)²] (sensor identification).
    pub coeff: f64,
    /// Propeller-wash coefficient κ_i [(m/s)/√N] (issue 7, [`crate::model::prop_wash_b`]):
    /// the induced velocity the sensor sees along +z_B is κ_i √(T / n) for a total thrust
    /// T shared by n rotors, as `whiskerd sysid whiskers` identifies it from hover segments.
    /// 0 (the default) gives the paper's `eq:whisker_measurement` without wash.
    #[serde(default)]
    pub wash_coeff: f64,
    /// Pivot to the fins' centre of pressure along the rod [m] (issue 7, beyond the paper):
    /// the airflow of `eq:rel_airflow_whisker_in_whisker_frame` is that of the fins, at
    /// `r_s_b + rod_length · z_S`, so the rotation term `ω_b × r` uses their lever arm
    /// instead of the pivot's (0.08 m more on a guard whisker: 0.16 m/s at 2 rad/s of yaw).
    /// A ruler measurement. 0 (the default) evaluates it at the pivot, as the paper does.
    #[serde(default)]
    pub rod_length: f64,
    /// Mass coefficient λ_i = m₁/k of the rod \[rad/(m/s²)\] (issue 7, beyond the paper,
    /// [`crate::model::mass_loading`]): the rod's first mass moment about the pivot over the
    /// spring stiffness, so that the specific force f at the pivot deflects it by
    /// `λ_i (f_s.y, −f_s.x)`; the pipeline takes that off each reading with the IMU's specific
    /// force ([`crate::pipeline::MassCorrection`]). Identified by `whiskerd sysid whiskers`.
    /// 0 (the default) is the paper's massless rod.
    #[serde(default)]
    pub mass_coeff: f64,
    /// Magnet polarity.
    pub magnet: MagnetPolarity,
    /// Where the chip is on the I2C bus.
    pub i2c: I2cLocation,
}

/// Filter tuning: process noise, measurement noise, initial uncertainty, gates.
///
/// Process noise densities are continuous-time: the discrete covariance added over a
/// step dt is σ² dt.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Random-walk density of f_touch [N/√s].
    pub q_f_touch: f64,
    /// Random-walk density of v_wind [m/s/√s].
    pub q_v_wind: f64,
    /// Velocity process noise density (unmodelled forces / m) [m/s/√s].
    pub q_velocity: f64,
    /// Angular-rate process noise density (unmodelled torques / J) [rad/s/√s].
    pub q_omega: f64,
    /// Position process noise density [m/√s].
    pub q_position: f64,
    /// Attitude process noise density [rad/√s].
    pub q_attitude: f64,
    /// Odometry position noise σ [m].
    pub r_position: f64,
    /// Odometry attitude noise σ [rad].
    pub r_attitude: f64,
    /// Odometry velocity noise σ [m/s].
    pub r_velocity: f64,
    /// Odometry angular-rate noise σ [rad/s].
    pub r_omega: f64,
    /// Whisker deflection-angle noise σ [rad].
    pub r_theta: f64,
    /// Body-airflow measurement noise σ per axis [m/s] (LSTM), x/y/z.
    #[serde(deserialize_with = "exact::array")]
    pub r_airflow: [f64; 3],
    /// Initial σ of f_touch [N].
    pub p0_f_touch: f64,
    /// Initial σ of v_wind [m/s].
    pub p0_v_wind: f64,
    /// Innovation gate: normalized innovation squared threshold per update, as a
    /// chi-square probability (e.g. 0.9999).
    #[serde(default = "default_gate_probability")]
    pub gate_probability: f64,
    /// Time after the last fused whisker or airflow update during which wind and touch
    /// are reported as separable [s] (default 1.0).
    #[serde(default = "default_separable_timeout")]
    pub separable_timeout: f64,
    /// Unscented transform spread α.
    #[serde(default = "default_ut_alpha")]
    pub ut_alpha: f64,
    /// Unscented transform prior-knowledge parameter β (2 is optimal for Gaussians).
    #[serde(default = "default_ut_beta")]
    pub ut_beta: f64,
    /// Unscented transform secondary scaling κ.
    #[serde(default)]
    pub ut_kappa: f64,
    /// Relative whisker-model noise σ_rel \[-\]: the deflection noise of sensor i is
    /// `√(r_theta² + (σ_rel |θ̂_i|)²)` with θ̂_i its predicted deflection (issue 7). The
    /// truth's fin anisotropy, turbulence at the fins and the rod's dynamics make the
    /// model error grow with the deflection; a constant `r_theta` sized for hover gates
    /// every whisker update in a 3.6 m/s wind. Default 0 (the paper's constant noise).
    #[serde(default)]
    pub r_theta_rel: f64,
    /// Relative wind gradient across the airframe g \[1/m\] for the whiskers'
    /// representativeness noise: the filter's wind is one uniform vector (the wind at the
    /// CoM), but a whisker at `r_S_b` sees the wind where it is, which in a non-uniform
    /// field (a blower's jet, a building's wake) differs by about `σ_v = g |r_S_b| |v_wind|`.
    /// Through `eq:whisker_measurement` (θ ≈ c |v| v, so |∂θ/∂v| ≈ 2 c |v_∞|) this adds
    /// `σ_θ = 2 c_i |v̂_∞| σ_v` to the sensor's noise: sensors far from the CoM weigh less in
    /// strong wind, none in still air (issue 7). Default 0 (the paper: uniform wind).
    #[serde(default)]
    pub wind_gradient: f64,
    /// Thrust-scale adaptation (issue 7, [`ThrustScaleConfig`]); absent: off, the
    /// configured thrust curve is trusted as the paper does.
    #[serde(default)]
    pub thrust_scale: ThrustScaleConfig,
    /// Whisker measurement-model terms beyond the paper (issue 7, [`WhiskerModelConfig`]);
    /// absent: the paper's `eq:whisker_measurement`.
    #[serde(default)]
    pub whisker_model: WhiskerModelConfig,
    /// The wind's fall-off across the airframe as a filter state (issue 7,
    /// [`WindFalloffConfig`]); absent: off, the wind is uniform (the paper).
    #[serde(default)]
    pub wind_falloff: WindFalloffConfig,
}

/// The wind's fall-off across the airframe (issue 7, beyond the paper's uniform wind): a
/// scalar filter state k \[1/m²\] with the wind at a body point r (from the CoM)
/// `v_wind(r) = v_wind (1 − k |r_⊥|²)`, r_⊥ the part of r across the wind
/// ([`crate::model::wind_falloff_factor`]).
///
/// A jet narrower than the airframe (the paper's leaf blowers, "the wind field that they
/// generate is narrow") is fastest on its axis and falls off across it; to second order
/// about the axis that is this quadratic profile. The whiskers sit at different distances
/// from the CoM (the top one ~0.2 m, the guards ~0.4 m), so their disagreement makes k
/// observable whenever there is wind; in still air k is not seen and does nothing. The
/// drag is then taken at the wind where the airframe's drag acts
/// ([`crate::model::AirframeSpread`]): the isotropic drag split between the central body
/// (at the CoM) and the rotor units (`rotor_unit_share`), the rotor drag at the rotors.
/// Atmospheric wind is uniform over a drone (k ≈ 0).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindFalloffConfig {
    /// Estimate k. Default false (k = 0: uniform wind).
    pub estimate: bool,
    /// Initial σ of k (its mean starts at 0) \[1/m²\]. Default 1.
    pub p0: f64,
    /// Random-walk density of k \[1/(m² √s)\]. Default 0.1.
    pub q: f64,
    /// Wind speed below which k is held, not adapted \[m/s\]
    /// ([`crate::estimator::WindForceFilter::wind_falloff_adapting`]). Default 1.
    pub min_wind: f64,
    /// Fraction of the isotropic drag (`drag.mu1`, `drag.mu2`) that acts at the rotor
    /// units (motor, propeller, guard, outer arm) rather than at the central body \[-\]:
    /// their share of the frontal area. Default 0.5.
    pub rotor_unit_share: f64,
}

impl Default for WindFalloffConfig {
    fn default() -> Self {
        Self {
            estimate: false,
            p0: 1.0,
            q: 0.1,
            min_wind: 1.0,
            rotor_unit_share: 0.5,
        }
    }
}

/// Terms of the whisker measurement model beyond the paper's small-angle
/// `eq:whisker_measurement` (issue 7). Every term defaults to off (the paper's model).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct WhiskerModelConfig {
    /// Large-deflection equilibrium ([`crate::model::whisker_deflection_tilted`]): the
    /// fin drag acts on the *deflected* rod, so the spring balances
    /// `c |v_s| [d(θ) × v_s]_xy` with d(θ) the rod's direction instead of the rest
    /// direction z_S: the airflow along the rod amplifies (towards the base) or stiffens
    /// (towards the tip) the deflection, and the lever arm shortens by cos |θ|. No new
    /// parameter. Default false.
    pub large_deflection: bool,
    /// The Earth's magnetic field at the site, NED \[µT\] (a world magnetic model's value),
    /// or none. Each chip reads the magnet's field plus the Earth's, which `eq:from_b_to_theta`
    /// books as deflection: ~0.005 rad per 20 µT against a 4.4 mT magnet, changing with the
    /// attitude. With a value the pipeline subtracts the Earth's field in each chip's axes
    /// ([`crate::model::earth_field_chip_ut`], attitude from the latest odometry) before
    /// `eq:from_b_to_theta`, on the ground (so the ground zero holds the rest offset only)
    /// and in flight. Default: none (the paper: the offset calibration absorbs the field at
    /// one attitude only).
    #[serde(default, deserialize_with = "exact::option_array")]
    pub earth_field_ned_ut: Option<[f64; 3]>,
}

/// The thrust-scale state of the filter (issue 7): real thrust = s × the configured
/// rotor curve, s a slowly varying random walk, adapted only while contact is improbable.
///
/// What is observable: in steady hover a constant vertical touch force and a thrust-scale
/// error look exactly alike (both are a constant vertical force); they differ when the
/// thrust changes (the scale error grows with it, a touch does not) and in what the
/// whiskers see (the wash grows with the real thrust; neither sees the touch). So the
/// filter adapts s only while a touch is improbable — the vehicle has climbed
/// `min_height` above where the filter started, the horizontal touch estimate is below
/// `touch_threshold`, and that has held for `resume_after` (not needed before the first
/// contact) — and then adds the prior "no vertical touch" (σ `no_touch_sigma`, at every
/// odometry update, not gated) that resolves the hover ambiguity in favour of s. Otherwise s is held: no process noise and
/// no update of s (a Schmidt "consider" update), so a pull cannot be absorbed into it.
/// A purely vertical push that starts while adapting is absorbed into s at the adaptation
/// rate `q` until the next horizontal sign of contact — the unobservable case above.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrustScaleConfig {
    /// Estimate the thrust scale online. Default false.
    pub adapt: bool,
    /// Initial (and, without adaptation, constant) thrust scale s \[-\], e.g. from
    /// `whiskerd sysid thrust`. Default 1, range (0.3, 3).
    pub initial: f64,
    /// Initial σ of s \[-\]. Default 0.1.
    pub p0: f64,
    /// Random-walk density of s while adapting \[1/√s\]. Default 0.01.
    pub q: f64,
    /// Adapt only while |f_touch| in the horizontal plane is below this \[N\]. Default 0.6.
    pub touch_threshold: f64,
    /// σ of the "no vertical touch" prior while adapting \[N\]. Default 0.2.
    pub no_touch_sigma: f64,
    /// Time the no-contact condition must hold again before adaptation resumes after a
    /// contact \[s\]. Default 3.
    pub resume_after: f64,
    /// Height above the filter's initial position before adapting (take-off; the ground
    /// carries the weight before) \[m\]. Default 0.3; 0 adapts from the start.
    pub min_height: f64,
}

impl Default for ThrustScaleConfig {
    fn default() -> Self {
        Self {
            adapt: false,
            initial: 1.0,
            p0: 0.1,
            q: 0.01,
            touch_threshold: 0.6,
            no_touch_sigma: 0.2,
            resume_after: 3.0,
            min_height: 0.3,
        }
    }
}

fn default_gate_probability() -> f64 {
    0.9999
}
fn default_separable_timeout() -> f64 {
    1.0
}
fn default_ut_alpha() -> f64 {
    0.5
}
fn default_ut_beta() -> f64 {
    2.0
}

impl Config {
    /// Reads, parses and validates a configuration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = crate::input_file::read_to_string(path, crate::input_file::MAX_TEXT_BYTES)
            .map_err(|source| ConfigError::Io {
                file: path.to_path_buf(),
                source,
            })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates TOML text; `file` is only used in error messages.
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let file = file.as_ref();
        let mut cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.daemon.resolve_paths(file);
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Checks every value for physical sense. `file` names the source in errors.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        validate_airframe(
            &self.vehicle,
            &self.drag,
            &self.rotors,
            &self.whiskers,
            file,
        )?;
        let mut v = Validator { file };
        let f = &self.filter;
        for (key, x) in [
            ("filter.q_f_touch", f.q_f_touch),
            ("filter.q_v_wind", f.q_v_wind),
            ("filter.q_velocity", f.q_velocity),
            ("filter.q_omega", f.q_omega),
            ("filter.q_position", f.q_position),
            ("filter.q_attitude", f.q_attitude),
            ("filter.r_position", f.r_position),
            ("filter.r_attitude", f.r_attitude),
            ("filter.r_velocity", f.r_velocity),
            ("filter.r_omega", f.r_omega),
            ("filter.r_theta", f.r_theta),
            ("filter.r_airflow[0]", f.r_airflow[0]),
            ("filter.r_airflow[1]", f.r_airflow[1]),
            ("filter.r_airflow[2]", f.r_airflow[2]),
            ("filter.p0_f_touch", f.p0_f_touch),
            ("filter.p0_v_wind", f.p0_v_wind),
            ("filter.ut_alpha", f.ut_alpha),
            ("filter.separable_timeout", f.separable_timeout),
        ] {
            v.positive(key, x)?;
        }
        v.non_negative("filter.ut_beta", f.ut_beta)?;
        v.non_negative("filter.r_theta_rel", f.r_theta_rel)?;
        v.non_negative("filter.wind_gradient", f.wind_gradient)?;
        if let Some(e) = f.whisker_model.earth_field_ned_ut {
            for (k, x) in e.iter().enumerate() {
                let key = format!("filter.whisker_model.earth_field_ned_ut[{k}]");
                v.finite(&key, *x)?;
                if x.abs() > 200.0 {
                    return v.fail(
                        &key,
                        "must be within ±200 µT (the Earth's field is 25–65 µT)",
                    );
                }
            }
        }
        let wf = &f.wind_falloff;
        v.positive("filter.wind_falloff.p0", wf.p0)?;
        v.non_negative("filter.wind_falloff.q", wf.q)?;
        v.non_negative("filter.wind_falloff.min_wind", wf.min_wind)?;
        v.finite("filter.wind_falloff.rotor_unit_share", wf.rotor_unit_share)?;
        if !(0.0..=1.0).contains(&wf.rotor_unit_share) {
            return v.fail(
                "filter.wind_falloff.rotor_unit_share",
                "must be within [0, 1]",
            );
        }
        let ts = &f.thrust_scale;
        v.finite("filter.thrust_scale.initial", ts.initial)?;
        if !(ts.initial > 0.3 && ts.initial < 3.0) {
            return v.fail("filter.thrust_scale.initial", "must be within (0.3, 3)");
        }
        for (key, x) in [
            ("filter.thrust_scale.p0", ts.p0),
            ("filter.thrust_scale.q", ts.q),
            ("filter.thrust_scale.touch_threshold", ts.touch_threshold),
            ("filter.thrust_scale.no_touch_sigma", ts.no_touch_sigma),
        ] {
            v.positive(key, x)?;
        }
        v.non_negative("filter.thrust_scale.resume_after", ts.resume_after)?;
        v.non_negative("filter.thrust_scale.min_height", ts.min_height)?;
        v.finite("filter.ut_kappa", f.ut_kappa)?;
        if !(f.gate_probability > 0.0 && f.gate_probability < 1.0) {
            return v.fail("filter.gate_probability", "must be within (0, 1)");
        }
        self.physical_ranges(&mut v)?;
        self.sensors.validate(file)?;
        self.daemon.validate(&mut v)?;
        Ok(())
    }

    /// Upper bounds of physical sense on every number (the checks above give the signs):
    /// generous for any multirotor a companion computer flies, tight enough that no value
    /// overflows the filter's arithmetic (`thrust_max = 1e308` would give NaN drag).
    fn physical_ranges(&self, v: &mut Validator<'_>) -> Result<(), ConfigError> {
        let veh = &self.vehicle;
        v.within("vehicle.mass", veh.mass, 0.01, 500.0, "kg")?;
        v.within("vehicle.gravity", veh.gravity, 1.0, 30.0, "m/s²")?;
        v.within("vehicle.air_density", veh.air_density, 0.1, 3.0, "kg/m³")?;
        for (r, row) in veh.inertia.iter().enumerate() {
            v.within_all(&format!("vehicle.inertia[{r}]"), row, -1e3, 1e3, "kg m²")?;
        }
        let d = &self.drag;
        v.within("drag.mu1", d.mu1, 0.0, 100.0, "N/(m/s)")?;
        v.within("drag.mu2", d.mu2, 0.0, 100.0, "N/(m/s)²")?;
        v.within(
            "drag.rotor_drag_coeff",
            d.rotor_drag_coeff,
            0.0,
            1.0,
            "N/(N m/s)",
        )?;
        for (i, r) in self.rotors.iter().enumerate() {
            let k = |f: &str| format!("rotors[{i}].{f}");
            v.within_all(&k("position_b"), &r.position_b, -10.0, 10.0, "m")?;
            v.within(&k("thrust_max"), r.thrust_max, 0.01, 1e4, "N")?;
            v.within(&k("yaw_torque_coeff"), r.yaw_torque_coeff, 0.0, 1.0, "m")?;
            if r.pwm_max > 5000 {
                return v.fail(&k("pwm_max"), "must be at most 5000 µs");
            }
        }
        for (i, w) in self.whiskers.iter().enumerate() {
            let k = |f: &str| format!("whiskers[{i}].{f}");
            v.within_all(&k("position_b"), &w.position_b, -10.0, 10.0, "m")?;
            v.within(&k("coeff"), w.coeff, 0.0, 10.0, "rad/(m/s)²")?;
            v.within(&k("wash_coeff"), w.wash_coeff, -10.0, 10.0, "(m/s)/√N")?;
        }
        let f = &self.filter;
        for (key, x, hi, unit) in [
            ("filter.q_f_touch", f.q_f_touch, 1e3, "N/√s"),
            ("filter.q_v_wind", f.q_v_wind, 100.0, "(m/s)/√s"),
            ("filter.q_velocity", f.q_velocity, 100.0, "(m/s)/√s"),
            ("filter.q_omega", f.q_omega, 100.0, "(rad/s)/√s"),
            ("filter.q_position", f.q_position, 100.0, "m/√s"),
            ("filter.q_attitude", f.q_attitude, 10.0, "rad/√s"),
            ("filter.r_position", f.r_position, 100.0, "m"),
            ("filter.r_attitude", f.r_attitude, 3.2, "rad"),
            ("filter.r_velocity", f.r_velocity, 100.0, "m/s"),
            ("filter.r_omega", f.r_omega, 100.0, "rad/s"),
            ("filter.r_theta", f.r_theta, 1.0, "rad"),
            ("filter.r_airflow[0]", f.r_airflow[0], 100.0, "m/s"),
            ("filter.r_airflow[1]", f.r_airflow[1], 100.0, "m/s"),
            ("filter.r_airflow[2]", f.r_airflow[2], 100.0, "m/s"),
            ("filter.p0_f_touch", f.p0_f_touch, 1e3, "N"),
            ("filter.p0_v_wind", f.p0_v_wind, 100.0, "m/s"),
            ("filter.ut_alpha", f.ut_alpha, 1.0, ""),
            ("filter.ut_beta", f.ut_beta, 10.0, ""),
            ("filter.separable_timeout", f.separable_timeout, 60.0, "s"),
            ("filter.r_theta_rel", f.r_theta_rel, 10.0, ""),
            ("filter.wind_gradient", f.wind_gradient, 100.0, "1/m"),
            ("filter.wind_falloff.p0", f.wind_falloff.p0, 100.0, "1/m²"),
            (
                "filter.wind_falloff.q",
                f.wind_falloff.q,
                100.0,
                "1/(m² √s)",
            ),
            (
                "filter.wind_falloff.min_wind",
                f.wind_falloff.min_wind,
                100.0,
                "m/s",
            ),
            ("filter.thrust_scale.p0", f.thrust_scale.p0, 1.0, ""),
            ("filter.thrust_scale.q", f.thrust_scale.q, 1.0, "1/√s"),
            (
                "filter.thrust_scale.touch_threshold",
                f.thrust_scale.touch_threshold,
                1e3,
                "N",
            ),
            (
                "filter.thrust_scale.no_touch_sigma",
                f.thrust_scale.no_touch_sigma,
                1e3,
                "N",
            ),
            (
                "filter.thrust_scale.resume_after",
                f.thrust_scale.resume_after,
                3600.0,
                "s",
            ),
            (
                "filter.thrust_scale.min_height",
                f.thrust_scale.min_height,
                100.0,
                "m",
            ),
        ] {
            v.within(key, x, 0.0, hi, unit)?;
        }
        v.within("filter.ut_kappa", f.ut_kappa, -100.0, 100.0, "")?;
        Ok(())
    }

    /// The inertia tensor J as a matrix [kg m²].
    pub fn inertia(&self) -> Matrix3<f64> {
        self.vehicle.inertia()
    }
}

impl VehicleConfig {
    /// The inertia tensor J as a matrix [kg m²].
    pub fn inertia(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.inertia[r][c])
    }
}

/// Checks the airframe sections of a vehicle description — `[vehicle]`, `[drag]`,
/// `[[rotors]]`, `[[whiskers]]` — for physical sense, as [`Config::validate`] does for a
/// whole config; `file` names the source in errors. Also used by descriptions that share
/// these sections without being a filter config (the simulator's truth vehicles).
pub fn validate_airframe(
    veh: &VehicleConfig,
    drag: &DragConfig,
    rotors: &[RotorConfig],
    whiskers: &[WhiskerConfig],
    file: &Path,
) -> Result<(), ConfigError> {
    let mut v = Validator { file };
    v.positive("vehicle.mass", veh.mass)?;
    v.positive("vehicle.gravity", veh.gravity)?;
    v.positive("vehicle.air_density", veh.air_density)?;
    for (r, row) in veh.inertia.iter().enumerate() {
        for (c, x) in row.iter().enumerate() {
            v.finite(&format!("vehicle.inertia[{r}][{c}]"), *x)?;
        }
    }
    let j = veh.inertia();
    if (j - j.transpose()).abs().max() > 1e-12 * j.abs().max().max(1.0) {
        return v.fail("vehicle.inertia", "must be symmetric");
    }
    if j.cholesky().is_none() {
        return v.fail("vehicle.inertia", "must be positive definite");
    }
    v.non_negative("drag.mu1", drag.mu1)?;
    v.non_negative("drag.mu2", drag.mu2)?;
    v.non_negative("drag.rotor_drag_coeff", drag.rotor_drag_coeff)?;

    if rotors.is_empty() {
        return v.fail("rotors", "at least one rotor is required");
    }
    let mut channels = Vec::new();
    for (i, r) in rotors.iter().enumerate() {
        let k = |f: &str| format!("rotors[{i}].{f}");
        for (a, x) in r.position_b.iter().enumerate() {
            v.finite(&format!("rotors[{i}].position_b[{a}]"), *x)?;
        }
        v.positive(&k("thrust_max"), r.thrust_max)?;
        v.finite(&k("thrust_model_factor"), r.thrust_model_factor)?;
        if !(0.0..=1.0).contains(&r.thrust_model_factor) {
            return v.fail(&k("thrust_model_factor"), "must be within [0, 1]");
        }
        v.non_negative(&k("yaw_torque_coeff"), r.yaw_torque_coeff)?;
        if r.pwm_max <= r.pwm_min {
            return v.fail(&k("pwm_max"), "must be greater than pwm_min");
        }
        if r.output_channel == 0 || r.output_channel > 32 {
            return v.fail(&k("output_channel"), "must be within 1..=32");
        }
        if channels.contains(&r.output_channel) {
            return v.fail(&k("output_channel"), "is used by another rotor");
        }
        channels.push(r.output_channel);
    }
    let total_thrust: f64 = rotors.iter().map(|r| r.thrust_max).sum();
    if total_thrust <= veh.mass * veh.gravity {
        return v.fail(
            "rotors",
            &format!(
                "total thrust_max {total_thrust:.2} N cannot lift the vehicle's weight {:.2} N",
                veh.mass * veh.gravity
            ),
        );
    }

    let mut ids = Vec::new();
    let mut locations: Vec<(&str, Option<u8>, u8)> = Vec::new();
    for (i, w) in whiskers.iter().enumerate() {
        let k = |f: &str| format!("whiskers[{i}].{f}");
        if ids.contains(&w.id) {
            return v.fail(&k("id"), &format!("sensor id {} is not unique", w.id));
        }
        ids.push(w.id);
        for (a, x) in w.position_b.iter().enumerate() {
            v.finite(&format!("whiskers[{i}].position_b[{a}]"), *x)?;
        }
        w.rotation
            .to_rotation()
            .map_err(|m| v.err(&k("rotation"), &m))?;
        v.positive(&k("coeff"), w.coeff)?;
        v.finite(&k("wash_coeff"), w.wash_coeff)?;
        v.non_negative(&k("rod_length"), w.rod_length)?;
        v.finite(&k("mass_coeff"), w.mass_coeff)?;
        if w.mass_coeff.abs() > 0.1 {
            return v.fail(&k("mass_coeff"), "must be within ±0.1 rad/(m/s²)");
        }
        if w.rod_length > 1.0 {
            return v.fail(&k("rod_length"), "must be at most 1 m");
        }
        if !(0x0C..=0x0F).contains(&w.i2c.address) {
            return v.fail(
                &k("i2c.address"),
                &format!(
                    "0x{:02X} is not an MLX90393 address (0x0C–0x0F)",
                    w.i2c.address
                ),
            );
        }
        if let Some(ch) = w.i2c.mux_channel {
            if ch > 7 {
                return v.fail(&k("i2c.mux_channel"), "a TCA9548A has channels 0–7");
            }
        }
        if w.i2c.bus.is_empty() {
            return v.fail(&k("i2c.bus"), "must name a device, e.g. /dev/i2c-1");
        }
        let loc = (w.i2c.bus.as_str(), w.i2c.mux_channel, w.i2c.address);
        if locations.contains(&loc) {
            return v.fail(
                &k("i2c"),
                "another sensor has the same bus, channel and address",
            );
        }
        locations.push(loc);
    }
    Ok(())
}

impl RotationSpec {
    /// The rotation S → B, or a message saying what is wrong with the spec.
    pub fn to_rotation(&self) -> Result<UnitQuaternion<f64>, String> {
        match (self.x_axis_b, self.z_axis_b, self.quat_wxyz) {
            (None, None, Some(q)) => {
                if q.iter().any(|x| !x.is_finite()) {
                    return Err("quat_wxyz has a non-finite component".into());
                }
                let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                if (n - 1.0).abs() > 1e-6 {
                    return Err(format!("quat_wxyz must be a unit quaternion (norm {n:.6})"));
                }
                Ok(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[0], q[1], q[2], q[3],
                )))
            }
            (Some(x), Some(z), None) => {
                let x = Vector3::from(x);
                let z = Vector3::from(z);
                if x.iter().chain(z.iter()).any(|a| !a.is_finite()) {
                    return Err("axis has a non-finite component".into());
                }
                if (x.norm() - 1.0).abs() > 1e-6 || (z.norm() - 1.0).abs() > 1e-6 {
                    return Err("x_axis_b and z_axis_b must be unit vectors".into());
                }
                if x.dot(&z).abs() > 1e-6 {
                    return Err("x_axis_b and z_axis_b must be orthogonal".into());
                }
                let y = z.cross(&x);
                let m = Matrix3::from_columns(&[x, y, z]);
                Ok(UnitQuaternion::from_rotation_matrix(
                    &Rotation3::from_matrix_unchecked(m),
                ))
            }
            _ => Err("give either x_axis_b and z_axis_b, or quat_wxyz alone".into()),
        }
    }
}

struct Validator<'a> {
    file: &'a Path,
}

impl Validator<'_> {
    fn err(&self, key: &str, message: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_path_buf(),
            key: key.to_string(),
            message: message.to_string(),
        }
    }
    fn fail(&self, key: &str, message: &str) -> Result<(), ConfigError> {
        Err(self.err(key, message))
    }
    /// Every element finite and within `[lo, hi]` (named `key[i]`).
    fn within_all(
        &mut self,
        key: &str,
        xs: &[f64],
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<(), ConfigError> {
        for (i, x) in xs.iter().enumerate() {
            self.within(&format!("{key}[{i}]"), *x, lo, hi, unit)?;
        }
        Ok(())
    }

    /// Finite and within `[lo, hi]` (`unit` for the message).
    fn within(
        &mut self,
        key: &str,
        x: f64,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<(), ConfigError> {
        self.finite(key, x)?;
        if (lo..=hi).contains(&x) {
            Ok(())
        } else {
            self.fail(key, &format!("must be within [{lo}, {hi}] {unit}"))
        }
    }

    fn finite(&mut self, key: &str, x: f64) -> Result<(), ConfigError> {
        if x.is_finite() {
            Ok(())
        } else {
            self.fail(key, &format!("must be a finite number, got {x}"))
        }
    }
    fn positive(&mut self, key: &str, x: f64) -> Result<(), ConfigError> {
        self.finite(key, x)?;
        if x > 0.0 {
            Ok(())
        } else {
            self.fail(key, &format!("must be > 0, got {x}"))
        }
    }
    fn non_negative(&mut self, key: &str, x: f64) -> Result<(), ConfigError> {
        self.finite(key, x)?;
        if x >= 0.0 {
            Ok(())
        } else {
            self.fail(key, &format!("must be ≥ 0, got {x}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!("../config/hexarotor.toml");

    fn with(replace: &str, by: &str) -> Result<Config, ConfigError> {
        assert!(SHIPPED.contains(replace), "test fixture lacks `{replace}`");
        Config::from_toml_str(&SHIPPED.replacen(replace, by, 1), "test.toml")
    }

    fn invalid_key(r: Result<Config, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { key, file, .. }) => {
                assert_eq!(file, PathBuf::from("test.toml"));
                key
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn fixed_size_arrays_take_exactly_their_elements() {
        for (replace, by) in [
            (
                "r_airflow = [0.3, 0.3, 0.3]",
                "r_airflow = [0.3, 0.3, 0.3, -5.0, nan]",
            ),
            ("r_airflow = [0.3, 0.3, 0.3]", "r_airflow = [0.3, 0.3]"),
            (
                "    [0.0, 0.0, 0.027],",
                "    [0.0, 0.0, 0.027],\n    [1.0, 2.0, 3.0],",
            ),
            ("    [0.0, 0.0, 0.027],", "    [0.0, 0.0, 0.027, 4.0],"),
            (
                "position_b = [0.0, 0.25, -0.03]",
                "position_b = [0.0, 0.25, -0.03, \"x\"]",
            ),
        ] {
            match with(replace, by) {
                Err(ConfigError::Parse { message, .. }) => {
                    assert!(
                        message.contains("exactly") || message.contains("invalid type"),
                        "{by}: {message}"
                    )
                }
                other => panic!("{by}: expected a parse error, got {other:?}"),
            }
        }
    }

    #[test]
    fn shipped_config_is_the_papers_vehicle() {
        let c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
        assert_eq!(c.vehicle.mass, 1.31);
        assert_eq!(c.drag.mu1, 0.20);
        assert_eq!(c.drag.mu2, 0.07);
        assert_eq!(c.rotors.len(), 6);
        assert_eq!(c.whiskers.len(), 4);
        let cw = c.rotors.iter().filter(|r| r.spin == Spin::Cw).count();
        assert_eq!(cw, 3);
    }

    #[test]
    fn whiskers_cover_every_airflow_direction() {
        // For any airflow direction, at least one rod is not aligned with it:
        // the component of v orthogonal to the rod must be ≥ 0.5 |v| for some sensor.
        let c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
        let rods: Vec<Vector3<f64>> = c
            .whiskers
            .iter()
            .map(|w| w.rotation.to_rotation().unwrap() * Vector3::z())
            .collect();
        for i in 0..20 {
            for j in 0..40 {
                let el = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / 19.0;
                let az = 2.0 * std::f64::consts::PI * j as f64 / 40.0;
                let v = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let best = rods
                    .iter()
                    .map(|r| (v - r * r.dot(&v)).norm())
                    .fold(0.0, f64::max);
                assert!(best >= 0.5, "direction {v:?} excites no whisker ({best})");
            }
        }
    }

    #[test]
    fn top_whisker_rod_points_up_in_frd() {
        let c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
        let top = &c.whiskers[0];
        let rod_b = top.rotation.to_rotation().unwrap() * Vector3::z();
        assert!((rod_b - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn unknown_key_is_named() {
        let r = with("mass = 1.31", "mass = 1.31\nmas = 1.0");
        match r {
            Err(ConfigError::Parse { message, .. }) => {
                assert!(message.contains("mas"), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn missing_key_is_named() {
        let r = with("mass = 1.31", "");
        match r {
            Err(ConfigError::Parse { message, .. }) => {
                assert!(message.contains("mass"), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn non_positive_mass() {
        assert_eq!(
            invalid_key(with("mass = 1.31", "mass = -1.31")),
            "vehicle.mass"
        );
    }

    #[test]
    fn negative_rotor_drag() {
        assert_eq!(
            invalid_key(with("rotor_drag_coeff = 0.01", "rotor_drag_coeff = -0.01")),
            "drag.rotor_drag_coeff"
        );
        // Absent means 0: the paper's isotropic-only model.
        let c = with("rotor_drag_coeff = 0.01", "").unwrap();
        assert_eq!(c.drag.rotor_drag_coeff, 0.0);
    }

    #[test]
    fn issue7_options_are_validated() {
        let c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
        assert!(c.filter.thrust_scale.adapt);
        assert!(c.whiskers[1].wash_coeff > 0.0);
        assert_eq!(
            invalid_key(with("initial = 1.0", "initial = 0.1")),
            "filter.thrust_scale.initial"
        );
        assert_eq!(
            invalid_key(with("no_touch_sigma = 0.2", "no_touch_sigma = 0.0")),
            "filter.thrust_scale.no_touch_sigma"
        );
        assert_eq!(
            invalid_key(with("r_theta_rel = 0.0", "r_theta_rel = -0.1")),
            "filter.r_theta_rel"
        );
        assert_eq!(
            invalid_key(with("wash_coeff = 0.212993", "wash_coeff = nan")),
            "whiskers[1].wash_coeff"
        );
        match with("min_height = 0.3", "min_height = 0.3\nmin_heigth = 1.0") {
            Err(ConfigError::Parse { message, .. }) => {
                assert!(message.contains("min_heigth"), "{message}")
            }
            other => panic!("{other:?}"),
        }
        // Absent: the paper's filter.
        let text: String = SHIPPED
            .lines()
            .filter(|l| !l.starts_with("wash_coeff"))
            .collect::<Vec<_>>()
            .join("\n");
        let text = text
            .split("[filter.thrust_scale]")
            .next()
            .unwrap()
            .to_string();
        let c = Config::from_toml_str(&text, "t.toml").unwrap();
        assert!(!c.filter.thrust_scale.adapt && c.filter.thrust_scale.initial == 1.0);
        assert!(c.whiskers.iter().all(|w| w.wash_coeff == 0.0));
    }

    #[test]
    fn non_finite_number() {
        assert_eq!(invalid_key(with("\nmu1 = 0.20", "\nmu1 = nan")), "drag.mu1");
    }

    #[test]
    fn inertia_not_positive_definite() {
        assert_eq!(
            invalid_key(with("[0.015, 0.0, 0.0]", "[-0.015, 0.0, 0.0]")),
            "vehicle.inertia"
        );
    }

    #[test]
    fn no_rotors() {
        let text: String = SHIPPED
            .split("[[rotors]]")
            .enumerate()
            .map(|(i, s)| {
                if i == 0 {
                    s.to_string()
                } else {
                    s.split_once("[[whiskers]]")
                        .map(|(_, rest)| format!("[[whiskers]]{rest}"))
                        .unwrap_or_default()
                }
            })
            .collect();
        let r = Config::from_toml_str(&text, "test.toml");
        match r {
            Err(ConfigError::Parse { message, .. }) => assert!(message.contains("rotors")),
            Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "rotors"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn duplicate_sensor_id() {
        assert_eq!(invalid_key(with("id = 1", "id = 0")), "whiskers[1].id");
    }

    #[test]
    fn non_unit_quaternion() {
        let text = SHIPPED.replacen(
            "rotation.x_axis_b = [1.0, 0.0, 0.0]\nrotation.z_axis_b = [0.0, 0.0, -1.0]",
            "rotation.quat_wxyz = [1.0, 0.1, 0.0, 0.0]",
            1,
        );
        assert_ne!(text, SHIPPED);
        let r = Config::from_toml_str(&text, "test.toml");
        assert_eq!(invalid_key(r), "whiskers[0].rotation");
    }

    #[test]
    fn non_orthogonal_axes() {
        let text = SHIPPED.replacen(
            "rotation.x_axis_b = [1.0, 0.0, 0.0]\nrotation.z_axis_b = [0.0, 0.0, -1.0]",
            "rotation.x_axis_b = [1.0, 0.0, 0.0]\nrotation.z_axis_b = [1.0, 0.0, 0.0]",
            1,
        );
        assert_ne!(text, SHIPPED);
        assert_eq!(
            invalid_key(Config::from_toml_str(&text, "test.toml")),
            "whiskers[0].rotation"
        );
    }

    #[test]
    fn covariance_must_be_positive() {
        assert_eq!(
            invalid_key(with("r_theta = ", "r_theta = 0.0 #")),
            "filter.r_theta"
        );
    }

    #[test]
    fn separable_timeout_must_be_positive() {
        assert_eq!(
            invalid_key(with("separable_timeout = 1.0", "separable_timeout = -1.0")),
            "filter.separable_timeout"
        );
        let c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
        assert_eq!(c.filter.separable_timeout, 1.0);
    }

    #[test]
    fn bad_i2c_address() {
        assert_eq!(
            invalid_key(with("address = 0x0C", "address = 0x1C")),
            "whiskers[0].i2c.address"
        );
    }

    #[test]
    fn pwm_range_inverted() {
        assert_eq!(
            invalid_key(with("pwm_min = 1000", "pwm_min = 2100")),
            "rotors[0].pwm_max"
        );
    }

    #[test]
    fn too_weak_to_fly() {
        let text = SHIPPED.replace("thrust_max = 5.5", "thrust_max = 2.0");
        assert_eq!(
            invalid_key(Config::from_toml_str(&text, "test.toml")),
            "rotors"
        );
    }

    #[test]
    fn missing_file_names_path() {
        let e = Config::load("/nonexistent/whiskerd.toml").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/whiskerd.toml"));
    }
}
