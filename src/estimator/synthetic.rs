//! A model-consistent synthetic data generator, for tests, benchmarks and the example.
//!
//! **This is not the simulator** (`hil/` is): the truth here is propagated with the very
//! models the filter uses ([`crate::model`], [`super::propagate`]) plus white noise with
//! the configured densities, so the filter's assumptions hold exactly. That makes it the
//! right tool to check the filter's algebra (convergence, consistency) and the wrong one
//! to judge how the filter copes with real physics.
//!
//! The vehicle is flown by a simple geometric controller (position PID, attitude PD) on
//! the true state, at 100 Hz. Truth advances in 1 ms steps; odometry comes at 100 Hz,
//! whiskers and body airflow at 50 Hz, at offsets from the control ticks so the filter is
//! used asynchronously.

use super::attitude::exp_rotation_vector;
use super::propagate::ProcessModel;
use super::state::State;
use super::types::{
    AirflowMeasurement, EstimatorError, Odometry, UpdateOutcome, WhiskerAngles, MAX_WHISKERS,
};
use super::WindForceFilter;
use crate::config::Config;
use crate::model::{relative_airflow_b, ControlInput, DragModel, RigidBody, WhiskerGeometry};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

/// A small deterministic random number generator (SplitMix64 with Box–Muller normals),
/// so runs are reproducible from a seed without extra dependencies.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x5DEE_CE66_D1CE_4E5B,
            spare: None,
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let a = 2.0 * std::f64::consts::PI * self.uniform();
        self.spare = Some(r * a.sin());
        r * a.cos()
    }

    /// A vector of independent normals with per-axis σ.
    pub fn normal3(&mut self, sigma: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.normal() * sigma.x,
            self.normal() * sigma.y,
            self.normal() * sigma.z,
        )
    }
}

/// Where the vehicle is flown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trajectory {
    /// Hold a position (NED) \[m\].
    Hover(Vector3<f64>),
    /// A horizontal circle around `center` of `radius` \[m\] at `speed` \[m/s\].
    Circle {
        /// Centre (NED) \[m\].
        center: Vector3<f64>,
        /// Radius \[m\].
        radius: f64,
        /// Tangential speed \[m/s\].
        speed: f64,
    },
}

/// A synthetic scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    /// Trajectory.
    pub trajectory: Trajectory,
    /// Initial (and, without random walk, constant) wind in NED \[m/s\].
    pub wind_w: Vector3<f64>,
    /// Interaction force in NED \[N\], applied from `touch_start_us` on.
    pub touch_w: Vector3<f64>,
    /// When the interaction force starts \[µs\].
    pub touch_start_us: u64,
    /// Random walks of wind and touch with the configured densities `q_v_wind`, `q_f_touch`.
    pub disturbance_random_walk: bool,
    /// White noise on p, attitude, v, ω with the configured densities `q_position`,
    /// `q_attitude`, `q_velocity`, `q_omega`.
    pub kinematic_noise: bool,
    /// Measurement noise with the configured σ (`r_*`).
    pub measurement_noise: bool,
    /// Emit whisker samples.
    pub whiskers: bool,
    /// Emit body-airflow samples.
    pub airflow: bool,
    /// Rotor-drag coefficient of the truth \[N/(N·m/s)\] (issue 7); `None` = the config's
    /// `drag.rotor_drag_coeff`. Lets a test fly truth with rotor drag against a filter
    /// configured without it (and vice versa).
    pub truth_rotor_drag_coeff: Option<f64>,
    /// Thrust scale of the truth (real thrust = s × the configured curve, issue 7);
    /// `None` = the config's `filter.thrust_scale.initial`.
    pub truth_thrust_scale: Option<f64>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            trajectory: Trajectory::Hover(Vector3::new(0.0, 0.0, -2.0)),
            wind_w: Vector3::zeros(),
            touch_w: Vector3::zeros(),
            touch_start_us: 0,
            disturbance_random_walk: false,
            kinematic_noise: true,
            measurement_noise: true,
            whiskers: true,
            airflow: false,
            truth_rotor_drag_coeff: None,
            truth_thrust_scale: None,
        }
    }
}

/// One generated input for the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The controller's output, held from this time on.
    Control(u64, ControlInput),
    /// An odometry sample.
    Odometry(u64, Odometry),
    /// A whisker sample (all configured sensors).
    Whiskers(u64, WhiskerAngles),
    /// A body-airflow sample.
    Airflow(u64, AirflowMeasurement),
}

