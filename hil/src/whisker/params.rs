//! Truth parameters of the whisker sensors: what the simulated hardware really is, as
//! opposed to what the vehicle config (`whiskerd::config`) says it nominally is.
//!
//! Scenarios override any of these in TOML (unknown keys are an error). Every field says
//! its unit, default and sensible range. Defaults marked ASSUMED are not in the paper:
//! they describe a plausible build of the sensor of Kim et al. (8 cm carbon rod, foam
//! fins, a small NdFeB magnet under a planar spring above an MLX90393) that reproduces the
//! config's c_i ≈ 0.016–0.020 rad/(m/s)².

use super::WhiskerError;
use serde::{Deserialize, Serialize};

/// Truth parameters shared by all sensors of an array, with per-sensor overrides.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct WhiskerTruthParams {
    /// Pivot (spring centre) to the fins' centre of pressure l \[m\]. Default 0.08
    /// (ASSUMED), range 0.01–0.3.
    pub rod_length: f64,
    /// Mass of the fin cluster, lumped at `rod_length` \[kg\]. Default 4e-5 (ASSUMED: eight
    /// foam fins of ≈ 16 cm² frontal area in all, which with c_D ≈ 1.2 is what the
    /// config's c_i and the spring imply).
    pub fin_mass: f64,
    /// Transverse moment of inertia of the fin cluster about its own centre [kg m²].
    /// Default 2e-9 (ASSUMED).
    pub fin_inertia: f64,
    /// Mass of the carbon rod, uniform from pivot to fins \[kg\]. Default 6e-5 (ASSUMED:
    /// 0.8 mm carbon rod).
    pub rod_mass: f64,
    /// Mass of the magnet, at `magnet_pivot_offset` below the pivot \[kg\]. Default 8e-5
    /// (a 3 mm × 1.5 mm NdFeB disc).
    pub magnet_mass: f64,
    /// Undamped natural frequency of the rod in still air f_n \[Hz\]; the spring stiffness
    /// follows as k = I (2π f_n)². Default 20, range 1–200. Ignored if `spring_stiffness`
    /// is given.
    pub natural_frequency_hz: f64,
    /// Torsional spring stiffness k [N m/rad]; when given, f_n = √(k/I)/(2π) instead.
    /// Default: none (derived from `natural_frequency_hz`).
    pub spring_stiffness: Option<f64>,
    /// Structural damping ratio ζ \[-\] (aerodynamic damping of the fins comes on top, from
    /// the drag law: ζ_aero ≈ c_i |v| l ω_n, ≈ 0.6 at 4 m/s). Default 0.12 (ASSUMED),
    /// range 0–2.
    pub damping_ratio: f64,
    /// Tilt at which the rod touches the sensor's enclosure \[rad\]; beyond it a stop
    /// 200 times stiffer than the spring (damping ratio 0.5) holds it. Default 0.8
    /// (ASSUMED), range 0.1–1.5.
    pub max_tilt_rad: f64,
    /// Relative drag anisotropy a of the eight fins: K(ψ) = K0 (1 + a cos 8(ψ − ψ0)), so
    /// airflow aligned with a fin deflects the rod by a factor (1 + a)/(1 − a) more than
    /// the most misaligned direction (`fig:octaflower_comparison`). The paper does not
    /// give the sign; positive means aligned flow drags more. Default 0.02 (a 4 %
    /// difference), range −0.3–0.3.
    pub fin_anisotropy: f64,
    /// Azimuth ψ0 of one fin in S, from x_S toward y_S \[rad\]. Default 0.
    pub fin_azimuth_rad: f64,
    /// Axial drag coefficient as a fraction of the transverse one \[-\] (the paper's
    /// a_z ≈ 0). Default 0.05, range 0–1.
    pub axial_drag_ratio: f64,
    /// Magnet dipole moment |m| [A m²]. Default 2e-3 (≈ 4.4 mT at the chip at rest,
    /// within the MLX90393's z range even at its highest gain).
    pub magnet_moment: f64,
    /// Pivot to magnet centre e \[m\]. Default 1.5e-3.
    pub magnet_pivot_offset: f64,
    /// Magnet (at rest) to chip sensing point D \[m\]. Default 4.5e-3. With e = D/3 the
    /// field angle equals the rod angle to first order (`eq:from_b_to_theta` unbiased);
    /// other ratios scale it by (1 + 3e/D)/2, which identification folds into c_i.
    pub magnet_chip_distance: f64,
    /// Earth's field in NED \[µT\]. Default (19.6, −4.9, 47.6), |B| ≈ 51.7 µT, a
    /// mid-latitude northern site (ASSUMED).
    pub earth_field_ned_ut: [f64; 3],
    /// Chip noise, white, per axis and per sample, 1 σ \[µT\]. Default 3.0, ≥ 0.
    pub noise_ut: f64,
    /// Random mounting offset of the rod's rest angle, 1 σ per axis \[rad\], drawn per
    /// sensor from the seed unless the sensor overrides it. Default 0.01.
    pub rest_offset_sigma_rad: f64,
    /// Random chip misalignment (rotation vector), 1 σ per axis \[rad\], drawn per sensor
    /// from the seed unless overridden. Default 0.01.
    pub chip_misalignment_sigma_rad: f64,
    /// Probability that a sample is corrupted \[-\], 0–1. Default 1e-3.
    pub corruption_probability: f64,
    /// Magnitude of a corruption spike, added in a random direction \[µT\]. Default 2000.
    pub corruption_magnitude_ut: f64,
    /// Propeller radius R for the wash model \[m\]. Default 0.127 (10-inch props).
    pub rotor_radius: f64,
    /// Propeller-wash gain k_w \[-\]: the wash at a sensor is k_w Σ_j w_j √(T_j/(2ρA)) along
    /// +z_B (issue 7). Default 0.18 (ASSUMED: ≈ 0.3 m/s at the guards in hover), ≥ 0.
    pub prop_wash_gain: f64,
    /// Radial decay length L of the wash outside a rotor's disc \[m\]. Default 0.1.
    pub prop_wash_decay_length: f64,
    /// Air density ρ [kg/m³]; default: the vehicle config's `air_density`.
    pub air_density: Option<f64>,
    /// Per-sensor overrides, by config sensor id.
    pub sensors: Vec<SensorTruthOverride>,
}

