//! Truth physics of the whisker airflow sensors (issue 3, "Sensors: Whisker physics").
//!
//! A [`WhiskerArray`] holds one simulated sensor per `[[whiskers]]` entry of the vehicle
//! config. Each [`WhiskerArray::step`] takes the vehicle's motion, the rotor thrusts and
//! the wind at every sensor ([`WhiskerInputs`]) and returns, per sensor, the magnetic
//! field the MLX90393 would measure and the truth behind it ([`WhiskerTruth`]).
//!
//! # The physics, per sensor (all richer than the estimator's `eq:whisker_measurement`)
//! 1. **Local airflow** at the fins (the rod's tip, `rod_length` out from the pivot
//!    r_S_b of the config): wind sampled there by the world (its turbulence included)
//!    minus the velocity of that point of the vehicle, v + ω × r
//!    (`eq:rel_airflow_whisker_in_whisker_frame`, `eq:rel_airflow_in_body`), plus the
//!    propeller wash (issue 7): k_w Σ_j w_j √(T_j / (2 ρ A)) along +z_B, with the weights
//!    w_j of [`physics::wash_weight`] fixed by the geometry.
//! 2. **Fin drag**, quadratic as `eq:model:whisker_drag` but evaluated on the *tilted* rod
//!    with the eight-fin azimuth anisotropy (1 + a cos 8ψ, `fig:octaflower_comparison`)
//!    and a small axial term; it acts at the tip, which moves on a circle.
//! 3. **Rod dynamics**: I θ̈ + c θ̇ + k (θ − θ0) = τ, a damped second-order system per
//!    axis whose torque also contains gravity and base acceleration on the rod's mass,
//!    the base's angular acceleration and the gyroscopic term (what the massless
//!    `eq:model:drag_and_spring` neglects). θ is the rotation vector (θx, θy, 0) of the
//!    rod in S; integrated with RK4, sub-stepped to h ≤ 1/(20 ω_n).
//! 4. **Magnet → field**: a point dipole hanging e below the pivot, swinging with the rod,
//!    seen by the chip D below it (exact geometry, [`physics::MagnetGeometry`]), plus the
//!    Earth field rotated into the chip frame with the vehicle attitude, chip noise, chip
//!    misalignment and rare corrupted readings.
//!
//! # Frames and the chip's axes
//! S is the config's sensor frame (R_B^S, z along the rod at rest, base to tip). The
//! chip frame C is S turned by 180° about z_S (then by the small misalignment): tilting
//! the magnet toward +x_S turns the field *below* it toward −x_S, so the chip is mounted
//! this way for `eq:from_b_to_theta` (θx = −atan(b_y/b_z), θy = atan(b_x/b_z), −b for
//! south-up magnets) to give the rod angles with the right signs. With the default
//! e = D/3 the read-out is exact to first order; at larger angles the dipole geometry
//! makes it only approximate (≈ 2 % high at 0.4 rad).
//!
//! # Units of the inputs and outputs
//! SI units and the frames in the names (`_w` world NED, `_b` body FRD, `_s` sensor),
//! magnetic fields in µT.
//!
//! # Randomness
//! Mounting offsets are drawn at construction and noise/corruption at every step from
//! ChaCha8 streams of the seed: the same seed, config, parameters and inputs give
//! bit-identical outputs. Noise and corruption are drawn independently at every step, so
//! a chip that samples a subset of the steps sees the stated per-sample statistics.

pub mod params;
pub mod physics;
#[cfg(test)]
mod tests;

pub use params::{SensorTruthOverride, WhiskerTruthParams};

