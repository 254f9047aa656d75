//! The trajectory generator of the paper's implementation section (`subsec:implementation`)
//! as a state machine: wait armed on the ground, take off, fly to the start of each
//! execution, execute it, fly back and land where the vehicle took off.
//!
//! Executions: circles at a list of constant speeds (constant altitude; a number of laps or
//! a duration at each speed, raised-cosine speed transitions within a tangential
//! acceleration limit), a line between two points with a maximum speed (raised-cosine
//! acceleration, so acceleration is continuous and bounded), hover, and "joystick": a
//! seeded random pilot that keeps picking aggressive velocity targets (up to ~5.5 m/s)
//! towards random points of a flight box and follows them through acceleration and jerk
//! limits, i.e. band-limited random manoeuvres that never leave the box.
//!
//! Horizontal positions in scenarios are `[north, east]` in metres; heights are
//! altitudes above the ground (positive up; NED z = −altitude).

use crate::controller::Reference;
use crate::rng::SimRng;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A scenario's `[trajectory]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Take-off and landing point `[north, east]` [m].
    #[serde(default)]
    pub home: [f64; 2],
    /// Default flight altitude [m above ground].
    #[serde(default = "default_altitude")]
    pub altitude: f64,
    /// Heading held throughout [deg from north, towards east].
    #[serde(default)]
    pub yaw_deg: f64,
    /// Time on the ground, armed, before take-off [s].
    #[serde(default = "default_arm_delay")]
    pub arm_delay: f64,
    /// Climb speed of the take-off [m/s].
    #[serde(default = "default_takeoff_speed")]
    pub takeoff_speed: f64,
    /// Descent speed of the landing [m/s].
    #[serde(default = "default_landing_speed")]
    pub landing_speed: f64,
    /// Speed of the transit flights to each execution's start and back home [m/s].
    #[serde(default = "default_transit_speed")]
    pub transit_speed: f64,
    /// Acceleration limit of take-off, transit and landing [m/s²].
    #[serde(default = "default_transit_accel")]
    pub transit_accel: f64,
    /// What to fly, in order.
    pub execute: Vec<Execution>,
}

fn default_altitude() -> f64 {
    1.5
}
fn default_arm_delay() -> f64 {
    1.0
}
fn default_takeoff_speed() -> f64 {
    0.8
}
fn default_landing_speed() -> f64 {
    0.5
}
fn default_transit_speed() -> f64 {
    1.5
}
fn default_transit_accel() -> f64 {
    1.0
}
fn default_circle_accel() -> f64 {
    1.0
}
fn default_line_accel() -> f64 {
    2.0
}
fn default_joy_speed() -> f64 {
    5.5
}
fn default_joy_vz() -> f64 {
    1.0
}
fn default_joy_accel() -> f64 {
    5.0
}
fn default_joy_jerk() -> f64 {
    25.0
}
fn default_joy_hold() -> f64 {
    1.5
}
fn default_true() -> bool {
    true
}

/// One execution of the trajectory.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Execution {
    /// Circles at a list of constant speeds.
    Circle(CircleSpec),
    /// A straight line between two points.
    Line(LineSpec),
    /// Hover in place.
    Hover(HoverSpec),
    /// Random aggressive manoeuvres in a box.
    Joystick(JoystickSpec),
}

/// `kind = "circle"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CircleSpec {
    /// Centre `[north, east]` [m].
    pub center: [f64; 2],
    /// Radius [m].
    pub radius: f64,
    /// The constant speeds flown in turn [m/s].
    pub speeds: Vec<f64>,
    /// Laps at each speed (give this or `duration`).
    pub laps: Option<f64>,
    /// Seconds at each speed (give this or `laps`).
    pub duration: Option<f64>,
    /// Tangential acceleration limit of the speed changes [m/s²].
    #[serde(default = "default_circle_accel")]
    pub accel: f64,
    /// Where on the circle the execution starts [deg, from north towards east].
    #[serde(default)]
    pub start_angle_deg: f64,
    /// Clockwise seen from above (north → east → south).
    #[serde(default = "default_true")]
    pub clockwise: bool,
    /// Altitude [m]; default the trajectory's.
    pub altitude: Option<f64>,
    /// Vertical oscillation ("heave") about the altitude while circling [m amplitude];
    /// default 0 (constant altitude, the paper's drag identification flight). A heave
    /// varies the thrust at constant speed, which separates rotor drag (∝ thrust) from
    /// the isotropic μ1 term in `whiskerd sysid drag`.
    #[serde(default)]
    pub heave_amplitude: f64,
    /// Period of the heave [s]; default 4.
    #[serde(default = "default_heave_period")]
    pub heave_period: f64,
}

