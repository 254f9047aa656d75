//! [`Sim`]: the simulated world stepped deterministically.
//!
//! One [`Sim::step`] advances the world by the physics step (1 ms by default):
//!
//! 1. the flight controller (at its own rate) turns the trajectory reference and the
//!    vehicle state into per-rotor throttles (held until its next update);
//! 2. the turbulence advances; the vehicle is integrated by RK4 with the wind sampled at
//!    its position and the interaction force of the scenario;
//! 3. ground contact is resolved (the vehicle rests on the ground plane NED z = 0);
//! 4. the truth of the new instant is evaluated, and the IMU and odometry produce a
//!    sample when their period has elapsed.
//!
//! Every random process draws from its own stream of the seed ([`crate::rng`]), so a seed
//! gives a bit-identical flight. The controller is fed the true state (an autopilot's
//! estimator would add its own small errors; the published odometry carries noise and
//! latency).
//!
//! Typical fast-mode use:
//!
//! ```no_run
//! use hil::scenario::Scenario;
//! use hil::sim::Sim;
//! let loaded = Scenario::load("hil/scenarios/hover.toml").unwrap();
//! let mut sim = Sim::new(&loaded.scenario, &loaded.truth, None).unwrap();
//! while !sim.finished() {
//!     let out = sim.step();
//!     if let Some(imu) = out.imu { /* HIGHRES_IMU */ let _ = imu; }
//!     if let Some(odo) = out.odometry { /* ODOMETRY */ let _ = odo; }
//!     let _truth = &out.truth; // the project's truth message
//! }
//! ```

use crate::controller::{ControlOutput, ControlState, FlightController, MixerError, Reference};
use crate::imu::{specific_force_b, Imu, ImuSample};
use crate::motor;
use crate::odometry::{Kinematics, Odometry, OdometrySample};
use crate::rng::SimRng;
use crate::scenario::Scenario;
use crate::touch::{TouchField, TouchSpec};
use crate::trajectory::{Phase, TrajectoryGenerator};
use crate::truth::TruthVehicle;
use crate::vehicle::{
    Evaluation, ParamError, RotorArray, Surroundings, VehicleParams, VehicleState, MAX_ROTORS,
};
use crate::whisker::{WhiskerArray, WhiskerError, WhiskerInputs, WhiskerTruth};
use crate::wind::{WindField, WindSource};
use nalgebra::{UnitQuaternion, Vector3};

/// Why a simulation could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A truth parameter is invalid.
    #[error("truth vehicle")]
    Params(#[from] ParamError),
    /// The rotor geometry cannot be mixed.
    #[error("controller")]
    Mixer(#[from] MixerError),
    /// The scenario is invalid.
    #[error("scenario: key `{0}`: {1}")]
    Scenario(String, String),
    /// The whisker sensors cannot be built.
    #[error("whiskers")]
    Whisker(#[from] WhiskerError),
}

/// The ground truth of one instant (what the project's truth message carries, and more).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time since boot [s].
    pub t: f64,
    /// Trajectory phase.
    pub phase: Phase,
    /// Resting on the ground.
    pub on_ground: bool,
    /// CoM position NED [m].
    pub p_w: Vector3<f64>,
    /// CoM velocity NED [m/s].
    pub v_w: Vector3<f64>,
    /// CoM acceleration NED [m/s²].
    pub a_w: Vector3<f64>,
    /// Attitude body FRD → world NED.
    pub q_bw: UnitQuaternion<f64>,
    /// Angular rate body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// Angular acceleration body FRD [rad/s²].
    pub alpha_b: Vector3<f64>,
    /// Specific force body FRD [m/s²] (what a perfect accelerometer reads).
    pub specific_force_b: Vector3<f64>,
    /// Wind at the CoM NED [m/s].
    pub v_wind_w: Vector3<f64>,
    /// Relative airflow at the CoM in body FRD, `Rᵀ (v_wind − v)` [m/s]
    /// (`eq:rel_airflow_in_body`).
    pub v_air_b: Vector3<f64>,
    /// Total aerodynamic force (isotropic + rotor drag) NED [N] (`f_drag` of
    /// `eq:mav_dynamic_model`, with the truth's richer model: distributed over the frame,
    /// each part with its local airflow, see [`crate::aero`]).
    pub f_drag_w: Vector3<f64>,
    /// Its isotropic part (`eq:drag_force`) NED [N].
    pub f_drag_iso_w: Vector3<f64>,
    /// Its rotor-drag part NED [N].
    pub f_rotor_drag_w: Vector3<f64>,
    /// Interaction force NED [N] (`f_touch`).
    pub f_touch_w: Vector3<f64>,
    /// Per-rotor thrust [N] (first `n_rotors` entries).
    pub thrust: RotorArray,
    /// Total thrust [N].
    pub thrust_total: f64,
    /// Per-rotor normalized throttle applied [-].
    pub throttle: RotorArray,
    /// Per-rotor normalized rotor speed ω/ω_max [-].
    pub rotor_speed: RotorArray,
    /// Number of rotors.
    pub n_rotors: usize,
    /// The trajectory reference the controller tracked.
    pub reference: Reference,
}

/// The autopilot's motor outputs at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorOutputs {
    /// Time since boot [s].
    pub t: f64,
    /// Motors armed.
    pub armed: bool,
    /// Normalized throttle per rotor [-] (config order).
    pub throttle: RotorArray,
    /// PWM pulse width per rotor [µs] (the rotor's `pwm_min..pwm_max`).
    pub pwm: [u16; MAX_ROTORS],
    /// Autopilot output channel of each rotor (1-based).
    pub channel: [u8; MAX_ROTORS],
    /// Number of rotors.
    pub n_rotors: usize,
}

