//! Rotor model and mixer: normalized throttle (or PWM) per rotor → thrust and yaw reaction
//! torque per rotor → the commanded collective thrust `f_cmd` and body torque `τ_cmd_b`
//! that drive `eq:mav_dynamic_model`.
//!
//! Per rotor i (position `r_i` in body FRD, thrust along −z_B):
//! `T_i = T_max,i ((1 − f_i) u_i + f_i u_i²)` (PX4 `THR_MDL_FAC` shape),
//! `f_cmd = Σ T_i` (along −z_B),
//! `τ_cmd_b = Σ r_i × (−T_i e3) + Σ s_i k_m,i T_i e3`, with `s_i` the spin's yaw sign
//! ([`crate::config::Spin::yaw_sign`]).

use crate::config::Config;
use nalgebra::Vector3;

/// Largest number of rotors a [`RotorModel`] holds (fixed arrays, no heap per step).
pub const MAX_ROTORS: usize = 12;

/// The inputs of the process model: collective thrust and body torque.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// Collective thrust f_cmd \[N\], acting along −z_B (positive lifts the vehicle).
    pub f_cmd: f64,
    /// Body torque τ_cmd in FRD \[N m\].
    pub tau_cmd_b: Vector3<f64>,
}

impl ControlInput {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.f_cmd.is_finite() && self.tau_cmd_b.iter().all(|x| x.is_finite())
    }
}

/// Why motor outputs could not be turned into a wrench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RotorError {
    /// The configuration has more rotors than [`MAX_ROTORS`].
    #[error("{count} rotors configured, at most {MAX_ROTORS} are supported")]
    TooManyRotors {
        /// Configured rotor count.
        count: usize,
    },
    /// The output slice does not match the rotor count.
    #[error("expected {expected} rotor outputs, got {got}")]
    WrongCount {
        /// Rotors configured (or highest output channel needed).
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// The autopilot reports nothing on a rotor's output channel (SERVO_OUTPUT_RAW 0, or
    /// beyond ACTUATOR_OUTPUT_STATUS.active): the configuration has a rotor the
    /// autopilot does not drive there.
    #[error(
        "rotors[{rotor}] (output_channel {channel}): the autopilot reports no output on \
         channel {channel}; the configuration's rotor count or output_channel does not match \
         the autopilot's motors"
    )]
    NoOutput {
        /// Rotor index (configuration order).
        rotor: usize,
        /// Its configured output channel (1-based).
        channel: u8,
    },
    /// A rotor output is NaN or infinite.
    #[error("rotor {rotor}: output is not a finite number")]
    NonFinite {
        /// Rotor index (configuration order).
        rotor: usize,
    },
}

/// The mixer output: the wrench and which rotors were clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixerOutput {
    /// Commanded thrust and torque.
    pub input: ControlInput,
    /// Bit i set: rotor i's output was outside its range and was clamped (PWM outside
    /// `[pwm_min, pwm_max]`, e.g. 0 for a disarmed output, or throttle outside \[0, 1\]).
    pub clamped_mask: u32,
}

/// Rotor parameters, precomputed from the configuration into fixed arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorModel {
    n: usize,
    thrust_max: [f64; MAX_ROTORS],
    shape: [f64; MAX_ROTORS],
    yaw_per_thrust: [f64; MAX_ROTORS],
    position_b: [Vector3<f64>; MAX_ROTORS],
    pwm_min: [f64; MAX_ROTORS],
    pwm_max: [f64; MAX_ROTORS],
    channel: [u8; MAX_ROTORS],
}