fn default_heave_period() -> f64 {
    4.0
}

/// `kind = "line"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LineSpec {
    /// Start `[north, east]` [m].
    pub from: [f64; 2],
    /// End `[north, east]` [m].
    pub to: [f64; 2],
    /// Maximum speed [m/s].
    pub max_speed: f64,
    /// Acceleration limit [m/s²].
    #[serde(default = "default_line_accel")]
    pub max_accel: f64,
    /// Altitude [m]; default the trajectory's.
    pub altitude: Option<f64>,
}

/// `kind = "hover"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HoverSpec {
    /// Where `[north, east]` [m]; default where the previous phase ended.
    pub position: Option<[f64; 2]>,
    /// How long [s].
    pub duration: f64,
    /// Altitude [m]; default the trajectory's.
    pub altitude: Option<f64>,
}

/// `kind = "joystick"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct JoystickSpec {
    /// How long [s].
    pub duration: f64,
    /// Flight box, north range `[min, max]` [m].
    pub north: [f64; 2],
    /// Flight box, east range `[min, max]` [m].
    pub east: [f64; 2],
    /// Flight box, altitude range `[min, max]` [m].
    pub altitude: [f64; 2],
    /// Peak horizontal speed [m/s].
    #[serde(default = "default_joy_speed")]
    pub max_speed: f64,
    /// Peak vertical speed [m/s].
    #[serde(default = "default_joy_vz")]
    pub max_vertical_speed: f64,
    /// Acceleration limit [m/s²].
    #[serde(default = "default_joy_accel")]
    pub max_accel: f64,
    /// Jerk limit [m/s³] (sets the band limit of the manoeuvres).
    #[serde(default = "default_joy_jerk")]
    pub max_jerk: f64,
    /// Mean time a stick position is held [s].
    #[serde(default = "default_joy_hold")]
    pub mean_hold: f64,
}

fn bad(key: String, message: impl Into<String>) -> Result<(), (String, String)> {
    Err((key, message.into()))
}

fn check_pos(key: String, x: f64) -> Result<(), (String, String)> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        bad(key, format!("must be a finite number > 0, got {x}"))
    }
}

fn check_finite(key: String, xs: &[f64]) -> Result<(), (String, String)> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        bad(key, "must be finite numbers")
    }
}