/// What one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// The truth at the end of the step.
    pub truth: Truth,
    /// An IMU sample, if one was due.
    pub imu: Option<ImuSample>,
    /// An odometry sample, if one was due.
    pub odometry: Option<OdometrySample>,
    /// The motor outputs applied over the step.
    pub motors: MotorOutputs,
    /// Whether a whisker publication (WHISKER_RAW, at `sensors.whisker_rate_hz`) is due:
    /// read [`Sim::whisker_readings`]. The rods themselves are integrated every step.
    pub whiskers_due: bool,
}

fn whisker_inputs<'a>(tr: &'a Truth, gravity: f64, wind: &'a [Vector3<f64>]) -> WhiskerInputs<'a> {
    WhiskerInputs {
        q_wb: tr.q_bw,
        v_w: tr.v_w,
        omega_b: tr.omega_b,
        omega_dot_b: tr.alpha_b,
        a_w: tr.a_w,
        gravity_w: Vector3::new(0.0, 0.0, gravity),
        rotor_thrust: &tr.thrust[..tr.n_rotors],
        wind_at_sensor_w: wind,
    }
}

struct Env<'a> {
    wind: &'a WindField,
    touch: &'a TouchField,
}

impl Surroundings for Env<'_> {
    fn wind_w(&self, p_w: &Vector3<f64>, t: f64) -> Vector3<f64> {
        self.wind.velocity_w(p_w, t)
    }
    fn f_touch_w(&self, t: f64) -> Vector3<f64> {
        self.touch.force_w(t)
    }
}

/// The simulated world.
pub struct Sim {
    seed: u64,
    dt: f64,
    ctrl_every: u64,
    k: u64,
    max_duration: f64,
    params: VehicleParams,
    state: VehicleState,
    controller: FlightController,
    trajectory: TrajectoryGenerator,
    wind: WindField,
    touch: TouchField,
    imu: Imu,
    odometry: Odometry,
    next_imu: u64,
    next_odo: u64,
    imu_every: f64,
    odo_every: f64,
    n_imu: u64,
    n_odo: u64,
    throttle: RotorArray,
    last_control: Option<ControlOutput>,
    on_ground: bool,
    landed_since: Option<f64>,
    pwm_range: Vec<(u16, u16)>,
    channels: [u8; MAX_ROTORS],
    truth: Truth,
    whiskers: Option<WhiskerArray>,
    wind_at_sensors: Vec<Vector3<f64>>,
    whisker_every: f64,
    next_whisker: u64,
    n_whisker: u64,
}