impl Event {
    /// Time of the event \[µs\].
    pub fn time_us(&self) -> u64 {
        match *self {
            Event::Control(t, _)
            | Event::Odometry(t, _)
            | Event::Whiskers(t, _)
            | Event::Airflow(t, _) => t,
        }
    }

    /// Feeds the event to a filter the way the daemon will: controls through
    /// [`WindForceFilter::apply_control`], measurements through their update. Controls give
    /// `Ok(None)`.
    pub fn apply_to(
        &self,
        f: &mut WindForceFilter,
    ) -> Result<Option<UpdateOutcome>, EstimatorError> {
        match self {
            Event::Control(t, u) => f.apply_control(*t, u).map(|_| None),
            Event::Odometry(t, o) => f.update_odometry(*t, o).map(Some),
            Event::Whiskers(t, w) => f.update_whiskers(*t, w).map(Some),
            Event::Airflow(t, a) => f.update_airflow(*t, a).map(Some),
        }
    }
}

/// The true values at the generator's current time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time \[µs\].
    pub t_us: u64,
    /// True state (its f_touch_w and v_wind_w are the true disturbances).
    pub state: State,
    /// True drag force (NED) \[N\].
    pub f_drag_w: Vector3<f64>,
    /// True relative airflow in FRD \[m/s\].
    pub v_air_b: Vector3<f64>,
}

/// Truth step \[µs\].
pub const TRUTH_STEP_US: u64 = 1_000;
/// Control and odometry period \[µs\].
pub const CONTROL_PERIOD_US: u64 = 10_000;
/// Whisker and airflow period \[µs\].
pub const WHISKER_PERIOD_US: u64 = 20_000;

/// The generator: truth, controller and sensors.
#[derive(Debug, Clone)]
pub struct SyntheticRun {
    scenario: Scenario,
    process: ProcessModel,
    drag: DragModel,
    body: RigidBody,
    whiskers: [Option<WhiskerGeometry>; MAX_WHISKERS],
    n_rotors: usize,
    rng: Rng,
    t_us: u64,
    x: State,
    touch_offset_w: Vector3<f64>,
    u: ControlInput,
    integral: Vector3<f64>,
    q_sigma: [f64; 6],
    r_odom: [f64; 4],
    r_theta: f64,
    r_theta_rel: f64,
    r_airflow: Vector3<f64>,
}

impl SyntheticRun {
    /// A run of `scenario` for the vehicle of `cfg`, with noise from `seed`. The truth starts
    /// at the trajectory's start, level, at rest relative to the reference.
    pub fn new(cfg: &Config, scenario: Scenario, seed: u64) -> Self {
        let body = RigidBody::from_config(cfg);
        let mut drag = DragModel::from_config(cfg);
        if let Some(k) = scenario.truth_rotor_drag_coeff {
            drag.k_rd = k;
        }
        let mut whiskers = [None; MAX_WHISKERS];
        for (slot, w) in whiskers.iter_mut().zip(cfg.whiskers.iter()) {
            *slot = WhiskerGeometry::from_configs(w, &cfg.filter.whisker_model);
        }
        let f = &cfg.filter;
        let (p0, v0, _) = reference(&scenario.trajectory, 0.0);
        let x = State {
            p_w: p0,
            q_wb: UnitQuaternion::identity(),
            v_w: v0,
            omega_b: Vector3::zeros(),
            f_touch_w: Vector3::zeros(),
            v_wind_w: scenario.wind_w,
            thrust_scale: scenario
                .truth_thrust_scale
                .unwrap_or(f.thrust_scale.initial),
            wind_falloff: 0.0,
        };
        let mut run = Self {
            scenario,
            process: ProcessModel {
                body,
                drag,
                spread: None,
            },
            drag,
            body,
            whiskers,
            n_rotors: cfg.rotors.len().max(1),
            rng: Rng::new(seed),
            t_us: 0,
            x,
            touch_offset_w: Vector3::zeros(),
            u: ControlInput::default(),
            integral: Vector3::zeros(),
            q_sigma: [
                f.q_position,
                f.q_attitude,
                f.q_velocity,
                f.q_omega,
                f.q_f_touch,
                f.q_v_wind,
            ],
            r_odom: [f.r_position, f.r_attitude, f.r_velocity, f.r_omega],
            r_theta: f.r_theta,
            r_theta_rel: f.r_theta_rel,
            r_airflow: Vector3::from(f.r_airflow),
        };
        run.x.f_touch_w = run.touch_at(0);
        run.u = run.control();
        run
    }