impl TrajectoryConfig {
    /// Checks the trajectory; the error names the key.
    pub fn validate(&self) -> Result<(), (String, String)> {
        check_finite("trajectory.home".into(), &self.home)?;
        check_pos("trajectory.altitude".into(), self.altitude)?;
        check_finite("trajectory.yaw_deg".into(), &[self.yaw_deg])?;
        if !(self.arm_delay.is_finite() && self.arm_delay >= 0.0) {
            return bad("trajectory.arm_delay".into(), "must be ≥ 0");
        }
        check_pos("trajectory.takeoff_speed".into(), self.takeoff_speed)?;
        check_pos("trajectory.landing_speed".into(), self.landing_speed)?;
        check_pos("trajectory.transit_speed".into(), self.transit_speed)?;
        check_pos("trajectory.transit_accel".into(), self.transit_accel)?;
        if self.execute.is_empty() {
            return bad(
                "trajectory.execute".into(),
                "at least one execution is required",
            );
        }
        for (i, e) in self.execute.iter().enumerate() {
            let k = |f: &str| format!("trajectory.execute[{i}].{f}");
            match e {
                Execution::Circle(c) => {
                    check_finite(k("center"), &c.center)?;
                    check_pos(k("radius"), c.radius)?;
                    check_pos(k("heave_period"), c.heave_period)?;
                    if !(c.heave_amplitude.is_finite() && c.heave_amplitude >= 0.0) {
                        return bad(k("heave_amplitude"), "must be finite and >= 0");
                    }
                    if c.speeds.is_empty() {
                        return bad(k("speeds"), "at least one speed is required");
                    }
                    for (j, s) in c.speeds.iter().enumerate() {
                        check_pos(format!("{}[{j}]", k("speeds")), *s)?;
                        if s * s / c.radius > 15.0 {
                            return bad(
                                format!("{}[{j}]", k("speeds")),
                                format!(
                                    "{s} m/s on a {} m circle needs {:.1} m/s² centripetal acceleration (> 15)",
                                    c.radius,
                                    s * s / c.radius
                                ),
                            );
                        }
                    }
                    match (c.laps, c.duration) {
                        (Some(l), None) => check_pos(k("laps"), l)?,
                        (None, Some(d)) => check_pos(k("duration"), d)?,
                        _ => return bad(k("laps"), "give exactly one of `laps` and `duration`"),
                    }
                    check_pos(k("accel"), c.accel)?;
                    check_finite(k("start_angle_deg"), &[c.start_angle_deg])?;
                    if let Some(a) = c.altitude {
                        check_pos(k("altitude"), a)?;
                    }
                }
                Execution::Line(l) => {
                    check_finite(k("from"), &l.from)?;
                    check_finite(k("to"), &l.to)?;
                    check_pos(k("max_speed"), l.max_speed)?;
                    check_pos(k("max_accel"), l.max_accel)?;
                    if let Some(a) = l.altitude {
                        check_pos(k("altitude"), a)?;
                    }
                }
                Execution::Hover(h) => {
                    if let Some(p) = h.position {
                        check_finite(k("position"), &p)?;
                    }
                    check_pos(k("duration"), h.duration)?;
                    if let Some(a) = h.altitude {
                        check_pos(k("altitude"), a)?;
                    }
                }
                Execution::Joystick(j) => {
                    check_pos(k("duration"), j.duration)?;
                    for (name, r) in [
                        ("north", j.north),
                        ("east", j.east),
                        ("altitude", j.altitude),
                    ] {
                        check_finite(k(name), &r)?;
                        if r[1] <= r[0] {
                            return bad(k(name), "must be [min, max] with max > min");
                        }
                    }
                    if j.altitude[0] <= 0.0 {
                        return bad(k("altitude"), "the box must be above the ground (min > 0)");
                    }
                    check_pos(k("max_speed"), j.max_speed)?;
                    check_pos(k("max_vertical_speed"), j.max_vertical_speed)?;
                    check_pos(k("max_accel"), j.max_accel)?;
                    check_pos(k("max_jerk"), j.max_jerk)?;
                    check_pos(k("mean_hold"), j.mean_hold)?;
                    let size = (j.north[1] - j.north[0]).min(j.east[1] - j.east[0]);
                    if size < 2.0 {
                        return bad(k("north"), "the box must be at least 2 m wide");
                    }
                }
            }
        }
        Ok(())
    }
}

/// The state machine's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// On the ground, motors off (before take-off).
    Idle,
    /// Climbing from home to the flight altitude.
    Takeoff,
    /// Flying to the start of execution `i`.
    Transit(usize),
    /// Executing execution `i`.
    Execute(usize),
    /// Flying back above home.
    Return,
    /// Descending until on the ground.
    Land,
    /// On the ground again, motors off.
    Landed,
}

impl Phase {
    /// A small number for recordings: 0 idle, 1 take-off, 2 transit, 3 execute, 4 return,
    /// 5 land, 6 landed.
    pub fn code(&self) -> u8 {
        match self {
            Phase::Idle => 0,
            Phase::Takeoff => 1,
            Phase::Transit(_) => 2,
            Phase::Execute(_) => 3,
            Phase::Return => 4,
            Phase::Land => 5,
            Phase::Landed => 6,
        }
    }

    /// Whether the motors should run.
    pub fn armed(&self) -> bool {
        !matches!(self, Phase::Idle | Phase::Landed)
    }
}

/// A straight-line move with a raised-cosine speed profile: acceleration is continuous
/// and never exceeds the limit.
#[derive(Debug, Clone)]
pub struct LineProfile {
    from: Vector3<f64>,
    dir: Vector3<f64>,
    v: f64,
    ta: f64,
    tc: f64,
}

impl LineProfile {
    /// From `from` to `to` at up to `vmax` within `amax`.
    pub fn new(from: Vector3<f64>, to: Vector3<f64>, vmax: f64, amax: f64) -> Self {
        let d = (to - from).norm();
        if d < 1e-9 {
            return Self {
                from,
                dir: Vector3::zeros(),
                v: 0.0,
                ta: 0.0,
                tc: 0.0,
            };
        }
        let dir = (to - from) / d;
        let mut v = vmax;
        // Peak acceleration of the ramp is v π / (2 ta) = amax; ramp distance v ta / 2.
        let mut ta = std::f64::consts::PI * v / (2.0 * amax);
        if v * ta > d {
            v = (2.0 * amax * d / std::f64::consts::PI).sqrt();
            ta = std::f64::consts::PI * v / (2.0 * amax);
        }
        let tc = ((d - v * ta) / v).max(0.0);
        Self {
            from,
            dir,
            v,
            ta,
            tc,
        }
    }

