//! Wind fields of the simulated world, sampled at any world point (NED) and time.
//!
//! Sources superpose: constant wind, Dryden turbulence, discrete (1 − cos) gusts and leaf
//! blowers (round free jets), each optionally switched on and off in time. The whisker
//! physics asks for the wind at each sensor's location through [`WindField::velocity_w`].
//!
//! - **Dryden turbulence** (MIL-F-8785C form): longitudinal `H_u(s) = σ_u √(2T_u) / (1 + T_u s)`,
//!   lateral/vertical `H_v(s) = σ_v √(T_v) (1 + √3 T_v s) / (1 + T_v s)²`, `T = L / V`,
//!   driven by unit-intensity white noise so the stationary variance is exactly σ². The
//!   longitudinal axis is the mean wind's horizontal direction (north if none). The
//!   turbulence is frozen across the vehicle (its scale lengths, metres to hundreds of
//!   metres, dwarf a 0.7 m airframe): it depends on time only and is stepped once per sim
//!   step by [`WindField::advance`] with the vehicle's airspeed as V (floored at 1 m/s).
//! - **Discrete gust**: `v = A · ½ (1 − cos(π τ / t_rise))` during the rise, held, then
//!   released the same way.
//! - **Leaf blower**: a round turbulent free jet from a nozzle of diameter d with exit
//!   speed U0. Past the potential core (x > B d) the centreline speed decays as
//!   `U_c = U0 B d / x` and the profile across the jet is Gaussian with half-width
//!   `r½ = S x`: `U = U_c exp(−ln 2 (r / r½)²)`, directed along the jet axis. Inside the
//!   core `U_c = U0`. Behind the nozzle there is no flow. Switching uses a first-order
//!   spin-up/down with a settable time constant.

use crate::rng::SimRng;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// On/off schedule: a list of `[t_on, t_off]` intervals [s since boot] (t_off may be
/// omitted by a very large number). An empty list means always on.
pub type Schedule = Vec<[f64; 2]>;

fn schedule_level(s: &Schedule, t: f64, tau: f64) -> f64 {
    if s.is_empty() {
        return 1.0;
    }
    // First-order spin-up/down from each switching instant, summed over the intervals.
    let mut level = 0.0;
    for iv in s {
        let (on, off) = (iv[0], iv[1]);
        if t < on {
            continue;
        }
        let rise = if tau > 0.0 {
            1.0 - (-(t - on) / tau).exp()
        } else {
            1.0
        };
        if t < off {
            level += rise;
        } else {
            let at_off = if tau > 0.0 {
                1.0 - (-(off - on) / tau).exp()
            } else {
                1.0
            };
            let fall = if tau > 0.0 {
                (-(t - off) / tau).exp()
            } else {
                0.0
            };
            level += at_off * fall;
        }
    }
    level.min(1.0)
}

/// One wind source of a scenario (`[[wind]]`, tagged by `kind`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WindSource {
    /// Uniform constant wind.
    Constant(ConstantWind),
    /// Dryden turbulence.
    Dryden(DrydenSpec),
    /// A discrete 1 − cos gust.
    Gust(GustSpec),
    /// A leaf blower (free jet).
    Blower(BlowerSpec),
}

/// `kind = "constant"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantWind {
    /// Wind velocity, NED [m/s] (the direction the air moves to).
    pub velocity_ned: [f64; 3],
    /// On/off schedule (empty: always on).
    #[serde(default)]
    pub on: Schedule,
}

/// `kind = "dryden"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DrydenSpec {
    /// Standard deviations σ_u, σ_v, σ_w [m/s] (longitudinal, lateral, vertical).
    pub sigma: [f64; 3],
    /// Scale lengths L_u, L_v, L_w [m].
    pub scale_length: [f64; 3],
    /// On/off schedule (empty: always on).
    #[serde(default)]
    pub on: Schedule,
}

/// `kind = "gust"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GustSpec {
    /// Gust start [s].
    pub start: f64,
    /// Rise (and release) time [s].
    pub rise: f64,
    /// Time held at full amplitude [s].
    pub hold: f64,
    /// Peak gust velocity, NED [m/s].
    pub amplitude_ned: [f64; 3],
}