impl RotorModel {
    /// Builds the model of a validated configuration.
    pub fn from_config(cfg: &Config) -> Result<Self, RotorError> {
        let n = cfg.rotors.len();
        if n > MAX_ROTORS {
            return Err(RotorError::TooManyRotors { count: n });
        }
        let mut m = Self {
            n,
            thrust_max: [0.0; MAX_ROTORS],
            shape: [0.0; MAX_ROTORS],
            yaw_per_thrust: [0.0; MAX_ROTORS],
            position_b: [Vector3::zeros(); MAX_ROTORS],
            pwm_min: [0.0; MAX_ROTORS],
            pwm_max: [1.0; MAX_ROTORS],
            channel: [0; MAX_ROTORS],
        };
        for (i, r) in cfg.rotors.iter().enumerate() {
            m.thrust_max[i] = r.thrust_max;
            m.shape[i] = r.thrust_model_factor;
            m.yaw_per_thrust[i] = r.spin.yaw_sign() * r.yaw_torque_coeff;
            m.position_b[i] = Vector3::from(r.position_b);
            m.pwm_min[i] = f64::from(r.pwm_min);
            m.pwm_max[i] = f64::from(r.pwm_max);
            m.channel[i] = r.output_channel;
        }
        Ok(m)
    }

    /// Number of rotors.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no rotors (never, for a validated configuration).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Autopilot output channel (1-based) of rotor `i`.
    pub fn output_channel(&self, i: usize) -> u8 {
        self.channel[i]
    }

    /// Thrust of rotor `i` at normalized throttle `u ∈ [0, 1]`:
    /// `T = T_max ((1 − f) u + f u²)` \[N\].
    #[inline]
    pub fn thrust(&self, i: usize, u: f64) -> f64 {
        let f = self.shape[i];
        self.thrust_max[i] * ((1.0 - f) * u + f * u * u)
    }

    /// Inverse of [`Self::thrust`]: the throttle giving thrust `t` (clamped to \[0, 1\]).
    pub fn throttle_for_thrust(&self, i: usize, t: f64) -> f64 {
        let f = self.shape[i];
        let y = (t / self.thrust_max[i]).clamp(0.0, 1.0);
        let u = if f < 1e-9 {
            y
        } else {
            // f u² + (1 − f) u − y = 0, positive root, written to avoid cancellation.
            2.0 * y / ((1.0 - f) + ((1.0 - f).powi(2) + 4.0 * f * y).sqrt())
        };
        u.clamp(0.0, 1.0)
    }

    /// Normalized throttle of rotor `i` from its PWM pulse width \[µs\]:
    /// `u = (pwm − pwm_min) / (pwm_max − pwm_min)`, clamped to \[0, 1\]; the flag says whether
    /// clamping happened. A non-finite PWM is an error.
    pub fn throttle_from_pwm(&self, i: usize, pwm_us: f64) -> Result<(f64, bool), RotorError> {
        if !pwm_us.is_finite() {
            return Err(RotorError::NonFinite { rotor: i });
        }
        let u = (pwm_us - self.pwm_min[i]) / (self.pwm_max[i] - self.pwm_min[i]);
        let c = u.clamp(0.0, 1.0);
        Ok((c, c != u))
    }

    /// Collective thrust and body torque from per-rotor normalized throttles (configuration
    /// order). Throttles outside \[0, 1\] are clamped and flagged; NaN is an error.
    pub fn mix(&self, throttle: &[f64]) -> Result<MixerOutput, RotorError> {
        if throttle.len() != self.n {
            return Err(RotorError::WrongCount {
                expected: self.n,
                got: throttle.len(),
            });
        }
        let mut f_cmd = 0.0;
        let mut tau = Vector3::zeros();
        let mut clamped_mask = 0u32;
        for (i, &u) in throttle.iter().enumerate() {
            if !u.is_finite() {
                return Err(RotorError::NonFinite { rotor: i });
            }
            let c = u.clamp(0.0, 1.0);
            if c != u {
                clamped_mask |= 1 << i;
            }
            let t = self.thrust(i, c);
            f_cmd += t;
            // r × (−T e3) = T (−r_y, r_x, 0); yaw reaction s k_m T about +z_B.
            let r = &self.position_b[i];
            tau += Vector3::new(-t * r.y, t * r.x, self.yaw_per_thrust[i] * t);
        }
        Ok(MixerOutput {
            input: ControlInput {
                f_cmd,
                tau_cmd_b: tau,
            },
            clamped_mask,
        })
    }