    /// Total duration [s].
    pub fn duration(&self) -> f64 {
        2.0 * self.ta + self.tc
    }

    /// (position, velocity, acceleration) at time `t` since the start.
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        use std::f64::consts::PI;
        let (v, ta, tc) = (self.v, self.ta, self.tc);
        if v == 0.0 {
            return (self.from, Vector3::zeros(), Vector3::zeros());
        }
        let t = t.clamp(0.0, self.duration());
        let amp = v * PI / (2.0 * ta);
        let (s, sd, sdd) = if t < ta {
            let x = PI * t / ta;
            (
                0.5 * v * (t - ta / PI * x.sin()),
                0.5 * v * (1.0 - x.cos()),
                amp * x.sin(),
            )
        } else if t < ta + tc {
            (0.5 * v * ta + v * (t - ta), v, 0.0)
        } else {
            let tt = t - ta - tc;
            let x = PI * tt / ta;
            (
                0.5 * v * ta + v * tc + 0.5 * v * (tt + ta / PI * x.sin()),
                0.5 * v * (1.0 + x.cos()),
                -amp * x.sin(),
            )
        };
        (self.from + self.dir * s, self.dir * sd, self.dir * sdd)
    }
}

#[derive(Debug, Clone)]
struct CircleRun {
    center: Vector3<f64>,
    radius: f64,
    sign: f64,
    phi0: f64,
    speeds: Vec<f64>,
    laps: Option<f64>,
    duration: Option<f64>,
    accel: f64,
    /// Arc length flown [m].
    s: f64,
    /// Current speed [m/s].
    v: f64,
    /// Current tangential acceleration [m/s²].
    a: f64,
    /// Index of the speed being flown or ramped to; speeds.len() = final stop.
    idx: usize,
    ramp: Option<(f64, f64, f64)>, // (v0, v1, elapsed)
    held: f64,                     // time (or distance) held at idx
    /// Heave amplitude [m] and angular frequency [rad/s].
    heave: (f64, f64),
    /// Time since the execution began [s].
    t: f64,
}

impl CircleRun {
    fn point(center: Vector3<f64>, radius: f64, angle: f64) -> Vector3<f64> {
        center + Vector3::new(angle.cos(), angle.sin(), 0.0) * radius
    }

    fn reference(&self, yaw: f64) -> Reference {
        let phi = self.phi0 + self.sign * self.s / self.radius;
        let radial = Vector3::new(phi.cos(), phi.sin(), 0.0);
        let tangent = Vector3::new(-phi.sin(), phi.cos(), 0.0) * self.sign;
        // Heave: altitude + A sin(w t), i.e. NED z − A sin(w t); it fades in and out
        // with the speed ramps only through being zero at t = 0 (A sin starts at 0).
        let (amp, w) = self.heave;
        let up = Vector3::new(0.0, 0.0, -1.0);
        let (sn, cs) = (w * self.t).sin_cos();
        let heave_p = up * (amp * sn);
        let heave_v = up * (amp * w * cs);
        let heave_a = up * (-amp * w * w * sn);
        Reference {
            p_w: self.center + radial * self.radius + heave_p,
            v_w: tangent * self.v + heave_v,
            a_w: tangent * self.a - radial * (self.v * self.v / self.radius) + heave_a,
            yaw,
            yaw_rate: 0.0,
        }
    }

    /// Advances; returns true when finished (stopped after the last speed).
    fn step(&mut self, dt: f64) -> bool {
        use std::f64::consts::PI;
        let v_prev = self.v;
        self.t += dt;
        if self.ramp.is_none() {
            let target = self.speeds.get(self.idx).copied().unwrap_or(0.0);
            if (target - self.v).abs() > 1e-12 {
                self.ramp = Some((self.v, target, 0.0));
            }
        }
        if let Some((v0, v1, el)) = self.ramp {
            let ta = PI * (v1 - v0).abs() / (2.0 * self.accel);
            let el = el + dt;
            if el >= ta {
                self.v = v1;
                self.a = 0.0;
                self.ramp = None;
                self.held = 0.0;
            } else {
                let x = PI * el / ta;
                self.v = v0 + (v1 - v0) * 0.5 * (1.0 - x.cos());
                self.a = (v1 - v0) * PI / (2.0 * ta) * x.sin();
                self.ramp = Some((v0, v1, el));
            }
        } else {
            self.a = 0.0;
            if self.idx >= self.speeds.len() {
                // Stopped; with a heave, finish at its next zero crossing (no jump in the
                // reference to the next segment).
                let (amp, w) = self.heave;
                let period = 2.0 * PI / w;
                return amp == 0.0 || (self.t % period) < dt || (self.t % (0.5 * period)) < dt;
            }
            self.held += match (self.laps, self.duration) {
                (Some(_), _) => self.v * dt,
                _ => dt,
            };
            let goal = match (self.laps, self.duration) {
                (Some(l), _) => l * 2.0 * PI * self.radius,
                (_, Some(d)) => d,
                _ => 0.0,
            };
            if self.held >= goal {
                self.idx += 1;
            }
        }
        self.s += 0.5 * (v_prev + self.v) * dt;
        false
    }
}