    /// Current time \[µs\].
    pub fn time_us(&self) -> u64 {
        self.t_us
    }

    /// The truth now.
    pub fn truth(&self) -> Truth {
        Truth {
            t_us: self.t_us,
            state: self.x,
            f_drag_w: self.drag.total_force_w(
                &self.x.v_wind_w,
                &self.x.v_w,
                &self.x.q_wb,
                &(self.x.q_wb * Vector3::z()),
                self.u.f_cmd * self.x.thrust_scale,
            ),
            v_air_b: relative_airflow_b(&self.x.q_wb, &self.x.v_wind_w, &self.x.v_w),
        }
    }

    fn touch_at(&self, t_us: u64) -> Vector3<f64> {
        let base = if t_us >= self.scenario.touch_start_us {
            self.scenario.touch_w
        } else {
            Vector3::zeros()
        };
        base + self.touch_offset_w
    }

    /// The events at the current time: the control tick first (with the odometry of the
    /// same tick after it), then whisker/airflow samples. Call [`Self::advance`] between.
    pub fn events(&mut self) -> [Option<Event>; 4] {
        let t = self.t_us;
        let mut out = [None; 4];
        if t.is_multiple_of(CONTROL_PERIOD_US) {
            self.u = self.control();
            out[0] = Some(Event::Control(t, self.u));
        }
        if t % CONTROL_PERIOD_US == 5_000 {
            out[1] = Some(Event::Odometry(t, self.odometry()));
        }
        if self.scenario.whiskers && t % WHISKER_PERIOD_US == 3_000 {
            out[2] = Some(Event::Whiskers(t, self.whisker_sample()));
        }
        if self.scenario.airflow && t % WHISKER_PERIOD_US == 13_000 {
            let v = self.truth().v_air_b + self.noise(&self.r_airflow.clone());
            out[3] = Some(Event::Airflow(
                t,
                AirflowMeasurement {
                    v_air_b: v,
                    sigma: None,
                },
            ));
        }
        out
    }

    fn noise(&mut self, sigma: &Vector3<f64>) -> Vector3<f64> {
        if self.scenario.measurement_noise {
            self.rng.normal3(sigma)
        } else {
            Vector3::zeros()
        }
    }

    fn odometry(&mut self) -> Odometry {
        let [rp, ra, rv, rw] = self.r_odom.map(Vector3::repeat);
        let dq = exp_rotation_vector(&self.noise(&ra));
        Odometry {
            p_w: self.x.p_w + self.noise(&rp),
            q_wb: self.x.q_wb * dq,
            v_w: self.x.v_w + self.noise(&rv),
            omega_b: self.x.omega_b + self.noise(&rw),
        }
    }

    fn whisker_sample(&mut self) -> WhiskerAngles {
        let v_inf_b = relative_airflow_b(&self.x.q_wb, &self.x.v_wind_w, &self.x.v_w);
        let per_rotor = self.u.f_cmd * self.x.thrust_scale / self.n_rotors as f64;
        let mut a = WhiskerAngles::default();
        for i in 0..MAX_WHISKERS {
            if let Some(g) = self.whiskers[i] {
                let th = g.deflection_in_wash(&v_inf_b, &self.x.omega_b, per_rotor);
                // The filter's noise model: σ² = r_theta² + (r_theta_rel |θ|)².
                let sigma = (self.r_theta.powi(2) + (self.r_theta_rel * th.norm()).powi(2)).sqrt();
                let n = self.noise(&Vector3::repeat(sigma));
                a.theta[i] = Some(th + Vector2::new(n.x, n.y));
            }
        }
        a
    }

    /// Advances the truth by one 1 ms step.
    pub fn advance(&mut self) {
        let h = TRUTH_STEP_US as f64 * 1e-6;
        let mut x = self.process.step(&self.x, &self.u, h);
        let sq = h.sqrt();
        if self.scenario.kinematic_noise {
            let [qp, qa, qv, qw, _, _] = self.q_sigma.map(|s| Vector3::repeat(s * sq));
            x.p_w += self.rng.normal3(&qp);
            x.q_wb *= exp_rotation_vector(&self.rng.normal3(&qa));
            x.v_w += self.rng.normal3(&qv);
            x.omega_b += self.rng.normal3(&qw);
        }
        if self.scenario.disturbance_random_walk {
            let qf = Vector3::repeat(self.q_sigma[4] * sq);
            let qw = Vector3::repeat(self.q_sigma[5] * sq);
            self.touch_offset_w += self.rng.normal3(&qf);
            x.v_wind_w += self.rng.normal3(&qw);
        }
        self.t_us += TRUTH_STEP_US;
        x.f_touch_w = self.touch_at(self.t_us);
        self.x = x;
    }