use crate::truth::TruthVehicle;
use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};
use physics::{FinAero, MagnetGeometry, RodForcing, RodMechanics, RodState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors of the whisker truth model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WhiskerError {
    /// A truth parameter is invalid.
    #[error("whisker truth parameter `{key}`: {message}")]
    Param {
        /// The parameter's key, e.g. `sensors[1].coeff`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The vehicle config cannot be used (e.g. a bad sensor rotation).
    #[error("vehicle config: {0}")]
    Config(String),
    /// An input slice has the wrong length.
    #[error("whisker inputs: `{what}` has {got} entries, expected {expected}")]
    InputLength {
        /// Which input.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An input is NaN or infinite, or dt is not a positive step ≤ 1 s.
    #[error("whisker inputs: `{0}` is not finite or out of range")]
    BadInput(&'static str),
}

/// What the world gives the whiskers at each step (plain values, SI units).
#[derive(Debug, Clone, Copy)]
pub struct WhiskerInputs<'a> {
    /// Attitude, Hamilton, body FRD → world NED.
    pub q_wb: UnitQuaternion<f64>,
    /// Velocity of the centre of mass in NED [m/s].
    pub v_w: Vector3<f64>,
    /// Angular rate in body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// Angular acceleration in body FRD [rad/s²].
    pub omega_dot_b: Vector3<f64>,
    /// Kinematic acceleration of the centre of mass in NED, dv/dt [m/s²] (not the
    /// specific force: gravity is given separately).
    pub a_w: Vector3<f64>,
    /// Gravity in NED [m/s²], normally (0, 0, 9.80665).
    pub gravity_w: Vector3<f64>,
    /// True thrust of each rotor \[N\], in the config's rotor order.
    pub rotor_thrust: &'a [f64],
    /// Wind (air velocity, turbulence included) in NED at each sensor's fins [m/s], in the
    /// config's whisker order, sampled at [`WhiskerArray::sensor_positions_w`].
    pub wind_at_sensor_w: &'a [Vector3<f64>],
}

/// The output for one sensor after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerTruth {
    /// The config's sensor id.
    pub id: u8,
    /// The field the chip measures, in the chip frame \[µT\]: magnet + Earth field,
    /// misalignment, noise and (if `corrupted`) a spike. This is what the emulated
    /// MLX90393 should report (it should not add noise of its own on top).
    pub b_chip_ut: Vector3<f64>,
    /// The same without noise and spike \[µT\].
    pub b_chip_clean_ut: Vector3<f64>,
    /// True rod deflection (θx, θy) in S \[rad\] (rest offset included).
    pub theta: Vector2<f64>,
    /// True deflection rate [rad/s].
    pub theta_dot: Vector2<f64>,
    /// True relative airflow at the fins' rest position in S [m/s], propeller wash
    /// included: what the fins feel.
    pub v_air_s: Vector3<f64>,
    /// The same without propeller wash (`eq:rel_airflow_whisker_in_whisker_frame` applied
    /// to the true wind at the fins) [m/s].
    pub v_air_no_wash_s: Vector3<f64>,
    /// Whether this sample carries a corruption spike.
    pub corrupted: bool,
}

/// The resolved truth of one sensor (for evaluation: compare identification results
/// against these).
#[derive(Debug, Clone)]
pub struct WhiskerSensorTruth {
    /// The config's sensor id.
    pub id: u8,
    /// True lumped coefficient c_i = K0 l / k (drag coefficient × lever arm / torsional stiffness; the paper writes ρ/2 c_D a_xy/(k l) with its k a tip stiffness) [rad/(m/s)²].
    pub coeff: f64,
    /// The nominal coefficient from the config [rad/(m/s)²].
    pub coeff_nominal: f64,
    /// Rotation S → B (R_B^S).
    pub q_bs: UnitQuaternion<f64>,
    /// Pivot position in body FRD (r_S_b of the config) \[m\].
    pub r_pivot_b: Vector3<f64>,
    /// Fins' rest position in body FRD \[m\] (where the wind is sampled).
    pub r_fins_b: Vector3<f64>,
    /// Magnet polarity: +1 north up, −1 south up.
    pub polarity: f64,
    /// Rotation chip → S.
    pub r_sc: Rotation3<f64>,
    /// Chip misalignment rotation vector \[rad\] (after the 180° turn about z_S).
    pub chip_misalignment_rad: Vector3<f64>,
    /// Rod mechanics (stiffness, damping, inertia, rest offset).
    pub mech: RodMechanics,
    /// Fin aerodynamics.
    pub aero: FinAero,
    /// Magnet and chip geometry.
    pub magnet: MagnetGeometry,
    /// Propeller-wash gain \[-\].
    pub wash_gain: f64,
    /// Propeller-wash weights per rotor \[-\] (see [`physics::wash_weight`]).
    pub wash_weights: Vec<f64>,
}

impl WhiskerSensorTruth {
    /// Undamped natural frequency √(k/I) [rad/s].
    pub fn omega_n(&self) -> f64 {
        (self.mech.stiffness / self.mech.inertia).sqrt()
    }
}

/// The whisker sensors of one vehicle: state, truth parameters and random streams.
#[derive(Debug, Clone)]
pub struct WhiskerArray {
    sensors: Vec<WhiskerSensorTruth>,
    states: Vec<RodState>,
    out: Vec<WhiskerTruth>,
    earth_field_w_ut: Vector3<f64>,
    noise_ut: f64,
    corruption_probability: f64,
    corruption_magnitude_ut: f64,
    air_density: f64,
    rotor_radius: f64,
    n_rotors: usize,
    rng: ChaCha8Rng,
}

/// One draw from N(0, 1) (Box–Muller, the cosine branch only: simple and deterministic).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl WhiskerArray {
    /// Builds the array for the config's whiskers with the given truth parameters.
    /// `seed` fixes the mounting offsets and all noise.
    pub fn new(
        config: &TruthVehicle,
        params: &WhiskerTruthParams,
        seed: u64,
    ) -> Result<Self, WhiskerError> {
        params.validate()?;
        for o in &params.sensors {
            if !config.whiskers.iter().any(|w| w.id == o.id) {
                return Err(WhiskerError::Param {
                    key: "sensors.id".into(),
                    message: format!("no whisker with id {} in the vehicle config", o.id),
                });
            }
        }
        let air_density = params.air_density.unwrap_or(config.vehicle.air_density);
        let mut offsets_rng = ChaCha8Rng::seed_from_u64(seed);
        offsets_rng.set_stream(1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);

        let inertia = params.rod_inertia();
        let l = params.rod_length;
        let mut sensors = Vec::with_capacity(config.whiskers.len());
        for (i, w) in config.whiskers.iter().enumerate() {
            let q_bs = w
                .rotation
                .to_rotation()
                .map_err(|m| WhiskerError::Config(format!("whiskers[{i}].rotation: {m}")))?;
            let o = params.sensors.iter().find(|o| o.id == w.id);
            let get =
                |f: fn(&SensorTruthOverride) -> Option<f64>, d: f64| o.and_then(f).unwrap_or(d);
            // Always draw the same numbers, overridden or not, so one sensor's override
            // does not reshuffle the others' offsets.
            let draw_rest = Vector2::new(gaussian(&mut offsets_rng), gaussian(&mut offsets_rng))
                * params.rest_offset_sigma_rad;
            let draw_mis = Vector3::new(
                gaussian(&mut offsets_rng),
                gaussian(&mut offsets_rng),
                gaussian(&mut offsets_rng),
            ) * params.chip_misalignment_sigma_rad;
            let rest = o
                .and_then(|o| o.rest_offset_rad)
                .map(Vector2::from)
                .unwrap_or(draw_rest);
            let mis = o
                .and_then(|o| o.chip_misalignment_rad)
                .map(Vector3::from)
                .unwrap_or(draw_mis);

            let stiffness = match (
                o.and_then(|o| o.natural_frequency_hz),
                params.spring_stiffness,
            ) {
                (Some(f), _) => inertia * (std::f64::consts::TAU * f).powi(2),
                (None, Some(k)) => k,
                (None, None) => {
                    inertia * (std::f64::consts::TAU * params.natural_frequency_hz).powi(2)
                }
            };
            let zeta = get(|o| o.damping_ratio, params.damping_ratio);
            let coeff = get(|o| o.coeff, w.coeff);
            let k0 = coeff * stiffness / l;
            let mech = RodMechanics {
                length: l,
                inertia,
                mass_moment: params.mass_moment(),
                stiffness,
                damping: 2.0 * zeta * (stiffness * inertia).sqrt(),
                rest,
                max_tilt: params.max_tilt_rad,
                stop_stiffness: 200.0 * stiffness,
                stop_damping: 2.0 * 0.5 * (200.0 * stiffness * inertia).sqrt(),
            };
            let aero = FinAero {
                k_transverse: k0,
                anisotropy: params.fin_anisotropy,
                fin_azimuth: get(|o| o.fin_azimuth_rad, params.fin_azimuth_rad),
                k_axial: k0 * params.axial_drag_ratio,
            };
            let magnet = MagnetGeometry {
                moment: params.magnet_moment,
                polarity: w.magnet.sign(),
                pivot_offset: params.magnet_pivot_offset,
                chip_distance: params.magnet_chip_distance,
            };
            let r_pivot_b = Vector3::from(w.position_b);
            let r_fins_b = r_pivot_b + q_bs * Vector3::z() * l;
            let wash_weights = config
                .rotors
                .iter()
                .map(|r| {
                    physics::wash_weight(
                        &(r_fins_b - Vector3::from(r.position_b)),
                        params.rotor_radius,
                        params.prop_wash_decay_length,
                    )
                })
                .collect();
            let r_sc = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
                * Rotation3::new(mis);
            sensors.push(WhiskerSensorTruth {
                id: w.id,
                coeff,
                coeff_nominal: w.coeff,
                q_bs,
                r_pivot_b,
                r_fins_b,
                polarity: w.magnet.sign(),
                r_sc,
                chip_misalignment_rad: mis,
                mech,
                aero,
                magnet,
                wash_gain: get(|o| o.prop_wash_gain, params.prop_wash_gain),
                wash_weights,
            });
        }
        let states = sensors
            .iter()
            .map(|s| RodState {
                theta: s.mech.rest,
                theta_dot: Vector2::zeros(),
            })
            .collect();
        let e = params.earth_field_ned_ut;
        Ok(Self {
            out: Vec::with_capacity(sensors.len()),
            states,
            sensors,
            earth_field_w_ut: Vector3::new(e[0], e[1], e[2]),
            noise_ut: params.noise_ut,
            corruption_probability: params.corruption_probability,
            corruption_magnitude_ut: params.corruption_magnitude_ut,
            air_density,
            rotor_radius: params.rotor_radius,
            n_rotors: config.rotors.len(),
            rng,
        })
    }

    /// Number of sensors.
    pub fn len(&self) -> usize {
        self.sensors.len()
    }

    /// Whether the vehicle has no whiskers.
    pub fn is_empty(&self) -> bool {
        self.sensors.is_empty()
    }

    /// The resolved truth of every sensor, in config order.
    pub fn sensors(&self) -> &[WhiskerSensorTruth] {
        &self.sensors
    }

    /// The rod states, in config order.
    pub fn states(&self) -> &[RodState] {
        &self.states
    }

    /// The outputs of the last step (empty before the first).
    pub fn last(&self) -> &[WhiskerTruth] {
        &self.out
    }

    /// Where each sensor's fins are in NED \[m\] for the vehicle at `p_w` with attitude
    /// `q_wb`: sample the wind field there for [`WhiskerInputs::wind_at_sensor_w`].
    pub fn sensor_positions_w(
        &self,
        p_w: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
    ) -> Vec<Vector3<f64>> {
        let mut out = Vec::with_capacity(self.sensors.len());
        self.sensor_positions_w_into(p_w, q_wb, &mut out);
        out
    }

    /// [`Self::sensor_positions_w`] into a reused buffer (cleared first).
    pub fn sensor_positions_w_into(
        &self,
        p_w: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
        out: &mut Vec<Vector3<f64>>,
    ) {
        out.clear();
        out.extend(self.sensors.iter().map(|s| p_w + q_wb * s.r_fins_b));
    }

    /// The propeller wash at each sensor's fins in body FRD [m/s] for the rotor thrusts
    /// `thrust` \[N\] (issue 7): k_w Σ_j w_j √(T_j/(2ρA)) along +z_B.
    pub fn prop_wash_b(&self, sensor: usize, thrust: &[f64]) -> Vector3<f64> {
        let s = &self.sensors[sensor];
        let v: f64 = s
            .wash_weights
            .iter()
            .zip(thrust)
            .map(|(w, t)| w * physics::induced_velocity(*t, self.air_density, self.rotor_radius))
            .sum();
        Vector3::z() * (s.wash_gain * v)
    }

    fn check_inputs(&self, dt: f64, u: &WhiskerInputs) -> Result<(), WhiskerError> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(WhiskerError::BadInput("dt"));
        }
        if u.rotor_thrust.len() != self.n_rotors {
            return Err(WhiskerError::InputLength {
                what: "rotor_thrust",
                expected: self.n_rotors,
                got: u.rotor_thrust.len(),
            });
        }
        if u.wind_at_sensor_w.len() != self.sensors.len() {
            return Err(WhiskerError::InputLength {
                what: "wind_at_sensor_w",
                expected: self.sensors.len(),
                got: u.wind_at_sensor_w.len(),
            });
        }
        let q = u.q_wb.quaternion();
        if !q.coords.iter().all(|x| x.is_finite()) {
            return Err(WhiskerError::BadInput("q_wb"));
        }
        for (name, v) in [
            ("v_w", &u.v_w),
            ("omega_b", &u.omega_b),
            ("omega_dot_b", &u.omega_dot_b),
            ("a_w", &u.a_w),
            ("gravity_w", &u.gravity_w),
        ] {
            if !finite3(v) {
                return Err(WhiskerError::BadInput(name));
            }
        }
        if !u.rotor_thrust.iter().all(|t| t.is_finite()) {
            return Err(WhiskerError::BadInput("rotor_thrust"));
        }
        if !u.wind_at_sensor_w.iter().all(finite3) {
            return Err(WhiskerError::BadInput("wind_at_sensor_w"));
        }
        Ok(())
    }

    /// The per-step forcing of sensor `i` in S, and the airflow with and without wash.
    fn forcing(&self, i: usize, u: &WhiskerInputs) -> (RodForcing, Vector3<f64>, Vector3<f64>) {
        let s = &self.sensors[i];
        let q_ws = u.q_wb * s.q_bs;
        let q_sw = q_ws.inverse();
        // Velocity of the fins' rest point and the air there (eq:rel_airflow_in_body,
        // eq:rel_airflow_whisker_in_whisker_frame, evaluated at the fins).
        let v_fins_w = u.v_w + u.q_wb * u.omega_b.cross(&s.r_fins_b);
        let v_air_no_wash_s = q_sw * (u.wind_at_sensor_w[i] - v_fins_w);
        let wash_s = s.q_bs.inverse() * self.prop_wash_b(i, u.rotor_thrust);
        let v_air_s = v_air_no_wash_s + wash_s;
        let r = s.r_pivot_b;
        let a_pivot_w =
            u.a_w + u.q_wb * (u.omega_dot_b.cross(&r) + u.omega_b.cross(&u.omega_b.cross(&r)));
        let q_sb = s.q_bs.inverse();
        let forcing = RodForcing {
            u_rest_s: v_air_s,
            omega_s: q_sb * u.omega_b,
            alpha_s: q_sb * u.omega_dot_b,
            g_eff_s: q_sw * (u.gravity_w - a_pivot_w),
        };
        (forcing, v_air_s, v_air_no_wash_s)
    }

    /// Advances every rod by `dt` seconds (1 ms typical; sub-stepped internally to
    /// h ≤ 1/(20 ω_n)) with the inputs held constant, and returns the new readings.
    ///
    /// Errors (nothing is advanced): wrong slice lengths, non-finite inputs, dt ∉ (0, 1] s.
    pub fn step(
        &mut self,
        dt: f64,
        inputs: &WhiskerInputs,
    ) -> Result<&[WhiskerTruth], WhiskerError> {
        self.check_inputs(dt, inputs)?;
        self.out.clear();
        for i in 0..self.sensors.len() {
            let (forcing, v_air_s, v_air_no_wash_s) = self.forcing(i, inputs);
            let s = &self.sensors[i];
            // Sub-step for the spring (and the stiffer stop) and for the fins'
            // aerodynamic damping rate 2 K |u| l² / I, whichever is faster.
            let aero_rate = 2.0
                * s.aero.k_transverse
                * (1.0 + s.aero.anisotropy.abs())
                * forcing.u_rest_s.norm()
                * s.mech.length
                * s.mech.length
                / s.mech.inertia;
            let h_max = (1.0 / (20.0 * s.omega_n())).min(0.25 / aero_rate.max(1e-9));
            let n = (dt / h_max).ceil().max(1.0) as usize;
            let h = dt / n as f64;
            let mut st = self.states[i];
            for _ in 0..n {
                st = physics::rk4_step(&st, &s.mech, &s.aero, &forcing, h);
            }
            if !(st
                .theta
                .iter()
                .chain(st.theta_dot.iter())
                .all(|x| x.is_finite()))
            {
                // Cannot happen for finite inputs with a stable step; keep the old state
                // rather than poisoning the simulation.
                tracing::warn!(sensor = s.id, "whisker rod state became non-finite; held");
                st = self.states[i];
            }
            self.states[i] = st;
            let out = self.measure(i, inputs, v_air_s, v_air_no_wash_s);
            self.out.push(out);
        }
        Ok(&self.out)
    }

    /// Puts every rod at its static equilibrium for `inputs` (no transient at the start
    /// of a simulation) and returns the readings there. Same errors as [`Self::step`].
    pub fn settle(&mut self, inputs: &WhiskerInputs) -> Result<&[WhiskerTruth], WhiskerError> {
        self.check_inputs(1e-3, inputs)?;
        self.out.clear();
        for i in 0..self.sensors.len() {
            let (forcing, v_air_s, v_air_no_wash_s) = self.forcing(i, inputs);
            let s = &self.sensors[i];
            let mut st = RodState {
                theta: s.mech.rest,
                theta_dot: Vector2::zeros(),
            };
            // Relaxation θ ← θ + (τ_xy(θ) + τ_elastic(θ)) / k_eff with the local elastic
            // stiffness: a contraction while dτ/dθ < k (the stop only slows it).
            for _ in 0..5000 {
                let tau = physics::external_torque_s(&st, &s.mech, &s.aero, &forcing);
                let k_eff = if st.theta.norm() > s.mech.max_tilt {
                    s.mech.stiffness + s.mech.stop_stiffness
                } else {
                    s.mech.stiffness
                };
                let residual = Vector2::new(tau.x, tau.y) + s.mech.elastic_torque(&st.theta);
                let next = st.theta + residual / k_eff;
                let done = (next - st.theta).norm() < 1e-13;
                st.theta = if next.iter().all(|x| x.is_finite()) {
                    next
                } else {
                    st.theta
                };
                if done {
                    break;
                }
            }
            self.states[i] = st;
            let out = self.measure(i, inputs, v_air_s, v_air_no_wash_s);
            self.out.push(out);
        }
        Ok(&self.out)
    }

    fn measure(
        &mut self,
        i: usize,
        u: &WhiskerInputs,
        v_air_s: Vector3<f64>,
        v_air_no_wash_s: Vector3<f64>,
    ) -> WhiskerTruth {
        let s = &self.sensors[i];
        let st = self.states[i];
        let q_sw = (u.q_wb * s.q_bs).inverse();
        let b_s_ut = s.magnet.field_s(&st.theta) * 1e6 + q_sw * self.earth_field_w_ut;
        let clean = s.r_sc.inverse() * b_s_ut;
        let noise = Vector3::new(
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
        ) * self.noise_ut;
        let corrupted = self.rng.random::<f64>() < self.corruption_probability;
        let mut b = clean + noise;
        if corrupted {
            // A spike of the configured magnitude in a uniformly random direction.
            let dir = Vector3::new(
                gaussian(&mut self.rng),
                gaussian(&mut self.rng),
                gaussian(&mut self.rng),
            );
            let n = dir.norm();
            let dir = if n > 1e-12 { dir / n } else { Vector3::x() };
            b += dir * self.corruption_magnitude_ut;
        }
        WhiskerTruth {
            id: s.id,
            b_chip_ut: b,
            b_chip_clean_ut: clean,
            theta: st.theta,
            theta_dot: st.theta_dot,
            v_air_s,
            v_air_no_wash_s,
            corrupted,
        }
    }
}