#[derive(Debug, Clone)]
struct JoystickRun {
    spec: JoystickSpec,
    rng: SimRng,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    p: Vector3<f64>,
    v: Vector3<f64>,
    a: Vector3<f64>,
    v_target: Vector3<f64>,
    hold_left: f64,
    elapsed: f64,
}

impl JoystickRun {
    fn new(spec: &JoystickSpec, rng: SimRng) -> Self {
        // NED box: z = −altitude.
        let lo = Vector3::new(spec.north[0], spec.east[0], -spec.altitude[1]);
        let hi = Vector3::new(spec.north[1], spec.east[1], -spec.altitude[0]);
        Self {
            spec: spec.clone(),
            rng,
            lo,
            hi,
            p: (lo + hi) * 0.5,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            v_target: Vector3::zeros(),
            hold_left: 0.0,
            elapsed: 0.0,
        }
    }

    fn start(spec: &JoystickSpec) -> Vector3<f64> {
        Vector3::new(
            0.5 * (spec.north[0] + spec.north[1]),
            0.5 * (spec.east[0] + spec.east[1]),
            -0.5 * (spec.altitude[0] + spec.altitude[1]),
        )
    }

    fn pick_target(&mut self) {
        let s = &self.spec;
        // Aim at a random point of the inner box; pick an aggressive speed.
        let margin = 0.2;
        let pick = |rng: &mut SimRng, lo: f64, hi: f64| {
            let w = hi - lo;
            rng.uniform_in(lo + margin * w, hi - margin * w)
        };
        let goal = Vector3::new(
            pick(&mut self.rng, self.lo.x, self.hi.x),
            pick(&mut self.rng, self.lo.y, self.hi.y),
            pick(&mut self.rng, self.lo.z, self.hi.z),
        );
        let d = goal - self.p;
        let dh = Vector3::new(d.x, d.y, 0.0);
        // About a quarter of the stick deflections are full ones.
        let speed = s.max_speed * self.rng.uniform_in(0.3, 1.2).min(1.0);
        let vh = if dh.norm() > 1e-6 {
            dh.normalize() * speed
        } else {
            Vector3::zeros()
        };
        let vz = (d.z * 1.0).clamp(-s.max_vertical_speed, s.max_vertical_speed);
        self.v_target = Vector3::new(vh.x, vh.y, vz);
        // Exponentially distributed hold time, at least 0.3 s.
        self.hold_left = 0.3 - s.mean_hold * (1.0 - self.rng.uniform()).ln();
    }

    /// Whether the current velocity would carry the reference out of the box before it can
    /// stop.
    fn heading_out(&self) -> bool {
        let amax = self.spec.max_accel * 0.8;
        for k in 0..3 {
            let v = self.v[k];
            let stop = v * v / (2.0 * amax) + 0.3 * v.abs() + 0.2;
            if (v > 0.0 && self.p[k] + stop > self.hi[k])
                || (v < 0.0 && self.p[k] - stop < self.lo[k])
            {
                return true;
            }
        }
        false
    }

    fn step(&mut self, dt: f64, yaw: f64) -> (Reference, bool) {
        self.elapsed += dt;
        let finishing = self.elapsed >= self.spec.duration;
        self.hold_left -= dt;
        if finishing {
            self.v_target = Vector3::zeros();
        } else if self.hold_left <= 0.0 || (self.heading_out() && self.v_target.dot(&self.v) > 0.0)
        {
            self.pick_target();
        }
        // Velocity follows the stick through acceleration and jerk limits.
        let k = 2.5;
        let mut a_des = (self.v_target - self.v) * k;
        if a_des.norm() > self.spec.max_accel {
            a_des *= self.spec.max_accel / a_des.norm();
        }
        let mut da = a_des - self.a;
        let jmax = self.spec.max_jerk * dt;
        if da.norm() > jmax {
            da *= jmax / da.norm();
        }
        self.a += da;
        self.v += self.a * dt;
        self.p += self.v * dt;
        for k in 0..3 {
            if self.p[k] > self.hi[k] {
                self.p[k] = self.hi[k];
                self.v[k] = self.v[k].min(0.0);
                self.a[k] = self.a[k].min(0.0);
            }
            if self.p[k] < self.lo[k] {
                self.p[k] = self.lo[k];
                self.v[k] = self.v[k].max(0.0);
                self.a[k] = self.a[k].max(0.0);
            }
        }
        let done = finishing && self.v.norm() < 0.02 && self.a.norm() < 0.05;
        (
            Reference {
                p_w: self.p,
                v_w: self.v,
                a_w: self.a,
                yaw,
                yaw_rate: 0.0,
            },
            done,
        )
    }
}