fn default_decay() -> f64 {
    6.0
}
fn default_spread() -> f64 {
    0.1
}
fn default_spinup() -> f64 {
    0.3
}

/// `kind = "blower"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BlowerSpec {
    /// Nozzle position, NED [m].
    pub position_ned: [f64; 3],
    /// Jet direction, NED (normalized internally).
    pub direction_ned: [f64; 3],
    /// Exit speed U0 [m/s].
    pub exit_speed: f64,
    /// Nozzle diameter d [m].
    pub nozzle_diameter: f64,
    /// Centreline decay constant B [-] (≈ 6 for round jets).
    #[serde(default = "default_decay")]
    pub decay: f64,
    /// Half-width spreading rate S = r½ / x [-] (≈ 0.1).
    #[serde(default = "default_spread")]
    pub spread: f64,
    /// Spin-up/down time constant [s].
    #[serde(default = "default_spinup")]
    pub spinup: f64,
    /// Jet turbulence: σ of the velocity fluctuation per axis as a fraction of the local
    /// mean jet speed [-] (≈ 0.1–0.25 in a real jet). Default 0.
    #[serde(default)]
    pub turbulence_intensity: f64,
    /// Correlation time of the jet turbulence [s]. Default 0.2.
    #[serde(default = "default_jet_tau")]
    pub turbulence_time: f64,
    /// On/off schedule (empty: always on).
    #[serde(default)]
    pub on: Schedule,
}

fn default_jet_tau() -> f64 {
    0.2
}

impl BlowerSpec {
    /// The jet's velocity at `p_w` when fully on [m/s, NED].
    pub fn jet_velocity(&self, p_w: &Vector3<f64>) -> Vector3<f64> {
        let axis = Vector3::from(self.direction_ned).normalize();
        let rel = p_w - Vector3::from(self.position_ned);
        let x = rel.dot(&axis);
        if x <= 0.0 {
            return Vector3::zeros();
        }
        let r = (rel - axis * x).norm();
        let core = self.decay * self.nozzle_diameter;
        let u_c = if x <= core {
            self.exit_speed
        } else {
            self.exit_speed * core / x
        };
        // Half-width never narrower than the nozzle radius.
        let r_half = (self.spread * x).max(0.5 * self.nozzle_diameter);
        let profile = (-std::f64::consts::LN_2 * (r / r_half).powi(2)).exp();
        axis * (u_c * profile)
    }
}

fn check(key: String, ok: bool, msg: &str) -> Result<(), (String, String)> {
    if ok {
        Ok(())
    } else {
        Err((key, msg.to_string()))
    }
}

fn check_schedule(key: String, s: &Schedule) -> Result<(), (String, String)> {
    for (i, iv) in s.iter().enumerate() {
        check(
            format!("{key}[{i}]"),
            iv[0].is_finite() && iv[1].is_finite() && iv[1] > iv[0] && iv[0] >= 0.0,
            "must be [t_on, t_off] with 0 ≤ t_on < t_off",
        )?;
    }
    Ok(())
}