    /// Like [`Self::mix`] from PWM pulse widths \[µs\], one per rotor in configuration order.
    pub fn mix_pwm(&self, pwm_us: &[f64]) -> Result<MixerOutput, RotorError> {
        if pwm_us.len() != self.n {
            return Err(RotorError::WrongCount {
                expected: self.n,
                got: pwm_us.len(),
            });
        }
        let mut u = [0.0; MAX_ROTORS];
        let mut mask = 0u32;
        for (i, &p) in pwm_us.iter().enumerate() {
            let (c, clamped) = self.throttle_from_pwm(i, p)?;
            u[i] = c;
            if clamped {
                mask |= 1 << i;
            }
        }
        let mut out = self.mix(&u[..self.n])?;
        out.clamped_mask |= mask;
        Ok(out)
    }

    /// Like [`Self::mix_pwm`] from an autopilot's output array indexed by channel
    /// (`servo_raw[k]` is channel k + 1, as in SERVO_OUTPUT_RAW): each rotor reads its
    /// configured `output_channel`.
    pub fn mix_channels(&self, servo_raw: &[f64]) -> Result<MixerOutput, RotorError> {
        let mut pwm = [0.0; MAX_ROTORS];
        for (i, p) in pwm.iter_mut().enumerate().take(self.n) {
            let ch = usize::from(self.channel[i]);
            *p = *servo_raw.get(ch - 1).ok_or(RotorError::WrongCount {
                expected: ch,
                got: servo_raw.len(),
            })?;
            if p.is_nan() {
                return Err(RotorError::NoOutput {
                    rotor: i,
                    channel: self.channel[i],
                });
            }
        }
        self.mix_pwm(&pwm[..self.n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap()
    }

    #[test]
    fn thrust_curve_and_inverse() {
        let m = RotorModel::from_config(&cfg()).unwrap();
        assert_eq!(m.thrust(0, 0.0), 0.0);
        assert!((m.thrust(0, 1.0) - 5.5).abs() < 1e-12);
        // f = 0.5: T(0.5) = 5.5 (0.25 + 0.125) = 2.0625
        assert!((m.thrust(0, 0.5) - 2.0625).abs() < 1e-12);
        for &u in &[0.0, 0.1, 0.37, 0.5, 0.99, 1.0] {
            assert!((m.throttle_for_thrust(0, m.thrust(0, u)) - u).abs() < 1e-12);
        }
    }

    #[test]
    fn hover_at_equal_throttle_is_pure_thrust() {
        let c = cfg();
        let m = RotorModel::from_config(&c).unwrap();
        let weight = c.vehicle.mass * c.vehicle.gravity;
        let u = m.throttle_for_thrust(0, weight / 6.0);
        let out = m.mix(&[u; 6]).unwrap();
        assert!(
            (out.input.f_cmd - weight).abs() < 1e-9,
            "{}",
            out.input.f_cmd
        );
        assert!(out.input.tau_cmd_b.norm() < 1e-6, "{}", out.input.tau_cmd_b);
        assert_eq!(out.clamped_mask, 0);
    }

    #[test]
    fn differential_thrust_gives_frd_torques() {
        let m = RotorModel::from_config(&cfg()).unwrap();
        let base = [0.5; 6];
        let t0 = m.mix(&base).unwrap().input;
        // Motor 1 sits on the right arm (+y): more thrust there rolls left (τ_x < 0).
        let mut u = base;
        u[0] = 0.6;
        let d = m.mix(&u).unwrap().input.tau_cmd_b - t0.tau_cmd_b;
        let dt = m.thrust(0, 0.6) - m.thrust(0, 0.5);
        assert!((d.x + 0.25 * dt).abs() < 1e-12 && d.y.abs() < 1e-12, "{d}");
        // It spins CW: its reaction torque is negative about +z_B.
        assert!((d.z + 0.016 * dt).abs() < 1e-12, "{d}");
        // Motors 3 and 5 are the front pair (x > 0): more thrust pitches nose up (τ_y > 0).
        let mut u = base;
        u[2] = 0.6;
        u[4] = 0.6;
        let d = m.mix(&u).unwrap().input.tau_cmd_b - t0.tau_cmd_b;
        assert!(d.y > 0.0 && d.x.abs() < 1e-12 && d.z.abs() < 1e-12, "{d}");
        // CCW motors (2, 4, 5) up, CW down by the same thrust: pure positive yaw torque.
        let mut u = base;
        for i in [1, 3, 4] {
            u[i] = 0.6;
        }
        for i in [0, 2, 5] {
            u[i] = m.throttle_for_thrust(i, 2.0 * m.thrust(i, 0.5) - m.thrust(i, 0.6));
        }
        let o = m.mix(&u).unwrap().input;
        assert!((o.f_cmd - t0.f_cmd).abs() < 1e-9);
        assert!(o.tau_cmd_b.z > 0.0, "{}", o.tau_cmd_b);
    }

    #[test]
    fn channel_without_output_names_rotor_and_channel() {
        // A quad X ArduCopter's SERVO_OUTPUT_RAW: channels 5 and 6 are 0 (decoded NaN).
        let m = RotorModel::from_config(&cfg()).unwrap();
        let mut ch = [f64::NAN; 16];
        ch[..4].copy_from_slice(&[1500.0; 4]);
        let e = m.mix_channels(&ch).unwrap_err();
        assert_eq!(
            e,
            RotorError::NoOutput {
                rotor: 4,
                channel: 5
            }
        );
        assert!(e.to_string().starts_with(
            "rotors[4] (output_channel 5): the autopilot reports no output on channel 5"
        ));
        ch[4] = 1500.0;
        ch[5] = 1500.0;
        let out = m.mix_channels(&ch).unwrap();
        assert!((out.input.f_cmd - 6.0 * m.thrust(0, 0.5)).abs() < 1e-12);
    }

    #[test]
    fn pwm_mapping_clamps_and_rejects_nan() {
        let m = RotorModel::from_config(&cfg()).unwrap();
        assert_eq!(m.throttle_from_pwm(0, 1500.0).unwrap(), (0.5, false));
        assert_eq!(m.throttle_from_pwm(0, 900.0).unwrap(), (0.0, true));
        assert_eq!(m.throttle_from_pwm(0, 2100.0).unwrap(), (1.0, true));
        assert_eq!(
            m.throttle_from_pwm(3, f64::NAN),
            Err(RotorError::NonFinite { rotor: 3 })
        );
        let out = m
            .mix_pwm(&[1500.0, 1500.0, 0.0, 1500.0, 1500.0, 1500.0])
            .unwrap();
        assert_eq!(out.clamped_mask, 0b100);
        let expected = 5.0 * m.thrust(0, 0.5);
        assert!((out.input.f_cmd - expected).abs() < 1e-12);
        assert_eq!(
            m.mix_pwm(&[1500.0; 5]),
            Err(RotorError::WrongCount {
                expected: 6,
                got: 5
            })
        );
        assert_eq!(
            m.mix(&[0.5, 0.5, f64::INFINITY, 0.5, 0.5, 0.5]),
            Err(RotorError::NonFinite { rotor: 2 })
        );
        // By channel: channel k+1 at index k; extra channels ignored.
        let mut raw = [1000.0; 16];
        raw[..6].copy_from_slice(&[2000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]);
        let o = m.mix_channels(&raw).unwrap();
        assert!((o.input.f_cmd - 5.5).abs() < 1e-12);
        assert!(matches!(
            m.mix_channels(&raw[..4]),
            Err(RotorError::WrongCount { .. })
        ));
    }
}