#[derive(Debug, Clone)]
enum Segment {
    Hold,
    Line(LineProfile, f64),
    Timed(f64),
    Circle(Box<CircleRun>),
    Joystick(Box<JoystickRun>),
}

/// The trajectory state machine.
#[derive(Debug, Clone)]
pub struct TrajectoryGenerator {
    cfg: TrajectoryConfig,
    seed: u64,
    phase: Phase,
    segment: Segment,
    reference: Reference,
    t: f64,
    yaw: f64,
    ground_time: f64,
}

const LAND_DEPTH: f64 = 0.3;

impl TrajectoryGenerator {
    /// A generator for `cfg`; `seed` drives the joystick pilot.
    pub fn new(cfg: &TrajectoryConfig, seed: u64) -> Self {
        let yaw = cfg.yaw_deg.to_radians();
        Self {
            cfg: cfg.clone(),
            seed,
            phase: Phase::Idle,
            segment: Segment::Hold,
            reference: Reference {
                p_w: Vector3::new(cfg.home[0], cfg.home[1], 0.0),
                yaw,
                ..Reference::default()
            },
            t: 0.0,
            yaw,
            ground_time: 0.0,
        }
    }

    /// Where the vehicle starts: home, on the ground (NED z = 0).
    pub fn home_w(&self) -> Vector3<f64> {
        Vector3::new(self.cfg.home[0], self.cfg.home[1], 0.0)
    }