impl Sim {
    /// A world for `scenario` flying the truth vehicle `vehicle` (whisker physics: the
    /// scenario's `[whiskers]` if given, else the vehicle's); `seed` overrides the
    /// scenario's seed.
    pub fn new(
        scenario: &Scenario,
        vehicle: &TruthVehicle,
        seed: Option<u64>,
    ) -> Result<Self, SimError> {
        scenario
            .validate()
            .map_err(|(k, m)| SimError::Scenario(k, m))?;
        let seed = seed.unwrap_or(scenario.seed);
        let params = VehicleParams::from_truth(vehicle, &scenario.truth)?;
        let controller = FlightController::new(vehicle, scenario.controller.clone())?;
        let trajectory = TrajectoryGenerator::new(&scenario.trajectory, seed);
        let dt = 1.0 / scenario.sim.rate_hz;
        let state = VehicleState::at_rest(trajectory.home_w(), trajectory.yaw());
        let wind = WindField::new(&scenario.wind, seed);
        let touch = TouchField::new(&scenario.touch);
        let imu = Imu::new(&scenario.sensors.imu, SimRng::stream(seed, "imu"));
        let odometry = Odometry::new(
            &scenario.sensors.odometry,
            SimRng::stream(seed, "odometry"),
            dt,
        );
        let whiskers = if vehicle.whiskers.is_empty() {
            None
        } else {
            // The whisker streams are derived from the world seed but kept apart from it.
            let wseed = SimRng::stream(seed, "whiskers").next_u64();
            let physics = scenario
                .whiskers
                .as_ref()
                .unwrap_or(&vehicle.whisker_physics);
            Some(WhiskerArray::new(vehicle, physics, wseed)?)
        };
        let mut channels = [0u8; MAX_ROTORS];
        for (i, r) in vehicle.rotors.iter().enumerate().take(MAX_ROTORS) {
            channels[i] = r.output_channel;
        }
        let mut sim = Self {
            seed,
            dt,
            ctrl_every: (scenario.sim.rate_hz / scenario.sim.controller_rate_hz).round() as u64,
            k: 0,
            max_duration: scenario.sim.max_duration,
            imu_every: scenario.sim.rate_hz / scenario.sensors.imu.rate_hz,
            odo_every: scenario.sim.rate_hz / scenario.sensors.odometry.rate_hz,
            params,
            state,
            controller,
            trajectory,
            wind,
            touch,
            imu,
            odometry,
            next_imu: 0,
            next_odo: 0,
            n_imu: 0,
            n_odo: 0,
            throttle: [0.0; MAX_ROTORS],
            last_control: None,
            on_ground: true,
            landed_since: None,
            pwm_range: vehicle
                .rotors
                .iter()
                .map(|r| (r.pwm_min, r.pwm_max))
                .collect(),
            channels,
            wind_at_sensors: vec![Vector3::zeros(); vehicle.whiskers.len()],
            whiskers,
            whisker_every: scenario.sim.rate_hz / scenario.sensors.whisker_rate(),
            next_whisker: 1,
            n_whisker: 0,
            truth: Truth {
                t: 0.0,
                phase: Phase::Idle,
                on_ground: true,
                p_w: Vector3::zeros(),
                v_w: Vector3::zeros(),
                a_w: Vector3::zeros(),
                q_bw: UnitQuaternion::identity(),
                omega_b: Vector3::zeros(),
                alpha_b: Vector3::zeros(),
                specific_force_b: Vector3::zeros(),
                v_wind_w: Vector3::zeros(),
                v_air_b: Vector3::zeros(),
                f_drag_w: Vector3::zeros(),
                f_drag_iso_w: Vector3::zeros(),
                f_rotor_drag_w: Vector3::zeros(),
                f_touch_w: Vector3::zeros(),
                thrust: [0.0; MAX_ROTORS],
                thrust_total: 0.0,
                throttle: [0.0; MAX_ROTORS],
                rotor_speed: [0.0; MAX_ROTORS],
                n_rotors: 0,
                reference: Reference::default(),
            },
        };
        sim.next_imu = 1;
        sim.next_odo = 1;
        sim.refresh_truth();
        sim.settle_whiskers()?;
        let tr = sim.truth;
        sim.odometry.record(Kinematics {
            t: tr.t,
            p_w: tr.p_w,
            q_bw: tr.q_bw,
            v_w: tr.v_w,
            omega_b: tr.omega_b,
        });
        Ok(sim)
    }