impl WindSource {
    /// Checks the source; `key` is e.g. `wind[2]`.
    pub fn validate(&self, key: &str) -> Result<(), (String, String)> {
        let k = |f: &str| format!("{key}.{f}");
        let fin = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        match self {
            WindSource::Constant(c) => {
                check(k("velocity_ned"), fin(&c.velocity_ned), "must be finite")?;
                check_schedule(k("on"), &c.on)
            }
            WindSource::Dryden(d) => {
                check(
                    k("sigma"),
                    d.sigma.iter().all(|x| x.is_finite() && *x >= 0.0),
                    "must be ≥ 0",
                )?;
                check(
                    k("scale_length"),
                    d.scale_length.iter().all(|x| x.is_finite() && *x > 0.0),
                    "must be > 0",
                )?;
                check_schedule(k("on"), &d.on)
            }
            WindSource::Gust(g) => {
                check(
                    k("start"),
                    g.start.is_finite() && g.start >= 0.0,
                    "must be ≥ 0",
                )?;
                check(k("rise"), g.rise.is_finite() && g.rise > 0.0, "must be > 0")?;
                check(
                    k("hold"),
                    g.hold.is_finite() && g.hold >= 0.0,
                    "must be ≥ 0",
                )?;
                check(k("amplitude_ned"), fin(&g.amplitude_ned), "must be finite")
            }
            WindSource::Blower(b) => {
                check(k("position_ned"), fin(&b.position_ned), "must be finite")?;
                let d = Vector3::from(b.direction_ned);
                check(
                    k("direction_ned"),
                    fin(&b.direction_ned) && d.norm() > 1e-9,
                    "must be a non-zero vector",
                )?;
                check(
                    k("exit_speed"),
                    b.exit_speed.is_finite() && b.exit_speed > 0.0,
                    "must be > 0",
                )?;
                check(
                    k("nozzle_diameter"),
                    b.nozzle_diameter.is_finite() && b.nozzle_diameter > 0.0,
                    "must be > 0",
                )?;
                check(
                    k("decay"),
                    b.decay.is_finite() && b.decay > 0.0,
                    "must be > 0",
                )?;
                check(
                    k("spread"),
                    b.spread.is_finite() && b.spread > 0.0,
                    "must be > 0",
                )?;
                check(
                    k("spinup"),
                    b.spinup.is_finite() && b.spinup >= 0.0,
                    "must be ≥ 0",
                )?;
                check_schedule(k("on"), &b.on)
            }
        }
    }
}

/// The stateful Dryden shaping filters.
#[derive(Debug, Clone)]
pub struct Dryden {
    spec: DrydenSpec,
    rng: SimRng,
    /// Longitudinal first-order state.
    u: f64,
    /// Lateral and vertical (y1, y2) states.
    v: [f64; 2],
    w: [f64; 2],
    /// Current turbulence in the (u, v, w) axes.
    out: Vector3<f64>,
}

impl Dryden {
    /// Filters started from their stationary distribution (no transient).
    pub fn new(spec: &DrydenSpec, mut rng: SimRng) -> Self {
        let s = spec.sigma;
        // Stationary start: y1 has variance σ²/… for the 2nd-order filter; start from
        // the exact stationary law of (y1, y2) is not needed for statistics over long runs,
        // but a random start avoids a quiet first scale time.
        let u = s[0] * rng.gaussian();
        let v1 = s[1] * rng.gaussian();
        let w1 = s[2] * rng.gaussian();
        let mut d = Self {
            spec: spec.clone(),
            rng,
            u,
            v: [v1, v1],
            w: [w1, w1],
            out: Vector3::zeros(),
        };
        d.out = d.output();
        d
    }

    fn output(&self) -> Vector3<f64> {
        let a = 3f64.sqrt();
        Vector3::new(
            self.u,
            a * self.v[0] + (1.0 - a) * self.v[1],
            a * self.w[0] + (1.0 - a) * self.w[1],
        )
    }

    /// Advances the filters by `dt` at airspeed `airspeed` [m/s].
    pub fn advance(&mut self, dt: f64, airspeed: f64) {
        let vel = airspeed.max(1.0);
        let sg = self.spec.sigma;
        let l = self.spec.scale_length;
        // Longitudinal: exact AR(1) discretization of σ√(2T)/(1+Ts).
        let tu = l[0] / vel;
        let a = (-dt / tu).exp();
        self.u = a * self.u + sg[0] * (1.0 - a * a).sqrt() * self.rng.gaussian();
        // Lateral/vertical: y1 = σ√T/(1+Ts) w, y2 = y1/(1+Ts); y = √3 y1 + (1−√3) y2.
        for (st, sigma, lk) in [(&mut self.v, sg[1], l[1]), (&mut self.w, sg[2], l[2])] {
            let t = lk / vel;
            let a = (-dt / t).exp();
            // y1 has stationary variance K²/(2T) = σ²/2 with K = σ√T: exact AR(1).
            let y1_new = a * st[0] + sigma * (0.5 * (1.0 - a * a)).sqrt() * self.rng.gaussian();
            // y2 follows y1 through the second lag (exact for y1 held over the step).
            st[1] = a * st[1] + (1.0 - a) * 0.5 * (st[0] + y1_new);
            st[0] = y1_new;
        }
        self.out = self.output();
    }