    /// The heading held [rad].
    pub fn yaw(&self) -> f64 {
        self.yaw
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The current reference.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    fn cruise(&self) -> Vector3<f64> {
        Vector3::new(self.cfg.home[0], self.cfg.home[1], -self.cfg.altitude)
    }

    fn alt(&self, a: Option<f64>) -> f64 {
        -a.unwrap_or(self.cfg.altitude)
    }

    fn start_of(&self, i: usize) -> Vector3<f64> {
        match &self.cfg.execute[i] {
            Execution::Circle(c) => {
                let center = Vector3::new(c.center[0], c.center[1], self.alt(c.altitude));
                CircleRun::point(center, c.radius, c.start_angle_deg.to_radians())
            }
            Execution::Line(l) => Vector3::new(l.from[0], l.from[1], self.alt(l.altitude)),
            Execution::Hover(h) => {
                let p = h
                    .position
                    .map(|p| Vector3::new(p[0], p[1], 0.0))
                    .unwrap_or(self.reference.p_w);
                Vector3::new(p.x, p.y, self.alt(h.altitude))
            }
            Execution::Joystick(j) => JoystickRun::start(j),
        }
    }

    fn transit(&mut self, to: Vector3<f64>) -> Segment {
        let l = LineProfile::new(
            self.reference.p_w,
            to,
            self.cfg.transit_speed,
            self.cfg.transit_accel,
        );
        Segment::Line(l, 0.0)
    }

    fn begin_execution(&mut self, i: usize) {
        let start = self.start_of(i);
        self.reference.p_w = start;
        self.reference.v_w = Vector3::zeros();
        self.reference.a_w = Vector3::zeros();
        self.segment = match &self.cfg.execute[i] {
            Execution::Circle(c) => {
                let center = Vector3::new(c.center[0], c.center[1], self.alt(c.altitude));
                Segment::Circle(Box::new(CircleRun {
                    center,
                    radius: c.radius,
                    sign: if c.clockwise { 1.0 } else { -1.0 },
                    phi0: c.start_angle_deg.to_radians(),
                    speeds: c.speeds.clone(),
                    laps: c.laps,
                    duration: c.duration,
                    accel: c.accel,
                    s: 0.0,
                    v: 0.0,
                    a: 0.0,
                    idx: 0,
                    ramp: None,
                    held: 0.0,
                    heave: (
                        c.heave_amplitude,
                        2.0 * std::f64::consts::PI / c.heave_period,
                    ),
                    t: 0.0,
                }))
            }
            Execution::Line(l) => {
                let to = Vector3::new(l.to[0], l.to[1], self.alt(l.altitude));
                Segment::Line(LineProfile::new(start, to, l.max_speed, l.max_accel), 0.0)
            }
            Execution::Hover(h) => Segment::Timed(h.duration),
            Execution::Joystick(j) => {
                let rng = SimRng::stream(self.seed, &format!("joystick{i}"));
                Segment::Joystick(Box::new(JoystickRun::new(j, rng)))
            }
        };
        self.phase = Phase::Execute(i);
    }

    fn after_takeoff_or_execution(&mut self, next: usize) {
        if next < self.cfg.execute.len() {
            let start = self.start_of(next);
            if (start - self.reference.p_w).norm() > 0.01 {
                self.phase = Phase::Transit(next);
                self.segment = self.transit(start);
            } else {
                self.begin_execution(next);
            }
        } else {
            self.phase = Phase::Return;
            let home = self.cruise();
            self.segment = self.transit(home);
        }
    }

    /// Advances by `dt`; `on_ground` tells whether the vehicle rests on the ground (for
    /// landing detection). Returns the new reference.
    pub fn step(&mut self, dt: f64, on_ground: bool) -> Reference {
        self.t += dt;
        let mut finished = false;
        let yaw = self.yaw;
        match &mut self.segment {
            Segment::Hold => {}
            Segment::Timed(left) => {
                *left -= dt;
                self.reference.v_w = Vector3::zeros();
                self.reference.a_w = Vector3::zeros();
                finished = *left <= 0.0;
            }
            Segment::Line(l, el) => {
                *el += dt;
                let (p, v, a) = l.sample(*el);
                self.reference.p_w = p;
                self.reference.v_w = v;
                self.reference.a_w = a;
                finished = *el >= l.duration();
            }
            Segment::Circle(c) => {
                finished = c.step(dt);
                self.reference = c.reference(yaw);
            }
            Segment::Joystick(j) => {
                let (r, done) = j.step(dt, yaw);
                self.reference = r;
                finished = done;
            }
        }
        match self.phase {
            Phase::Idle if self.t >= self.cfg.arm_delay => {
                self.phase = Phase::Takeoff;
                let to = self.cruise();
                let l = LineProfile::new(
                    self.reference.p_w,
                    to,
                    self.cfg.takeoff_speed,
                    self.cfg.transit_accel,
                );
                self.segment = Segment::Line(l, 0.0);
            }
            Phase::Takeoff if finished => self.after_takeoff_or_execution(0),
            Phase::Transit(i) if finished => self.begin_execution(i),
            Phase::Execute(i) if finished => self.after_takeoff_or_execution(i + 1),
            Phase::Return if finished => {
                self.phase = Phase::Land;
                let to = Vector3::new(self.cfg.home[0], self.cfg.home[1], LAND_DEPTH);
                let l = LineProfile::new(
                    self.reference.p_w,
                    to,
                    self.cfg.landing_speed,
                    self.cfg.transit_accel,
                );
                self.segment = Segment::Line(l, 0.0);
                self.ground_time = 0.0;
            }
            Phase::Land => {
                if on_ground && self.reference.p_w.z > -0.05 {
                    self.ground_time += dt;
                } else {
                    self.ground_time = 0.0;
                }
                if self.ground_time > 0.5 {
                    self.phase = Phase::Landed;
                    self.segment = Segment::Hold;
                }
            }
            _ => {}
        }
        self.reference
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_profile_respects_limits_and_arrives() {
        let from = Vector3::new(0.0, 0.0, -1.5);
        let to = Vector3::new(16.0, 12.0, -1.5);
        let l = LineProfile::new(from, to, 4.0, 2.0);
        let dt = 1e-3;
        let n = (l.duration() / dt).ceil() as usize;
        let (mut vmax, mut amax) = (0.0f64, 0.0f64);
        let mut prev_v = Vector3::zeros();
        for k in 0..=n {
            let (_, v, a) = l.sample(k as f64 * dt);
            vmax = vmax.max(v.norm());
            amax = amax.max(a.norm());
            // Acceleration is the derivative of velocity (checks the closed form).
            if k > 0 {
                let fd = (v - prev_v) / dt;
                assert!((fd - a).norm() < 0.01, "k {k}");
            }
            prev_v = v;
        }
        assert!((vmax - 4.0).abs() < 1e-6);
        assert!(amax <= 2.0 + 1e-9);
        let (p, v, _) = l.sample(l.duration());
        assert!((p - to).norm() < 1e-9 && v.norm() < 1e-9);
        // A short line never reaches the speed limit but still respects the acceleration.
        let s = LineProfile::new(from, from + Vector3::new(0.5, 0.0, 0.0), 4.0, 2.0);
        let (p, _, _) = s.sample(s.duration());
        assert!((p - from - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-9);
        assert!((0..100).all(|k| s.sample(k as f64 * s.duration() / 100.0).2.norm() <= 2.0 + 1e-9));
    }

    fn simple(exec: Vec<Execution>) -> TrajectoryConfig {
        TrajectoryConfig {
            home: [0.0, 0.0],
            altitude: 1.5,
            yaw_deg: 0.0,
            arm_delay: 1.0,
            takeoff_speed: 0.8,
            landing_speed: 0.5,
            transit_speed: 1.5,
            transit_accel: 1.0,
            execute: exec,
        }
    }

    #[test]
    fn state_machine_visits_every_phase_and_lands_home() {
        let cfg = simple(vec![
            Execution::Hover(HoverSpec {
                position: Some([2.0, 1.0]),
                duration: 2.0,
                altitude: None,
            }),
            Execution::Circle(CircleSpec {
                center: [0.0, 0.0],
                radius: 2.0,
                speeds: vec![1.0, 2.0],
                laps: Some(1.0),
                duration: None,
                accel: 1.0,
                start_angle_deg: 0.0,
                clockwise: true,
                altitude: None,
                heave_amplitude: 0.0,
                heave_period: 4.0,
            }),
        ]);
        cfg.validate().unwrap();
        let mut g = TrajectoryGenerator::new(&cfg, 1);
        let dt = 0.01;
        let mut seen = Vec::new();
        let mut t = 0.0;
        let mut circle_speed_max = 0.0f64;
        while g.phase() != Phase::Landed && t < 200.0 {
            // Pretend a perfect vehicle: on the ground when the reference is at/below it.
            let on_ground = g.reference().p_w.z >= 0.0;
            let r = g.step(dt, on_ground);
            if seen.last() != Some(&g.phase()) {
                seen.push(g.phase());
            }
            if g.phase() == Phase::Execute(1) {
                circle_speed_max = circle_speed_max.max(r.v_w.norm());
                let radial = (r.p_w - Vector3::new(0.0, 0.0, -1.5)).norm();
                assert!((radial - 2.0).abs() < 1e-9);
            }
            t += dt;
        }
        assert_eq!(
            seen,
            vec![
                Phase::Idle,
                Phase::Takeoff,
                Phase::Transit(0),
                Phase::Execute(0),
                Phase::Transit(1),
                Phase::Execute(1),
                Phase::Return,
                Phase::Land,
                Phase::Landed
            ]
        );
        assert!((circle_speed_max - 2.0).abs() < 1e-9);
        let p = g.reference().p_w;
        assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9);
    }

    #[test]
    fn joystick_is_aggressive_bounded_and_seeded() {
        let spec = JoystickSpec {
            duration: 120.0,
            north: [-7.0, 7.0],
            east: [-5.0, 5.0],
            altitude: [1.0, 2.5],
            max_speed: 5.5,
            max_vertical_speed: 1.0,
            max_accel: 5.0,
            max_jerk: 25.0,
            mean_hold: 1.5,
        };
        let run = |seed: u64| {
            let mut j = JoystickRun::new(&spec, SimRng::stream(seed, "joystick0"));
            let mut vmax = 0.0f64;
            let mut amax = 0.0f64;
            let mut trace = Vec::new();
            let mut t = 0.0;
            loop {
                let (r, done) = j.step(0.01, 0.0);
                vmax = vmax.max(r.v_w.norm());
                amax = amax.max(r.a_w.norm());
                assert!(r.p_w.x >= -7.0 && r.p_w.x <= 7.0 && r.p_w.y >= -5.0 && r.p_w.y <= 5.0);
                assert!(r.p_w.z >= -2.5 && r.p_w.z <= -1.0);
                trace.push(r.p_w.x);
                t += 0.01;
                if done || t > 130.0 {
                    break;
                }
            }
            (vmax, amax, trace)
        };
        let (vmax, amax, a) = run(5);
        assert!(vmax > 5.0 && vmax < 5.8, "peak speed {vmax}");
        assert!(amax <= 5.0 + 1e-9);
        let (_, _, b) = run(5);
        let (_, _, c) = run(6);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