    /// The seed in use.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Time since boot [s].
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// The physics step [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.k
    }

    /// The truth at the current instant.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The truth vehicle state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The truth vehicle parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// The trajectory phase.
    pub fn phase(&self) -> Phase {
        self.trajectory.phase()
    }

    /// The flight controller (e.g. to read its integrators).
    pub fn controller(&self) -> &FlightController {
        &self.controller
    }

    /// The last controller output (None before the first armed update).
    pub fn last_control(&self) -> Option<&ControlOutput> {
        self.last_control.as_ref()
    }

    /// The wind at any world point at the current time, NED [m/s] (for the whisker
    /// physics: the wind at each sensor's location).
    pub fn wind_at(&self, p_w: &Vector3<f64>) -> Vector3<f64> {
        self.wind.velocity_w(p_w, self.time())
    }

    /// The wind field itself.
    pub fn wind_field(&self) -> &WindField {
        &self.wind
    }

    /// Adds a wind source from now on (times in its schedule are simulation time); it
    /// acts from the next step. For tests that switch wind on by command.
    pub fn add_wind(&mut self, source: WindSource) -> Result<(), SimError> {
        self.wind
            .push(source)
            .map_err(|(k, m)| SimError::Scenario(k, m))
    }

    /// Adds an interaction-force profile (times are simulation time); it acts from the
    /// next step. For tests that apply a touch by command.
    pub fn add_touch(&mut self, spec: TouchSpec) -> Result<(), SimError> {
        self.touch
            .push(spec)
            .map_err(|(k, m)| SimError::Scenario(k, m))
    }

    /// True once the vehicle has landed (and sat for 1 s) or the scenario's
    /// `sim.max_duration` has passed.
    pub fn finished(&self) -> bool {
        self.time() >= self.max_duration - 0.5 * self.dt
            || self.landed_since.is_some_and(|t0| self.time() - t0 >= 1.0)
    }

    /// The whisker array (None if the vehicle has no whiskers).
    pub fn whisker_array(&self) -> Option<&WhiskerArray> {
        self.whiskers.as_ref()
    }

    /// The whisker readings of the last step (field at each chip and its truth), in the
    /// config's whisker order; empty if the vehicle has no whiskers.
    pub fn whisker_readings(&self) -> &[WhiskerTruth] {
        self.whiskers.as_ref().map(|w| w.last()).unwrap_or(&[])
    }

    fn sample_wind_at_sensors(&mut self) {
        if let Some(w) = &self.whiskers {
            let t = self.time();
            for (i, s) in w.sensors().iter().enumerate() {
                let p = self.state.p_w + self.state.q_bw.transform_vector(&s.r_fins_b);
                self.wind_at_sensors[i] = self.wind.velocity_w(&p, t);
            }
        }
    }

    fn settle_whiskers(&mut self) -> Result<(), WhiskerError> {
        self.sample_wind_at_sensors();
        if let Some(w) = &mut self.whiskers {
            let inputs = whisker_inputs(&self.truth, self.params.gravity, &self.wind_at_sensors);
            w.settle(&inputs)?;
        }
        Ok(())
    }

    fn step_whiskers(&mut self) {
        self.sample_wind_at_sensors();
        if let Some(w) = &mut self.whiskers {
            let inputs = whisker_inputs(&self.truth, self.params.gravity, &self.wind_at_sensors);
            if let Err(e) = w.step(self.dt, &inputs) {
                // Only a non-finite truth could cause this: log it and keep flying.
                tracing::warn!(error = %e, t = self.truth.t, "whisker step rejected");
            }
        }
    }

    /// The motor outputs currently applied.
    pub fn motors(&self) -> MotorOutputs {
        let n = self.params.n_rotors();
        let mut pwm = [0u16; MAX_ROTORS];
        for (i, (lo, hi)) in self.pwm_range.iter().enumerate().take(n) {
            pwm[i] = motor::throttle_to_pwm(self.throttle[i], *lo, *hi);
        }
        MotorOutputs {
            t: self.time(),
            armed: self.trajectory.phase().armed(),
            throttle: self.throttle,
            pwm,
            channel: self.channels,
            n_rotors: n,
        }
    }

    fn refresh_truth(&mut self) {
        let env = Env {
            wind: &self.wind,
            touch: &self.touch,
        };
        let t = self.time();
        let e: Evaluation = self.params.evaluate(t, &self.state, &self.throttle, &env);
        let (a_w, alpha_b) = if self.on_ground {
            (Vector3::zeros(), Vector3::zeros())
        } else {
            (e.a_w, e.alpha_b)
        };
        self.truth = Truth {
            t,
            phase: self.trajectory.phase(),
            on_ground: self.on_ground,
            p_w: self.state.p_w,
            v_w: self.state.v_w,
            a_w,
            q_bw: self.state.q_bw,
            omega_b: self.state.omega_b,
            alpha_b,
            specific_force_b: specific_force_b(&a_w, &self.state.q_bw, self.params.gravity),
            v_wind_w: e.v_wind_w,
            v_air_b: e.v_air_b,
            f_drag_w: e.aero.total_w(),
            f_drag_iso_w: e.aero.f_iso_w,
            f_rotor_drag_w: e.aero.f_rotor_w,
            f_touch_w: e.f_touch_w,
            thrust: e.thrust,
            thrust_total: e.thrust_total,
            throttle: self.throttle,
            rotor_speed: self.state.rotor_speed,
            n_rotors: self.params.n_rotors(),
            reference: *self.trajectory.reference(),
        };
    }

    /// Advances the world by one physics step and returns what it produced.
    pub fn step(&mut self) -> StepOutput {
        let t = self.time();
        let armed = self.trajectory.phase().armed();
        // 1. Controller.
        if self.k.is_multiple_of(self.ctrl_every) {
            if armed {
                let x = ControlState {
                    p_w: self.state.p_w,
                    v_w: self.state.v_w,
                    q_bw: self.state.q_bw,
                    omega_b: self.state.omega_b,
                };
                let out = self.controller.update(
                    self.dt * self.ctrl_every as f64,
                    self.trajectory.reference(),
                    &x,
                );
                if self.on_ground && self.trajectory.phase() == Phase::Takeoff {
                    // Spool up on the ground without winding up attitude integrators.
                    self.controller.reset();
                }
                self.throttle = out.throttle;
                self.last_control = Some(out);
            } else {
                self.controller.reset();
                self.throttle = [0.0; MAX_ROTORS];
            }
        }
        let motors = self.motors();
        // 2. Turbulence and RK4.
        let airspeed = (self.truth.v_wind_w - self.state.v_w).norm();
        self.wind.advance(self.dt, airspeed);
        let env = Env {
            wind: &self.wind,
            touch: &self.touch,
        };
        let mut next = self
            .params
            .rk4_step(t, self.dt, &self.state, &self.throttle, &env);
        // 3. Ground contact: the plane z = 0 holds the vehicle up and stops it.
        self.on_ground = false;
        if next.p_w.z >= 0.0 {
            next.p_w.z = 0.0;
            next.v_w = Vector3::zeros();
            next.omega_b = Vector3::zeros();
            let (_, _, yaw) = next.q_bw.euler_angles();
            next.q_bw = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            self.on_ground = true;
        }
        self.state = next;
        self.k += 1;
        // Trajectory to the new instant.
        self.trajectory.step(self.dt, self.on_ground);
        if self.trajectory.phase() == Phase::Landed && self.landed_since.is_none() {
            self.landed_since = Some(self.time());
        }
        // 4. Truth and sensors.
        self.refresh_truth();
        self.step_whiskers();
        let whiskers_due = self.whiskers.is_some() && self.k >= self.next_whisker;
        if whiskers_due {
            self.n_whisker += 1;
            self.next_whisker = (self.n_whisker as f64 * self.whisker_every).round() as u64 + 1;
        }
        let tr = &self.truth;
        self.odometry.record(Kinematics {
            t: tr.t,
            p_w: tr.p_w,
            q_bw: tr.q_bw,
            v_w: tr.v_w,
            omega_b: tr.omega_b,
        });
        let imu = if self.k >= self.next_imu {
            self.n_imu += 1;
            self.next_imu = (self.n_imu as f64 * self.imu_every).round().max(1.0) as u64 + 1;
            Some(self.imu.sample(tr.t, &tr.specific_force_b, &tr.omega_b))
        } else {
            None
        };
        let odometry = if self.k >= self.next_odo {
            self.n_odo += 1;
            self.next_odo = (self.n_odo as f64 * self.odo_every).round().max(1.0) as u64 + 1;
            self.odometry.sample(tr.t)
        } else {
            None
        };
        StepOutput {
            truth: self.truth,
            imu,
            odometry,
            motors,
            whiskers_due,
        }
    }

    /// Steps until `t_end` (or until finished), calling `f` on every output.
    pub fn run_until(&mut self, t_end: f64, mut f: impl FnMut(&StepOutput)) {
        while self.time() < t_end - 0.5 * self.dt && !self.finished() {
            let out = self.step();
            f(&out);
        }
    }
}