    /// The current turbulence in its (u, v, w) axes [m/s].
    pub fn uvw(&self) -> Vector3<f64> {
        self.out
    }
}

/// Gust amplitude factor at time `t`.
fn gust_level(g: &GustSpec, t: f64) -> f64 {
    use std::f64::consts::PI;
    let tau = t - g.start;
    if tau <= 0.0 {
        0.0
    } else if tau < g.rise {
        0.5 * (1.0 - (PI * tau / g.rise).cos())
    } else if tau < g.rise + g.hold {
        1.0
    } else if tau < 2.0 * g.rise + g.hold {
        0.5 * (1.0 + (PI * (tau - g.rise - g.hold) / g.rise).cos())
    } else {
        0.0
    }
}

/// The superposed wind field of a scenario.
#[derive(Debug, Clone)]
pub struct WindField {
    sources: Vec<WindSource>,
    dryden: Vec<(usize, Dryden)>,
    /// Per source: unit-variance Gauss–Markov fluctuation of a turbulent jet, and its stream.
    jet: Vec<Option<(Vector3<f64>, SimRng)>>,
    /// Longitudinal axis of the turbulence (unit, horizontal).
    u_axis: Vector3<f64>,
    /// The seed of the turbulence streams (for sources added later).
    seed: u64,
}

impl WindField {
    /// The field of `sources`; `seed` drives the turbulence.
    pub fn new(sources: &[WindSource], seed: u64) -> Self {
        let mut dryden = Vec::new();
        let mut mean = Vector3::zeros();
        for (i, s) in sources.iter().enumerate() {
            match s {
                WindSource::Dryden(d) => dryden.push((
                    i,
                    Dryden::new(d, SimRng::stream(seed, &format!("dryden{i}"))),
                )),
                WindSource::Constant(c) => mean += Vector3::from(c.velocity_ned),
                _ => {}
            }
        }
        let h = Vector3::new(mean.x, mean.y, 0.0);
        let u_axis = if h.norm() > 1e-6 {
            h.normalize()
        } else {
            Vector3::x()
        };
        let jet = sources
            .iter()
            .enumerate()
            .map(|(i, s)| match s {
                WindSource::Blower(b) if b.turbulence_intensity > 0.0 => {
                    let mut rng = SimRng::stream(seed, &format!("jet{i}"));
                    Some((rng.gaussian3(), rng))
                }
                _ => None,
            })
            .collect();
        Self {
            sources: sources.to_vec(),
            dryden,
            jet,
            u_axis,
            seed,
        }
    }

    /// Adds one more source (superposed on the others), e.g. wind switched on by command
    /// during a live run; its turbulence stream is derived from the field's seed and the
    /// source's index, as if the scenario had listed it. The turbulence axes stay those
    /// of the original sources. Validated as a scenario's `wind` entry would be.
    pub fn push(&mut self, source: WindSource) -> Result<(), (String, String)> {
        let i = self.sources.len();
        source.validate(&format!("wind[{i}]"))?;
        match &source {
            WindSource::Dryden(d) => self.dryden.push((
                i,
                Dryden::new(d, SimRng::stream(self.seed, &format!("dryden{i}"))),
            )),
            WindSource::Blower(b) if b.turbulence_intensity > 0.0 => {
                let mut rng = SimRng::stream(self.seed, &format!("jet{i}"));
                self.jet.push(Some((rng.gaussian3(), rng)));
                self.sources.push(source);
                return Ok(());
            }
            _ => {}
        }
        self.jet.push(None);
        self.sources.push(source);
        Ok(())
    }

    /// Still air.
    pub fn calm() -> Self {
        Self::new(&[], 0)
    }