impl Default for WhiskerTruthParams {
    fn default() -> Self {
        Self {
            rod_length: 0.08,
            fin_mass: 4e-5,
            fin_inertia: 2e-9,
            rod_mass: 6e-5,
            magnet_mass: 8e-5,
            natural_frequency_hz: 20.0,
            spring_stiffness: None,
            damping_ratio: 0.12,
            max_tilt_rad: 0.8,
            fin_anisotropy: 0.02,
            fin_azimuth_rad: 0.0,
            axial_drag_ratio: 0.05,
            magnet_moment: 2e-3,
            magnet_pivot_offset: 1.5e-3,
            magnet_chip_distance: 4.5e-3,
            earth_field_ned_ut: [19.6, -4.9, 47.6],
            noise_ut: 3.0,
            rest_offset_sigma_rad: 0.01,
            chip_misalignment_sigma_rad: 0.01,
            corruption_probability: 1e-3,
            corruption_magnitude_ut: 2000.0,
            rotor_radius: 0.127,
            prop_wash_gain: 0.18,
            prop_wash_decay_length: 0.1,
            air_density: None,
            sensors: Vec::new(),
        }
    }
}

/// Overrides for one sensor; absent fields take the array-wide values.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorTruthOverride {
    /// The config sensor id this applies to.
    pub id: u8,
    /// True lumped coefficient c_i [rad/(m/s)²] (default: the config's nominal `coeff`),
    /// so that identification can be tested against a known truth.
    pub coeff: Option<f64>,
    /// Rest deflection (θx0, θy0) of the rod \[rad\] instead of a random draw.
    pub rest_offset_rad: Option<[f64; 2]>,
    /// Chip misalignment rotation vector in S \[rad\] instead of a random draw.
    pub chip_misalignment_rad: Option<[f64; 3]>,
    /// Fin azimuth ψ0 \[rad\].
    pub fin_azimuth_rad: Option<f64>,
    /// Natural frequency \[Hz\].
    pub natural_frequency_hz: Option<f64>,
    /// Damping ratio \[-\].
    pub damping_ratio: Option<f64>,
    /// Propeller-wash gain \[-\].
    pub prop_wash_gain: Option<f64>,
}

fn check(key: &str, x: f64, ok: bool, what: &str) -> Result<(), WhiskerError> {
    if x.is_finite() && ok {
        Ok(())
    } else {
        Err(WhiskerError::Param {
            key: key.to_string(),
            message: format!("{what}, got {x}"),
        })
    }
}

fn positive(key: &str, x: f64) -> Result<(), WhiskerError> {
    check(key, x, x > 0.0, "must be a finite number > 0")
}

fn non_negative(key: &str, x: f64) -> Result<(), WhiskerError> {
    check(key, x, x >= 0.0, "must be a finite number ≥ 0")
}

fn within(key: &str, x: f64, lo: f64, hi: f64) -> Result<(), WhiskerError> {
    check(
        key,
        x,
        (lo..=hi).contains(&x),
        &format!("must be within [{lo}, {hi}]"),
    )
}