    /// Geometric controller on the true state (position PID, attitude PD, yaw 0).
    fn control(&mut self) -> ControlInput {
        let t = self.t_us as f64 * 1e-6;
        let (p_ref, v_ref, a_ref) = reference(&self.scenario.trajectory, t);
        let (kp, kd, ki) = (4.0, 3.6, 1.0);
        let e_p = self.x.p_w - p_ref;
        let e_v = self.x.v_w - v_ref;
        self.integral += e_p * (CONTROL_PERIOD_US as f64 * 1e-6);
        self.integral = self.integral.map(|v| v.clamp(-5.0, 5.0));
        let a_cmd = a_ref - e_p * kp - e_v * kd - self.integral * ki;
        let m = self.body.mass;
        let force_w = (a_cmd - self.body.gravity_w()) * m;
        let r = self.x.q_wb.to_rotation_matrix();
        let z_b = r * Vector3::z();
        let f_cmd = (-force_w.dot(&z_b)).max(0.0);
        let z_des = -force_w.normalize();
        let y_des = z_des.cross(&Vector3::x()).normalize();
        let x_des = y_des.cross(&z_des);
        let r_des = Matrix3::from_columns(&[x_des, y_des, z_des]);
        let rm = r.matrix();
        let e = (r_des.transpose() * rm - rm.transpose() * r_des) * 0.5;
        let e_r = Vector3::new(e[(2, 1)], e[(0, 2)], e[(1, 0)]);
        let w = self.x.omega_b;
        let j = self.body.inertia_b;
        let (kr, kw) = (225.0, 24.0);
        let tau = -(j * (e_r * kr + w * kw)) + w.cross(&(j * w));
        ControlInput {
            f_cmd,
            tau_cmd_b: tau,
        }
    }
}

/// Reference position, velocity, acceleration of a trajectory at time t \[s\].
fn reference(tr: &Trajectory, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    match *tr {
        Trajectory::Hover(p) => (p, Vector3::zeros(), Vector3::zeros()),
        Trajectory::Circle {
            center,
            radius,
            speed,
        } => {
            let w = speed / radius;
            let (s, c) = (w * t).sin_cos();
            (
                center + Vector3::new(radius * c, radius * s, 0.0),
                Vector3::new(-speed * s, speed * c, 0.0),
                Vector3::new(-speed * w * c, -speed * w * s, 0.0),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_moments() {
        let mut r = Rng::new(7);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = r.normal();
            s += x;
            s2 += x * x;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
        let mut a = Rng::new(42);
        let mut b = Rng::new(42);
        assert_eq!(a.next_u64(), b.next_u64());
    }

    #[test]
    fn controller_holds_hover_against_wind_and_touch() {
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        let sc = Scenario {
            wind_w: Vector3::new(3.0, 0.0, 0.0),
            touch_w: Vector3::new(0.0, 4.0, 0.0),
            kinematic_noise: false,
            ..Scenario::default()
        };
        let mut run = SyntheticRun::new(&cfg, sc, 1);
        for _ in 0..20_000 {
            let _ = run.events();
            run.advance();
        }
        let t = run.truth();
        assert!(
            (t.state.p_w - Vector3::new(0.0, 0.0, -2.0)).norm() < 0.05,
            "{}",
            t.state.p_w
        );
        assert!(t.state.v_w.norm() < 0.02, "{}", t.state.v_w);
        // Hovering in 3 m/s wind: drag 0.2·3 + 0.07·9 = 1.23 N along +x, plus the rotor
        // drag k_rd m g · 3 (0.385 N with the config's 0.01).
        let rd = cfg.drag.rotor_drag_coeff * 1.31 * 9.80665 * 3.0;
        assert!(
            (t.f_drag_w - Vector3::new(1.23 + rd, 0.0, 0.0)).norm() < 0.1,
            "{}",
            t.f_drag_w
        );
    }
}