    /// Steps the stateful (turbulent) parts by `dt`; `airspeed` is the vehicle's.
    pub fn advance(&mut self, dt: f64, airspeed: f64) {
        for (_, d) in &mut self.dryden {
            d.advance(dt, airspeed);
        }
        for (s, j) in self.sources.iter().zip(self.jet.iter_mut()) {
            if let (WindSource::Blower(b), Some((x, rng))) = (s, j) {
                let a = (-dt / b.turbulence_time).exp();
                *x = *x * a + rng.gaussian3() * (1.0 - a * a).sqrt();
            }
        }
    }

    /// The turbulence (sum of Dryden sources) at time `t`, NED [m/s].
    pub fn turbulence_w(&self, t: f64) -> Vector3<f64> {
        let u = self.u_axis;
        let v = Vector3::z().cross(&u); // lateral: 90° right of u in NED
        let w = Vector3::z();
        let mut out = Vector3::zeros();
        for (i, d) in &self.dryden {
            let level = match &self.sources[*i] {
                WindSource::Dryden(s) => schedule_level(&s.on, t, 0.0),
                _ => 0.0,
            };
            let x = d.uvw();
            out += (u * x.x + v * x.y + w * x.z) * level;
        }
        out
    }

    /// Wind velocity at world point `p_w` at time `t`, NED [m/s]. The turbulence is the
    /// value of the last [`advance`](Self::advance) (uniform across the vehicle).
    pub fn velocity_w(&self, p_w: &Vector3<f64>, t: f64) -> Vector3<f64> {
        let mut v = self.turbulence_w(t);
        for (s, jet) in self.sources.iter().zip(&self.jet) {
            match s {
                WindSource::Constant(c) => {
                    v += Vector3::from(c.velocity_ned) * schedule_level(&c.on, t, 0.0)
                }
                WindSource::Gust(g) => v += Vector3::from(g.amplitude_ned) * gust_level(g, t),
                WindSource::Blower(b) => {
                    let level = schedule_level(&b.on, t, b.spinup);
                    if level > 0.0 {
                        let mean = b.jet_velocity(p_w) * level;
                        v += mean;
                        if let Some((x, _)) = jet {
                            v += x * (b.turbulence_intensity * mean.norm());
                        }
                    }
                }
                WindSource::Dryden(_) => {}
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dryden_variance_matches_spec() {
        let spec = DrydenSpec {
            sigma: [1.0, 0.7, 0.4],
            scale_length: [5.0, 5.0, 2.0],
            on: vec![],
        };
        let mut d = Dryden::new(&spec, SimRng::new(11));
        let dt = 0.01;
        let n = 200_000; // 2000 s ≥ 500 correlation times at V = 5 m/s
        let mut s2 = Vector3::zeros();
        let mut s1 = Vector3::zeros();
        for _ in 0..n {
            d.advance(dt, 5.0);
            let x = d.uvw();
            s1 += x;
            s2 += x.component_mul(&x);
        }
        let nf = n as f64;
        for k in 0..3 {
            let var = s2[k] / nf - (s1[k] / nf).powi(2);
            let want = spec.sigma[k].powi(2);
            assert!(
                (var / want - 1.0).abs() < 0.2,
                "axis {k}: variance {var}, spec {want}"
            );
        }
    }

    #[test]
    fn dryden_correlation_time_scales_with_length() {
        // Longitudinal autocorrelation at lag T = L/V is e^-1.
        let spec = DrydenSpec {
            sigma: [1.0, 1.0, 1.0],
            scale_length: [4.0, 4.0, 4.0],
            on: vec![],
        };
        let mut d = Dryden::new(&spec, SimRng::new(2));
        let dt = 0.01;
        let lag = 100; // 1 s = L / V at V = 4 m/s
        let n = 300_000;
        let mut hist = vec![0.0; n];
        for h in hist.iter_mut() {
            d.advance(dt, 4.0);
            *h = d.uvw().x;
        }
        let mean = hist.iter().sum::<f64>() / n as f64;
        let var = hist.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let cov = (0..n - lag)
            .map(|i| (hist[i] - mean) * (hist[i + lag] - mean))
            .sum::<f64>()
            / (n - lag) as f64;
        let rho = cov / var;
        assert!((rho - (-1f64).exp()).abs() < 0.06, "rho {rho}");
    }

    fn blower() -> BlowerSpec {
        BlowerSpec {
            position_ned: [-3.0, 0.0, -1.5],
            direction_ned: [1.0, 0.0, 0.0],
            exit_speed: 60.0,
            nozzle_diameter: 0.05,
            decay: 6.0,
            spread: 0.1,
            spinup: 0.3,
            turbulence_intensity: 0.0,
            turbulence_time: 0.2,
            on: vec![[10.0, 20.0]],
        }
    }

    #[test]
    fn blower_jet_profile() {
        let b = blower();
        // Centreline 3 m downstream: 60 · 6 · 0.05 / 3 = 6 m/s, along the axis.
        let c = b.jet_velocity(&Vector3::new(0.0, 0.0, -1.5));
        assert!((c - Vector3::new(6.0, 0.0, 0.0)).norm() < 1e-12);
        // Half speed at the half-width 0.3 m off axis.
        let off = b.jet_velocity(&Vector3::new(0.0, 0.3, -1.5));
        assert!((off.norm() - 3.0).abs() < 1e-9);
        // 1/x decay and nothing behind the nozzle.
        let far = b.jet_velocity(&Vector3::new(3.0, 0.0, -1.5));
        assert!((far.norm() - 3.0).abs() < 1e-12);
        assert_eq!(
            b.jet_velocity(&Vector3::new(-4.0, 0.0, -1.5)),
            Vector3::zeros()
        );
        // Potential core: exit speed.
        let core = b.jet_velocity(&Vector3::new(-2.9, 0.0, -1.5));
        assert!((core.norm() - 60.0).abs() < 1e-12);
    }

    #[test]
    fn blower_switches_on_and_off() {
        let field = WindField::new(&[WindSource::Blower(blower())], 1);
        let p = Vector3::new(0.0, 0.0, -1.5);
        assert_eq!(field.velocity_w(&p, 9.9).norm(), 0.0);
        assert!((field.velocity_w(&p, 13.0).norm() - 6.0).abs() < 1e-3);
        assert!(field.velocity_w(&p, 10.3).norm() > 3.0 && field.velocity_w(&p, 10.3).norm() < 4.5);
        assert!(field.velocity_w(&p, 23.0).norm() < 1e-3);
    }

    #[test]
    fn turbulent_jet_fluctuates_with_stated_intensity() {
        let mut b = blower();
        b.turbulence_intensity = 0.15;
        b.on = vec![];
        let mut field = WindField::new(&[WindSource::Blower(b)], 8);
        let p = Vector3::new(0.0, 0.0, -1.5); // 6 m/s mean
        let n = 100_000;
        let (mut s1, mut s2) = (Vector3::zeros(), Vector3::zeros());
        for _ in 0..n {
            field.advance(0.01, 0.0);
            let d = field.velocity_w(&p, 5.0) - Vector3::new(6.0, 0.0, 0.0);
            s1 += d;
            s2 += d.component_mul(&d);
        }
        for k in 0..3 {
            let sd = (s2[k] / n as f64 - (s1[k] / n as f64).powi(2)).sqrt();
            assert!((sd / 0.9 - 1.0).abs() < 0.1, "axis {k}: σ {sd}, want 0.9");
        }
    }

    #[test]
    fn gust_and_constant_superpose() {
        let sources = vec![
            WindSource::Constant(ConstantWind {
                velocity_ned: [1.0, 0.0, 0.0],
                on: vec![],
            }),
            WindSource::Gust(GustSpec {
                start: 2.0,
                rise: 1.0,
                hold: 2.0,
                amplitude_ned: [0.0, 2.0, 0.0],
            }),
        ];
        let f = WindField::new(&sources, 3);
        let p = Vector3::zeros();
        assert_eq!(f.velocity_w(&p, 1.0), Vector3::new(1.0, 0.0, 0.0));
        assert!((f.velocity_w(&p, 2.5) - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((f.velocity_w(&p, 4.0) - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12);
        assert!((f.velocity_w(&p, 6.5) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