impl WhiskerTruthParams {
    /// Parses TOML text (e.g. a scenario's `[whiskers]` table) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, WhiskerError> {
        let p: Self = toml::from_str(text).map_err(|e| WhiskerError::Param {
            key: "whisker truth".into(),
            message: e.to_string(),
        })?;
        p.validate()?;
        Ok(p)
    }

    /// Checks every value for physical sense; errors name the key.
    pub fn validate(&self) -> Result<(), WhiskerError> {
        within("rod_length", self.rod_length, 0.005, 0.5)?;
        non_negative("fin_mass", self.fin_mass)?;
        non_negative("fin_inertia", self.fin_inertia)?;
        non_negative("rod_mass", self.rod_mass)?;
        non_negative("magnet_mass", self.magnet_mass)?;
        if self.fin_mass + self.rod_mass <= 0.0 {
            return Err(WhiskerError::Param {
                key: "fin_mass".into(),
                message: "fin_mass + rod_mass must be > 0 (the rod needs inertia)".into(),
            });
        }
        within(
            "natural_frequency_hz",
            self.natural_frequency_hz,
            0.5,
            500.0,
        )?;
        if let Some(k) = self.spring_stiffness {
            positive("spring_stiffness", k)?;
        }
        within("damping_ratio", self.damping_ratio, 0.0, 2.0)?;
        within("max_tilt_rad", self.max_tilt_rad, 0.1, 1.5)?;
        within("fin_anisotropy", self.fin_anisotropy, -0.3, 0.3)?;
        check(
            "fin_azimuth_rad",
            self.fin_azimuth_rad,
            true,
            "must be finite",
        )?;
        within("axial_drag_ratio", self.axial_drag_ratio, 0.0, 1.0)?;
        positive("magnet_moment", self.magnet_moment)?;
        positive("magnet_pivot_offset", self.magnet_pivot_offset)?;
        positive("magnet_chip_distance", self.magnet_chip_distance)?;
        for (i, x) in self.earth_field_ned_ut.iter().enumerate() {
            check(
                &format!("earth_field_ned_ut[{i}]"),
                *x,
                x.abs() < 1000.0,
                "must be finite and below 1000 µT",
            )?;
        }
        non_negative("noise_ut", self.noise_ut)?;
        within(
            "rest_offset_sigma_rad",
            self.rest_offset_sigma_rad,
            0.0,
            0.2,
        )?;
        within(
            "chip_misalignment_sigma_rad",
            self.chip_misalignment_sigma_rad,
            0.0,
            0.2,
        )?;
        within(
            "corruption_probability",
            self.corruption_probability,
            0.0,
            1.0,
        )?;
        non_negative("corruption_magnitude_ut", self.corruption_magnitude_ut)?;
        positive("rotor_radius", self.rotor_radius)?;
        non_negative("prop_wash_gain", self.prop_wash_gain)?;
        positive("prop_wash_decay_length", self.prop_wash_decay_length)?;
        if let Some(rho) = self.air_density {
            positive("air_density", rho)?;
        }
        let mut seen = Vec::new();
        for (i, s) in self.sensors.iter().enumerate() {
            let k = |f: &str| format!("sensors[{i}].{f}");
            if seen.contains(&s.id) {
                return Err(WhiskerError::Param {
                    key: k("id"),
                    message: format!("sensor {} is overridden twice", s.id),
                });
            }
            seen.push(s.id);
            if let Some(c) = s.coeff {
                positive(&k("coeff"), c)?;
            }
            if let Some(r) = s.rest_offset_rad {
                for (a, x) in r.iter().enumerate() {
                    within(&k(&format!("rest_offset_rad[{a}]")), *x, -0.5, 0.5)?;
                }
            }
            if let Some(r) = s.chip_misalignment_rad {
                for (a, x) in r.iter().enumerate() {
                    within(&k(&format!("chip_misalignment_rad[{a}]")), *x, -0.5, 0.5)?;
                }
            }
            if let Some(x) = s.fin_azimuth_rad {
                check(&k("fin_azimuth_rad"), x, true, "must be finite")?;
            }
            if let Some(x) = s.natural_frequency_hz {
                within(&k("natural_frequency_hz"), x, 0.5, 500.0)?;
            }
            if let Some(x) = s.damping_ratio {
                within(&k("damping_ratio"), x, 0.0, 2.0)?;
            }
            if let Some(x) = s.prop_wash_gain {
                non_negative(&k("prop_wash_gain"), x)?;
            }
        }
        Ok(())
    }

    /// Transverse inertia of rod + fins + magnet about the pivot [kg m²].
    pub fn rod_inertia(&self) -> f64 {
        let l = self.rod_length;
        let e = self.magnet_pivot_offset;
        self.fin_mass * l * l
            + self.fin_inertia
            + self.rod_mass * l * l / 3.0
            + self.magnet_mass * e * e
    }

    /// First mass moment along the rod about the pivot [kg m] (magnet counts negative).
    pub fn mass_moment(&self) -> f64 {
        self.fin_mass * self.rod_length + self.rod_mass * self.rod_length / 2.0
            - self.magnet_mass * self.magnet_pivot_offset
    }
}
