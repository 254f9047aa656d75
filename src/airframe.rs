//! The airframe as the autopilot describes it: rotors, output mapping, PWM range and thrust
//! curve from its parameters ([`crate::link::params`]); the check of a vehicle
//! configuration against it (at daemon start) and a starting configuration from it
//! (`whiskerd configure --from-autopilot`).
//!
//! # The thrust curve, translated
//! The configuration's rotor model is `T = T_max ((1 − f) u + f u²)` with
//! `u = (pwm − pwm_min) / (pwm_max − pwm_min)` clamped to \[0, 1\]
//! ([`crate::model::RotorModel`]).
//! - **ArduPilot** (AP_MotorsMulticopter): a thrust demand t ∈ \[0, 1\] becomes the
//!   actuator `a = MOT_SPIN_MIN + (MOT_SPIN_MAX − MOT_SPIN_MIN) · c(t)`, where c solves
//!   `(1 − e) c + e c² = t` (e = MOT_THST_EXPO), and the output is
//!   `pwm = MOT_PWM_MIN + (MOT_PWM_MAX − MOT_PWM_MIN) · a`. So the thrust is
//!   `T_max ((1 − e) c + e c²)` with c running from 0 at `MOT_SPIN_MIN` to 1 at
//!   `MOT_SPIN_MAX`: the configuration's model with `f = e`,
//!   `pwm_min = MOT_PWM_MIN + MOT_SPIN_MIN (MOT_PWM_MAX − MOT_PWM_MIN)` and
//!   `pwm_max = MOT_PWM_MIN + MOT_SPIN_MAX (MOT_PWM_MAX − MOT_PWM_MIN)` (below the spin
//!   minimum, at `MOT_SPIN_ARM`, the model's thrust is 0). `MOT_PWM_MIN/MAX` = 0 means
//!   the throttle channel's `RC3_MIN/MAX`. Battery-voltage compensation is not modelled.
//! - **PX4** (control allocation): the thrust demand t becomes the actuator u solving
//!   `(1 − f) u + f u² = t` (f = THR_MDL_FAC), output between `PWM_MAIN_MINn` and
//!   `PWM_MAIN_MAXn` on the channel whose `PWM_MAIN_FUNCn` is that motor (101 = motor 1):
//!   exactly the configuration's model.
//!
//! Hover: `MOT_THST_HOVER` / `MPC_THR_HOVER` is the thrust demand t that holds the vehicle,
//! so `m g = N T_max t_hover` for N equal rotors.
//!
//! # Geometry
//! ArduPilot gives a frame class and type (motor angles and spin directions from
//! AP_MotorsMatrix's tables, no arm length); PX4 gives each rotor's position and moment
//! coefficient (`CA_ROTORn_PX/PY/PZ`, `CA_ROTORn_KM`: positive for a counter-clockwise
//! rotor).

use crate::config::{Config, RotorConfig, Spin};
use crate::link::params::AutopilotParams;
use crate::link::streams::Autopilot;
use std::fmt::Write as _;

/// One rotor as the autopilot has it (motor order).
#[derive(Debug, Clone, PartialEq)]
pub struct AirframeRotor {
    /// Motor number (1-based), the autopilot's order.
    pub motor: u8,
    /// Direction of the hub from the CoM, from the nose, clockwise seen from above [deg].
    pub angle_deg: f64,
    /// Hub position in body FRD [m] (PX4; ArduPilot has directions only).
    pub position_b: Option<[f64; 3]>,
    /// Spin direction seen from above.
    pub spin: Spin,
    /// Yaw moment per thrust |k_m| [m] (PX4's `CA_ROTORn_KM`).
    pub yaw_torque_coeff: Option<f64>,
    /// Output channel (1-based) that drives it, if the mapping was read.
    pub channel: Option<u8>,
    /// PWM at zero and at full thrust of the thrust model [µs], if read.
    pub pwm_range: Option<(f64, f64)>,
}

/// EKF drag parameters (ArduPilot `EK3_DRAG_*`, PX4 `EKF2_BCOEF_*`, `EKF2_MCOEF`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfDrag {
    /// Ballistic coefficient along x [kg/m²] (0: not used).
    pub bcoef_x: f64,
    /// Ballistic coefficient along y [kg/m²] (0: not used).
    pub bcoef_y: f64,
    /// Momentum-drag coefficient [1/s] (0: not used).
    pub mcoef: f64,
}

/// The airframe from the autopilot's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// Which stack.
    pub kind: Autopilot,
    /// The frame in the autopilot's words, e.g. `FRAME_CLASS 2 (hexa), FRAME_TYPE 1 (X)`.
    pub frame: String,
    /// The rotors, motor order.
    pub rotors: Vec<AirframeRotor>,
    /// Thrust-curve shape f (MOT_THST_EXPO, THR_MDL_FAC), if read.
    pub thrust_model_factor: Option<f64>,
    /// Hover thrust demand t ∈ (0, 1) (MOT_THST_HOVER, MPC_THR_HOVER), if read.
    pub hover_thrust: Option<f64>,
    /// EKF drag parameters, if read.
    pub drag: Option<EkfDrag>,
    /// What was not read or had to be assumed.
    pub notes: Vec<String>,
}

/// Why the autopilot's parameters do not give an airframe.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AirframeError {
    /// The autopilot answered no parameter request.
    #[error("the autopilot answered no parameter request")]
    NoAnswer,
    /// A parameter needed for the frame was not read.
    #[error("parameter {0} was not read")]
    Missing(&'static str),
    /// A frame this tool has no geometry for.
    #[error("{0}: no rotor geometry known for this frame")]
    UnknownFrame(String),
    /// Not a multirotor this daemon can model.
    #[error("{0}")]
    Unsupported(String),
}

/// ArduCopter FRAME_CLASS name.
fn ap_class_name(c: i64) -> &'static str {
    match c {
        1 => "quad",
        2 => "hexa",
        3 => "octa",
        4 => "octaquad",
        5 => "Y6",
        7 => "tri",
        10 => "single",
        11 => "coax",
        12 => "bicopter",
        13 => "heli",
        14 => "dodecahexa",
        _ => "other",
    }
}

/// ArduCopter FRAME_TYPE name.
fn ap_type_name(t: i64) -> &'static str {
    match t {
        0 => "plus",
        1 => "X",
        2 => "V",
        3 => "H",
        _ => "other",
    }
}

/// Motor angles [deg, clockwise from the nose] and spins of AP_MotorsMatrix's tables, in
/// motor order, for the frames supported here.
fn ap_geometry(class: i64, ty: i64) -> Option<Vec<(f64, Spin)>> {
    use Spin::{Ccw, Cw};
    Some(match (class, ty) {
        // Quad plus, X, H (H: X with the spins reversed).
        (1, 0) => vec![(90.0, Ccw), (-90.0, Ccw), (0.0, Cw), (180.0, Cw)],
        (1, 1) => vec![(45.0, Ccw), (-135.0, Ccw), (-45.0, Cw), (135.0, Cw)],
        (1, 3) => vec![(45.0, Cw), (-135.0, Cw), (-45.0, Ccw), (135.0, Ccw)],
        // Hexa plus, X.
        (2, 0) => vec![
            (0.0, Cw),
            (180.0, Ccw),
            (-120.0, Cw),
            (60.0, Ccw),
            (-60.0, Ccw),
            (120.0, Cw),
        ],
        (2, 1) => vec![
            (90.0, Cw),
            (-90.0, Ccw),
            (-30.0, Cw),
            (150.0, Ccw),
            (30.0, Ccw),
            (-150.0, Cw),
        ],
        // Octa plus, X.
        (3, 0) => vec![
            (0.0, Cw),
            (180.0, Cw),
            (45.0, Ccw),
            (135.0, Ccw),
            (-45.0, Ccw),
            (-135.0, Ccw),
            (-90.0, Cw),
            (90.0, Cw),
        ],
        (3, 1) => vec![
            (22.5, Cw),
            (-157.5, Cw),
            (67.5, Ccw),
            (157.5, Ccw),
            (-22.5, Ccw),
            (-112.5, Ccw),
            (-67.5, Cw),
            (112.5, Cw),
        ],
        _ => return None,
    })
}

/// ArduPilot's SERVOn_FUNCTION for motor k (1-based): 33..=40 motors 1–8, 82..=85 9–12.
fn ap_motor_of_function(f: i64) -> Option<u8> {
    match f {
        33..=40 => Some((f - 32) as u8),
        82..=85 => Some((f - 73) as u8),
        _ => None,
    }
}

/// Angle of a body-frame point from the nose, clockwise seen from above [deg].
pub fn angle_of(x: f64, y: f64) -> f64 {
    y.atan2(x).to_degrees()
}

/// `a − b` wrapped to (−180, 180] [deg].
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 {
        d - 360.0
    } else {
        d
    }
}

impl Airframe {
    /// The airframe from what was read.
    pub fn from_params(p: &AutopilotParams) -> Result<Self, AirframeError> {
        if p.no_answer {
            return Err(AirframeError::NoAnswer);
        }
        match p.kind {
            Autopilot::ArduPilot => Self::ardupilot(p),
            Autopilot::Px4 => Self::px4(p),
            Autopilot::Other(k) => Err(AirframeError::Unsupported(format!(
                "autopilot MAV_AUTOPILOT {k}: parameters not understood"
            ))),
        }
    }

    fn ardupilot(p: &AutopilotParams) -> Result<Self, AirframeError> {
        let mut notes = Vec::new();
        let class = p
            .get("FRAME_CLASS")
            .ok_or(AirframeError::Missing("FRAME_CLASS"))? as i64;
        // Some classes ignore FRAME_TYPE; X is ArduCopter's default.
        let ty = p.get("FRAME_TYPE").unwrap_or(1.0) as i64;
        let frame = format!(
            "ArduCopter FRAME_CLASS {class} ({}), FRAME_TYPE {ty} ({})",
            ap_class_name(class),
            ap_type_name(ty)
        );
        let geometry =
            ap_geometry(class, ty).ok_or_else(|| AirframeError::UnknownFrame(frame.clone()))?;
        let mut channels: Vec<Option<u8>> = vec![None; geometry.len()];
        let mut servo_read = false;
        for ch in 1..=16u8 {
            if let Some(f) = p.get(&format!("SERVO{ch}_FUNCTION")) {
                servo_read = true;
                if let Some(m) = ap_motor_of_function(f as i64) {
                    if let Some(slot) = channels.get_mut(usize::from(m) - 1) {
                        slot.get_or_insert(ch);
                    }
                }
            }
        }
        if !servo_read {
            notes.push("SERVOn_FUNCTION not read: the output mapping is unknown".into());
        }
        let mut pwm = match (p.get("MOT_PWM_MIN"), p.get("MOT_PWM_MAX")) {
            (Some(lo), Some(hi)) if lo > 0.0 && hi > lo => Some((lo, hi)),
            (Some(_), Some(_)) => match (p.get("RC3_MIN"), p.get("RC3_MAX")) {
                (Some(lo), Some(hi)) if hi > lo => {
                    notes.push(format!(
                        "MOT_PWM_MIN/MAX unset: ArduPilot uses the throttle channel's RC3_MIN/MAX {lo:.0}-{hi:.0} us"
                    ));
                    Some((lo, hi))
                }
                _ => {
                    notes.push("MOT_PWM_MIN/MAX unset and RC3_MIN/MAX not read".into());
                    None
                }
            },
            _ => {
                notes.push("MOT_PWM_MIN/MAX not read".into());
                None
            }
        };
        let spin = |name: &str, default: f64, notes: &mut Vec<String>| {
            p.get(name).unwrap_or_else(|| {
                notes.push(format!(
                    "{name} not read: ArduPilot's default {default} assumed"
                ));
                default
            })
        };
        let spin_min = spin("MOT_SPIN_MIN", 0.15, &mut notes);
        let spin_max = spin("MOT_SPIN_MAX", 0.95, &mut notes);
        if !(spin_min >= 0.0 && spin_max > spin_min && spin_max <= 1.0) {
            notes.push(format!(
                "MOT_SPIN_MIN {spin_min} / MOT_SPIN_MAX {spin_max} are not a range: PWM range unknown"
            ));
            pwm = None;
        }
        let pwm_range = pwm.map(|(lo, hi)| (lo + spin_min * (hi - lo), lo + spin_max * (hi - lo)));
        let thrust_model_factor = p.get("MOT_THST_EXPO").map(|e| {
            if e < 0.0 {
                notes.push(format!(
                    "MOT_THST_EXPO {e} < 0 has no equivalent in the rotor model: 0 (linear) used"
                ));
            }
            e.clamp(0.0, 1.0)
        });
        if thrust_model_factor.is_none() {
            notes.push("MOT_THST_EXPO not read".into());
        }
        let hover_thrust = p.get("MOT_THST_HOVER").filter(|h| *h > 0.0 && *h < 1.0);
        let drag = match (
            p.get("EK3_DRAG_BCOEF_X"),
            p.get("EK3_DRAG_BCOEF_Y"),
            p.get("EK3_DRAG_MCOEF"),
        ) {
            (Some(x), Some(y), Some(m)) => Some(EkfDrag {
                bcoef_x: x,
                bcoef_y: y,
                mcoef: m,
            }),
            _ => None,
        };
        let rotors = geometry
            .iter()
            .enumerate()
            .map(|(i, &(angle_deg, spin))| AirframeRotor {
                motor: (i + 1) as u8,
                angle_deg,
                position_b: None,
                spin,
                yaw_torque_coeff: None,
                channel: channels[i],
                pwm_range,
            })
            .collect();
        Ok(Self {
            kind: Autopilot::ArduPilot,
            frame,
            rotors,
            thrust_model_factor,
            hover_thrust,
            drag,
            notes,
        })
    }

    fn px4(p: &AutopilotParams) -> Result<Self, AirframeError> {
        let mut notes = Vec::new();
        let n = p
            .get("CA_ROTOR_COUNT")
            .ok_or(AirframeError::Missing("CA_ROTOR_COUNT"))?;
        if !(1.0..=crate::link::params::MAX_PX4_ROTORS as f64).contains(&n) {
            return Err(AirframeError::Unsupported(format!(
                "PX4 CA_ROTOR_COUNT {n}: not a multirotor this daemon models"
            )));
        }
        let n = n as usize;
        let frame = format!("PX4 CA_ROTOR_COUNT {n}");
        let mut channel_of = vec![None; n];
        let mut range_of = vec![None; n];
        let mut funcs_read = false;
        for ch in 1..=crate::link::params::PX4_MAIN_CHANNELS {
            let Some(f) = p.get(&format!("PWM_MAIN_FUNC{ch}")) else {
                continue;
            };
            funcs_read = true;
            let f = f as i64;
            if (101..101 + n as i64).contains(&f) {
                let i = (f - 101) as usize;
                if channel_of[i].is_none() {
                    channel_of[i] = Some(ch);
                    range_of[i] = match (
                        p.get(&format!("PWM_MAIN_MIN{ch}")),
                        p.get(&format!("PWM_MAIN_MAX{ch}")),
                    ) {
                        (Some(lo), Some(hi)) if hi > lo => Some((lo, hi)),
                        _ => {
                            notes.push(format!(
                                "PWM_MAIN_MIN{ch}/MAX{ch} not read (PX4 SITL has none): the PWM range is not checked"
                            ));
                            None
                        }
                    };
                }
            }
        }
        if !funcs_read {
            notes.push("PWM_MAIN_FUNCn not read: the output mapping is unknown".into());
        }
        let mut rotors = Vec::with_capacity(n);
        for i in 0..n {
            let g = |f: &str| p.get(&format!("CA_ROTOR{i}_{f}"));
            let (Some(px), Some(py)) = (g("PX"), g("PY")) else {
                return Err(AirframeError::Unsupported(format!(
                    "PX4 CA_ROTOR{i}_PX/PY not read"
                )));
            };
            let pz = g("PZ").unwrap_or(0.0);
            let km = g("KM");
            if km.is_none() {
                notes.push(format!(
                    "CA_ROTOR{i}_KM not read: spin assumed from the quad X pattern"
                ));
            }
            let spin = match km {
                Some(k) if k < 0.0 => Spin::Cw,
                Some(_) => Spin::Ccw,
                None if i % 4 < 2 => Spin::Ccw,
                None => Spin::Cw,
            };
            rotors.push(AirframeRotor {
                motor: (i + 1) as u8,
                angle_deg: angle_of(px, py),
                position_b: Some([px, py, pz]),
                spin,
                yaw_torque_coeff: km.map(f64::abs),
                channel: channel_of[i],
                pwm_range: range_of[i],
            });
        }
        if let Some(r) = rotors
            .iter()
            .filter_map(|r| r.position_b)
            .map(|p| p[0].hypot(p[1]))
            .find(|&arm| arm > 1.0)
        {
            // Allocation only needs the geometry's proportions; some airframes (SIH's)
            // set it in units of the arm.
            notes.push(format!(
                "CA_ROTORn_PX/PY put a rotor {r:.2} m from the centre of mass: the geometry may be \
                 normalized; measure the arms"
            ));
        }
        let thrust_model_factor = p.get("THR_MDL_FAC").map(|f| f.clamp(0.0, 1.0));
        if thrust_model_factor.is_none() {
            notes.push("THR_MDL_FAC not read".into());
        }
        let hover_thrust = p.get("MPC_THR_HOVER").filter(|h| *h > 0.0 && *h < 1.0);
        // PX4's coefficients have defaults whether drag fusion is on or not: only taken
        // when EKF2_DRAG_CTRL says they are in use.
        let drag = match (
            p.get("EKF2_BCOEF_X"),
            p.get("EKF2_BCOEF_Y"),
            p.get("EKF2_MCOEF"),
        ) {
            (Some(x), Some(y), Some(m)) if p.get("EKF2_DRAG_CTRL").is_some_and(|c| c > 0.0) => {
                Some(EkfDrag {
                    bcoef_x: x,
                    bcoef_y: y,
                    mcoef: m,
                })
            }
            _ => None,
        };
        Ok(Self {
            kind: Autopilot::Px4,
            frame,
            rotors,
            thrust_model_factor,
            hover_thrust,
            drag,
            notes,
        })
    }

    /// The channel that drives motor `motor` (1-based), if known.
    fn channel_of_motor(&self, motor: usize) -> Option<u8> {
        self.rotors
            .get(motor.wrapping_sub(1))
            .and_then(|r| r.channel)
    }

    /// Whether the output mapping is known (some motor's channel was read).
    fn mapping_known(&self) -> bool {
        self.rotors.iter().any(|r| r.channel.is_some())
    }
}

/// One disagreement between the vehicle configuration and the autopilot.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// The configuration key concerned, e.g. `rotors` or `rotors[2].spin`.
    pub key: String,
    /// What disagrees, with both values.
    pub message: String,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

/// Angle tolerance of the geometry check [deg].
pub const ANGLE_TOLERANCE_DEG: f64 = 10.0;
/// PWM tolerance of the range check [µs].
pub const PWM_TOLERANCE_US: f64 = 5.0;
/// Thrust-curve shape tolerance.
pub const CURVE_TOLERANCE: f64 = 0.05;
/// Relative tolerance of the hover-thrust check.
pub const HOVER_TOLERANCE: f64 = 0.15;

/// The configuration's hover thrust demand: `m g / (s Σ T_max)` with s the thrust
/// scale's start value.
pub fn config_hover_thrust(cfg: &Config) -> f64 {
    let total: f64 = cfg.rotors.iter().map(|r| r.thrust_max).sum();
    cfg.vehicle.mass * cfg.vehicle.gravity / (cfg.filter.thrust_scale.initial * total)
}

/// A configured PWM range (min, max) [µs].
type PwmPair = (u16, u16);

/// Every disagreement between `cfg` and the autopilot's airframe (empty: they agree on
/// everything that was read).
pub fn check(cfg: &Config, af: &Airframe) -> Vec<Finding> {
    let mut out = Vec::new();
    let push =
        |out: &mut Vec<Finding>, key: String, message: String| out.push(Finding { key, message });
    let n_cfg = cfg.rotors.len();
    let n_ap = af.rotors.len();
    if n_cfg != n_ap {
        push(
            &mut out,
            "rotors".into(),
            format!(
                "config has {n_cfg} rotors, autopilot has {n_ap} ({})",
                af.frame
            ),
        );
    }
    // Output mapping: every configured channel must drive the motor of the same number.
    if af.mapping_known() {
        for (i, r) in cfg.rotors.iter().enumerate() {
            let ch = r.output_channel;
            let motor_on_ch = af.rotors.iter().find(|a| a.channel == Some(ch));
            match (motor_on_ch, af.channel_of_motor(i + 1)) {
                (None, _) => push(
                    &mut out,
                    format!("rotors[{i}].output_channel"),
                    format!(
                        "channel {ch}: the autopilot drives no motor there (its motor outputs are on channels {})",
                        list(af.rotors.iter().filter_map(|a| a.channel).map(|c| c.to_string()))
                    ),
                ),
                (Some(a), _) if usize::from(a.motor) != i + 1 && n_cfg == n_ap => push(
                    &mut out,
                    format!("rotors[{i}].output_channel"),
                    format!(
                        "channel {ch} drives the autopilot's motor {}, not motor {}{}",
                        a.motor,
                        i + 1,
                        af.channel_of_motor(i + 1)
                            .map(|c| format!(" (motor {} is on channel {c})", i + 1))
                            .unwrap_or_default()
                    ),
                ),
                _ => {}
            }
        }
    }
    // Geometry, rotor by rotor in motor order.
    for (i, (c, a)) in cfg.rotors.iter().zip(af.rotors.iter()).enumerate() {
        let ang = angle_of(c.position_b[0], c.position_b[1]);
        if angle_diff(ang, a.angle_deg).abs() > ANGLE_TOLERANCE_DEG {
            push(
                &mut out,
                format!("rotors[{i}].position_b"),
                format!(
                    "at {ang:.0} deg from the nose, the autopilot's motor {} is at {:.0} deg ({})",
                    a.motor, a.angle_deg, af.frame
                ),
            );
        }
        if c.spin != a.spin {
            push(
                &mut out,
                format!("rotors[{i}].spin"),
                format!(
                    "{}, the autopilot's motor {} spins {}",
                    spin_name(c.spin),
                    a.motor,
                    spin_name(a.spin)
                ),
            );
        }
        if let Some(p) = a.position_b {
            let arm_c = c.position_b[0].hypot(c.position_b[1]);
            let arm_a = p[0].hypot(p[1]);
            if (arm_c - arm_a).abs() > 0.2 * arm_a.max(0.05) {
                push(
                    &mut out,
                    format!("rotors[{i}].position_b"),
                    format!(
                        "{arm_c:.3} m from the CoM, the autopilot's CA_ROTOR{}_PX/PY {arm_a:.3} m",
                        a.motor - 1
                    ),
                );
            }
        }
    }
    // PWM range and curve, grouped over the rotors that share the disagreement.
    let mut pwm: Vec<(PwmPair, (f64, f64), Vec<usize>)> = Vec::new();
    let mut curve: Vec<(f64, f64, Vec<usize>)> = Vec::new();
    for (i, (c, a)) in cfg.rotors.iter().zip(af.rotors.iter()).enumerate() {
        if let Some((lo, hi)) = a.pwm_range {
            let bad = (f64::from(c.pwm_min) - lo).abs() > PWM_TOLERANCE_US
                || (f64::from(c.pwm_max) - hi).abs() > PWM_TOLERANCE_US;
            if bad {
                let k = ((c.pwm_min, c.pwm_max), (lo, hi));
                match pwm.iter_mut().find(|(x, y, _)| (*x, *y) == k) {
                    Some(e) => e.2.push(i),
                    None => pwm.push((k.0, k.1, vec![i])),
                }
            }
        }
        if let Some(f) = af.thrust_model_factor {
            if (c.thrust_model_factor - f).abs() > CURVE_TOLERANCE {
                match curve
                    .iter_mut()
                    .find(|(x, y, _)| (*x, *y) == (c.thrust_model_factor, f))
                {
                    Some(e) => e.2.push(i),
                    None => curve.push((c.thrust_model_factor, f, vec![i])),
                }
            }
        }
    }
    let (pwm_src, curve_src) = match af.kind {
        Autopilot::ArduPilot => ("MOT_PWM_MIN/MAX with MOT_SPIN_MIN/MAX", "MOT_THST_EXPO"),
        _ => ("PWM_MAIN_MINn/MAXn", "THR_MDL_FAC"),
    };
    for ((clo, chi), (lo, hi), idx) in pwm {
        push(
            &mut out,
            format!("{}.pwm_min/pwm_max", rotor_keys(&idx)),
            format!(
                "{clo}-{chi} us, the autopilot's zero-to-full-thrust range is {lo:.0}-{hi:.0} us ({pwm_src})"
            ),
        );
    }
    for (cf, f, idx) in curve {
        push(
            &mut out,
            format!("{}.thrust_model_factor", rotor_keys(&idx)),
            format!("{cf}, the autopilot's thrust curve has {f:.3} ({curve_src})"),
        );
    }
    if let Some(h) = af.hover_thrust {
        let hc = config_hover_thrust(cfg);
        if (hc / h - 1.0).abs() > HOVER_TOLERANCE {
            let src = match af.kind {
                Autopilot::ArduPilot => "MOT_THST_HOVER",
                _ => "MPC_THR_HOVER",
            };
            push(
                &mut out,
                "rotors[*].thrust_max".into(),
                format!(
                    "the config hovers at {hc:.2} of full thrust, the autopilot at {h:.2} ({src}): \
                     thrust_max or vehicle.mass is off (filter.thrust_scale.initial = {:.2} would match)",
                    cfg.filter.thrust_scale.initial * hc / h
                ),
            );
        }
    }
    out
}

fn spin_name(s: Spin) -> &'static str {
    match s {
        Spin::Cw => "cw",
        Spin::Ccw => "ccw",
    }
}

fn list(it: impl Iterator<Item = String>) -> String {
    let v: Vec<String> = it.collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// `rotors[2]`, or `rotors[*]` … for several.
fn rotor_keys(idx: &[usize]) -> String {
    match idx {
        [i] => format!("rotors[{i}]"),
        _ => format!(
            "rotors[{}]",
            idx.iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(",")
        ),
    }
}

/// Why `configure` cannot write a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigureError {
    /// The written configuration does not validate (a bug, or a base that does not).
    #[error("the written configuration does not validate: {0}")]
    Invalid(#[from] crate::config::ConfigError),
    /// Serialising the copied sections failed.
    #[error("cannot write the copied sections: {0}")]
    Toml(#[from] toml::ser::Error),
}

/// What the user measured of the vehicle for [`starting_config`] (what no autopilot
/// parameter says).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measured {
    /// Mass [kg]; default the base configuration's.
    pub mass: Option<f64>,
    /// Distance from the centre to each rotor hub in the rotor plane [m], where the
    /// autopilot gives only the rotors' directions (ArduPilot's frame classes); default the
    /// base configuration's mean arm. Ignored for rotors whose position the autopilot gives
    /// (PX4's CA_ROTORn_PX/PY/PZ).
    pub arm_length: Option<f64>,
}

/// A starting vehicle configuration for the autopilot's airframe: the rotors, output
/// mapping, PWM range, thrust curve and hover thrust from the autopilot; mass, inertia,
/// drag, whiskers and filter tuning from `base` (nominal, to be measured or identified);
/// `[daemon] autopilot = autopilot_url`. `measured` overrides the base's mass and arm
/// length. The text validates ([`Config::from_toml_str`]); every value says where it came
/// from.
pub fn starting_config(
    af: &Airframe,
    base: &Config,
    base_name: &str,
    autopilot_url: &str,
    measured: Measured,
) -> Result<String, ConfigureError> {
    let mass = measured.mass.unwrap_or(base.vehicle.mass);
    let g = base.vehicle.gravity;
    let n = af.rotors.len();
    let (arm, arm_src) = match measured.arm_length {
        Some(a) => (a, "MEASURED arm"),
        None => (
            base.rotors
                .iter()
                .map(|r| r.position_b[0].hypot(r.position_b[1]))
                .sum::<f64>()
                / base.rotors.len() as f64,
            "ASSUMED arm",
        ),
    };
    let base_z =
        base.rotors.iter().map(|r| r.position_b[2]).sum::<f64>() / base.rotors.len() as f64;
    let base_total: f64 = base.rotors.iter().map(|r| r.thrust_max).sum();
    let base_rotor = &base.rotors[0];
    let (thrust_max, thrust_src) = match af.hover_thrust {
        Some(h) => (
            mass * g / (n as f64 * h),
            format!(
                "from the autopilot's hover thrust {h:.3} ({}) and the mass: N T_max {h:.3} = m g",
                if af.kind == Autopilot::ArduPilot {
                    "MOT_THST_HOVER"
                } else {
                    "MPC_THR_HOVER"
                }
            ),
        ),
        None => (
            base_total / n as f64,
            format!("NOMINAL: the hover thrust was not read; {base_name}'s total thrust shared"),
        ),
    };
    let (f, f_src) = match af.thrust_model_factor {
        Some(f) => (
            f,
            if af.kind == Autopilot::ArduPilot {
                "MOT_THST_EXPO"
            } else {
                "THR_MDL_FAC"
            },
        ),
        None => (base_rotor.thrust_model_factor, "NOMINAL (not read)"),
    };
    let mut rotors = Vec::with_capacity(n);
    let mut rotor_text = String::new();
    for a in &af.rotors {
        let (position_b, pos_src) = match a.position_b {
            Some(p) => (p, "CA_ROTORn_PX/PY/PZ".to_string()),
            None => {
                let t = a.angle_deg.to_radians();
                (
                    [arm * t.cos(), arm * t.sin(), base_z],
                    format!(
                        "direction from the frame; {arm_src} {arm:.3} m and ASSUMED height {base_z:.3} m (measure them)"
                    ),
                )
            }
        };
        // Not read (e.g. PX4 SITL has no PWM_MAIN_MINn/MAXn): the stacks' defaults.
        let (channel, ch_src) = match a.channel {
            Some(c) => (c, "autopilot output mapping"),
            None => (a.motor, "NOMINAL: not read, motor n on channel n assumed"),
        };
        let ((lo, hi), lo_src, hi_src) = match a.pwm_range {
            Some(r) => (
                r,
                "autopilot: PWM at zero thrust",
                "autopilot: PWM at full thrust",
            ),
            None => (
                (1000.0, 2000.0),
                "NOMINAL: not read from the autopilot",
                "NOMINAL: not read from the autopilot",
            ),
        };
        let (km, km_src) = match a.yaw_torque_coeff {
            Some(k) => (k, "CA_ROTORn_KM"),
            None => (base_rotor.yaw_torque_coeff, "NOMINAL"),
        };
        let r = RotorConfig {
            position_b: position_b.map(|x| (x * 1e6).round() / 1e6),
            spin: a.spin,
            thrust_max: (thrust_max * 1e4).round() / 1e4,
            thrust_model_factor: f,
            yaw_torque_coeff: km,
            pwm_min: lo.round() as u16,
            pwm_max: hi.round() as u16,
            output_channel: channel,
        };
        let _ = writeln!(
            rotor_text,
            "[[rotors]]                       # motor {}, {:.1} deg, {}\n\
             position_b = [{:?}, {:?}, {:?}]   # [m] {pos_src}\n\
             spin = \"{}\"                     # autopilot ({})\n\
             thrust_max = {:?}                # [N] {thrust_src}\n\
             thrust_model_factor = {:?}       # [-] autopilot ({f_src})\n\
             yaw_torque_coeff = {:?}          # [m] {km_src}\n\
             pwm_min = {}                     # [us] {lo_src}\n\
             pwm_max = {}                     # [us] {hi_src}\n\
             output_channel = {}               # {ch_src}\n",
            a.motor,
            a.angle_deg,
            spin_name(a.spin),
            r.position_b[0],
            r.position_b[1],
            r.position_b[2],
            spin_name(r.spin),
            af.frame,
            r.thrust_max,
            r.thrust_model_factor,
            r.yaw_torque_coeff,
            r.pwm_min,
            r.pwm_max,
            r.output_channel,
        );
        rotors.push(r);
    }
    // Drag: the EKF's drag model where the autopilot has one set (either coefficient
    // positive). It is a complete model of its own, a bluff-body (quadratic) term and a
    // momentum (linear in the airspeed, proportional to the thrust) term, so its missing
    // terms are zero, not the base's: the base's μ1 on top of the momentum drag would
    // count the linear drag twice.
    let rho = base.vehicle.air_density;
    let ekf = af
        .drag
        .filter(|d| d.bcoef_x > 0.0 || d.bcoef_y > 0.0 || d.mcoef > 0.0);
    let ekf_name = if af.kind == Autopilot::ArduPilot {
        "EK3_DRAG_"
    } else {
        "EKF2_"
    };
    let (mu1, mu1_src) = match ekf {
        Some(_) => (
            0.0,
            format!("the autopilot's EKF drag model ({ekf_name}*) has no other linear term; `whiskerd sysid drag`"),
        ),
        None => (base.drag.mu1, format!("NOMINAL ({base_name}): `whiskerd sysid drag`")),
    };
    let (mu2, mu2_src) = match ekf {
        Some(d) if d.bcoef_x > 0.0 && d.bcoef_y > 0.0 => {
            // a = ρ v² / (2 BCOEF): f = m ρ v² / (2 BCOEF), the mean of x and y.
            let b = 0.5 * (d.bcoef_x + d.bcoef_y);
            (
                mass * rho / (2.0 * b),
                format!("from the autopilot's EKF ballistic coefficients (mean {b:.1} kg/m^2): m rho / (2 BCOEF)"),
            )
        }
        Some(_) => (
            0.0,
            "the autopilot's EKF drag model has no bluff-body term (BCOEF 0)".to_string(),
        ),
        None => (base.drag.mu2, format!("NOMINAL ({base_name})")),
    };
    let (k_rd, k_src) = match ekf {
        Some(d) if d.mcoef > 0.0 => (
            d.mcoef / g,
            format!(
                "from the autopilot's EKF momentum-drag coefficient {:.3} /s: MCOEF / g",
                d.mcoef
            ),
        ),
        Some(_) => (
            0.0,
            "the autopilot's EKF drag model has no momentum term (MCOEF 0)".to_string(),
        ),
        None => (base.drag.rotor_drag_coeff, format!("NOMINAL ({base_name})")),
    };
    let mut cfg = base.clone();
    cfg.vehicle.mass = mass;
    cfg.rotors = rotors;
    cfg.drag.mu1 = mu1;
    cfg.drag.mu2 = (mu2 * 1e6).round() / 1e6;
    cfg.drag.rotor_drag_coeff = (k_rd * 1e6).round() / 1e6;
    // The EKF's ballistic coefficients act per body axis.
    let (quadratic, quad_src) = match ekf {
        Some(_) => (
            crate::config::QuadraticDrag::BodyAxes,
            format!("the form of the autopilot's EKF drag model ({ekf_name}BCOEF_X/Y)"),
        ),
        None => (base.drag.quadratic, format!("NOMINAL ({base_name})")),
    };
    cfg.drag.quadratic = quadratic;
    cfg.filter.thrust_scale.initial = 1.0;
    cfg.daemon.autopilot = autopilot_url.to_string();

    let mut text = String::new();
    let _ = write!(
        text,
        "# whiskerd vehicle configuration written by `whiskerd configure --from-autopilot`.\n\
         # Autopilot: {} at {autopilot_url}.\n\
         # From the autopilot: rotor count, directions and spins, output channels, PWM range, thrust\n\
         # curve shape, hover thrust (thrust_max). NOMINAL values come from {base_name} and must be\n\
         # measured or identified: mass and inertia (weigh it), arm length, drag (`whiskerd sysid drag`),\n\
         # the thrust scale (`whiskerd sysid thrust`), the whiskers' coefficients (`whiskerd sysid\n\
         # whiskers`) and their mounting.\n",
        af.frame
    );
    for n in &af.notes {
        let _ = writeln!(text, "# Note: {n}.");
    }
    let _ = write!(
        text,
        "\n[vehicle]\n\
         name = {:?}\n\
         mass = {:?}                       # [kg] NOMINAL: weigh the vehicle\n\
         inertia = {:?}   # [kg m^2] NOMINAL ({base_name})\n\
         gravity = {:?}\n\
         air_density = {:?}\n\n\
         [drag]\n\
         mu1 = {:?}                        # [N/(m/s)] {mu1_src}\n\
         mu2 = {:?}                        # [N/(m/s)^2] {mu2_src}\n\
         rotor_drag_coeff = {:?}           # [N/(N m/s)] {k_src}\n\
         quadratic = {:?}          # {quad_src}\n\n",
        format!("{} (from the autopilot)", af.frame),
        cfg.vehicle.mass,
        cfg.vehicle.inertia,
        cfg.vehicle.gravity,
        cfg.vehicle.air_density,
        cfg.drag.mu1,
        cfg.drag.mu2,
        cfg.drag.rotor_drag_coeff,
        match cfg.drag.quadratic {
            crate::config::QuadraticDrag::Isotropic => "isotropic",
            crate::config::QuadraticDrag::BodyAxes => "body_axes",
        },
    );
    text.push_str("# Rotors in the autopilot's motor order.\n");
    text.push_str(&rotor_text);
    #[derive(serde::Serialize)]
    struct Rest<'a> {
        whiskers: &'a [crate::config::WhiskerConfig],
        filter: &'a crate::config::FilterConfig,
        sensors: &'a crate::sensor::settings::SensorsConfig,
        daemon: &'a crate::config::DaemonConfig,
    }
    let _ = write!(
        text,
        "\n# Whiskers, filter tuning and sensor settings copied from {base_name} (NOMINAL: whisker\n\
         # mounting and coeff c_i must match this vehicle; `whiskerd sysid whiskers`). The thrust\n\
         # scale starts at 1: thrust_max above already holds the autopilot's hover thrust.\n\
         # [daemon]: the autopilot link this configuration was read from.\n"
    );
    text.push_str(&toml::to_string(&Rest {
        whiskers: &cfg.whiskers,
        filter: &cfg.filter,
        sensors: &cfg.sensors,
        daemon: &cfg.daemon,
    })?);
    Config::from_toml_str(&text, "configure output")?;
    Ok(text)
}

/// Why the autopilot's parameters could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The connection string does not parse.
    #[error(transparent)]
    Endpoint(#[from] crate::link::EndpointError),
    /// No flight controller's HEARTBEAT within the time.
    #[error("no autopilot heard within {0:?}")]
    NoAutopilot(std::time::Duration),
    /// The autopilot was heard but the reading did not end within the time.
    #[error("the autopilot's parameters were not read within {0:?}")]
    Timeout(std::time::Duration),
    /// The link task stopped.
    #[error("the autopilot link ended")]
    LinkEnded,
}

/// Connects to `url` (a connection string as in `[daemon] autopilot`), waits for the
/// autopilot and reads its parameters (no streams are requested). Needs a tokio runtime
/// with time and I/O.
pub async fn read_params(
    url: &str,
    timeout: std::time::Duration,
) -> Result<AutopilotParams, ReadError> {
    use crate::link::{self, LinkConfig, LinkEvent, LinkRole};
    let ep: link::Endpoint = url.parse()?;
    let mut lc = LinkConfig::autopilot(ep);
    if let LinkRole::Autopilot {
        request_streams, ..
    } = &mut lc.role
    {
        *request_streams = false;
    }
    let mut h = link::spawn(lc);
    let deadline = tokio::time::Instant::now() + timeout;
    let mut detected = false;
    let r = loop {
        match tokio::time::timeout_at(deadline, h.events.recv()).await {
            Err(_) if detected => break Err(ReadError::Timeout(timeout)),
            Err(_) => break Err(ReadError::NoAutopilot(timeout)),
            Ok(None) => break Err(ReadError::LinkEnded),
            Ok(Some(LinkEvent::AutopilotDetected(_))) => detected = true,
            Ok(Some(LinkEvent::Params(p))) => break Ok(p),
            Ok(Some(_)) => {}
        }
    };
    h.shutdown().await;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Config {
        Config::from_toml_str(include_str!("../config/hexarotor.toml"), "h.toml").unwrap()
    }

    /// An ArduCopter hexa X as SITL's defaults have it (with a non-trivial spin range).
    fn ap_hexa() -> AutopilotParams {
        let mut p = AutopilotParams::new(Autopilot::ArduPilot);
        for (k, v) in [
            ("FRAME_CLASS", 2.0),
            ("FRAME_TYPE", 1.0),
            ("MOT_PWM_MIN", 1000.0),
            ("MOT_PWM_MAX", 2000.0),
            ("MOT_SPIN_MIN", 0.15),
            ("MOT_SPIN_MAX", 0.95),
            ("MOT_SPIN_ARM", 0.10),
            ("MOT_THST_EXPO", 0.65),
            ("MOT_THST_HOVER", 0.39),
            ("EK3_DRAG_BCOEF_X", 0.0),
            ("EK3_DRAG_BCOEF_Y", 0.0),
            ("EK3_DRAG_MCOEF", 0.0),
        ] {
            p.set(k, v);
        }
        for ch in 1..=16 {
            let f = if ch <= 6 { 32.0 + f64::from(ch) } else { 0.0 };
            p.set(&format!("SERVO{ch}_FUNCTION"), f);
        }
        p
    }

    #[test]
    fn a_measured_arm_places_the_rotors_the_autopilot_gives_only_directions_of() {
        let af = Airframe::from_params(&ap_hexa()).unwrap();
        let load = |m: Measured| {
            let text = starting_config(&af, &shipped(), "b", "tcpout:127.0.0.1:5760", m).unwrap();
            (Config::from_toml_str(&text, "c.toml").unwrap(), text)
        };
        let (cfg, text) = load(Measured {
            mass: Some(3.0),
            arm_length: Some(0.35),
        });
        for (r, want_deg) in cfg
            .rotors
            .iter()
            .zip([90.0, -90.0, -30.0, 150.0, 30.0, -150.0])
        {
            let [x, y, _] = r.position_b;
            assert!((x.hypot(y) - 0.35).abs() < 1e-5, "{:?}", r.position_b);
            let deg: f64 = y.atan2(x).to_degrees();
            assert!((deg - want_deg).abs() < 1e-3, "{deg} vs {want_deg}");
        }
        assert_eq!(cfg.vehicle.mass, 3.0);
        assert!(text.contains("MEASURED arm 0.350 m"), "{text}");
        // Without it: the base's mean arm, marked as assumed.
        let (cfg, text) = load(Measured::default());
        assert!((cfg.rotors[0].position_b[1] - 0.25).abs() < 1e-9);
        assert!(text.contains("ASSUMED arm 0.250 m"), "{text}");
    }

    #[test]
    fn ardupilot_thrust_curve_translation() {
        let af = Airframe::from_params(&ap_hexa()).unwrap();
        assert_eq!(af.rotors.len(), 6);
        // PWM at zero thrust: spin min; at full thrust: spin max.
        assert_eq!(af.rotors[0].pwm_range, Some((1150.0, 1950.0)));
        assert_eq!(af.thrust_model_factor, Some(0.65));
        // The translated model reproduces ArduPilot's output for every thrust demand:
        // pwm(t) = PWM_MIN + (PWM_MAX - PWM_MIN)(SPIN_MIN + (SPIN_MAX - SPIN_MIN) c(t)),
        // (1-e) c + e c^2 = t; the config model's thrust at that pwm must be t.
        let text = starting_config(
            &af,
            &shipped(),
            "base",
            "tcpout:127.0.0.1:5760",
            Measured::default(),
        )
        .unwrap();
        let cfg = Config::from_toml_str(&text, "out.toml").unwrap();
        let m = crate::model::RotorModel::from_config(&cfg).unwrap();
        let e: f64 = 0.65;
        for &t in &[0.0, 0.05, 0.2, 0.39, 0.7, 1.0] {
            let c = ((e - 1.0) + ((1.0 - e).powi(2) + 4.0 * e * t).sqrt()) / (2.0 * e);
            let pwm = 1000.0 + 1000.0 * (0.15 + 0.8 * c);
            let (u, _) = m.throttle_from_pwm(0, pwm).unwrap();
            let rel = m.thrust(0, u) / cfg.rotors[0].thrust_max;
            assert!((rel - t).abs() < 1e-9, "t {t}: model {rel}");
        }
        // Hover: 6 T_max 0.39 = m g.
        let weight = cfg.vehicle.mass * cfg.vehicle.gravity;
        assert!((6.0 * cfg.rotors[0].thrust_max * 0.39 - weight).abs() < 1e-3);
        // The geometry equals the shipped hexa X (which follows ArduPilot's motor order).
        let ship = shipped();
        for (a, b) in cfg.rotors.iter().zip(ship.rotors.iter()) {
            assert_eq!(a.spin, b.spin);
            assert_eq!(a.output_channel, b.output_channel);
            for k in 0..3 {
                assert!((a.position_b[k] - b.position_b[k]).abs() < 1e-5);
            }
        }
        // And the written config passes its own check.
        assert_eq!(check(&cfg, &af), Vec::new());
    }

    #[test]
    fn check_names_rotor_count_mapping_pwm_and_curve() {
        // A quad X ArduCopter against the shipped hexa config.
        let mut p = ap_hexa();
        p.set("FRAME_CLASS", 1.0);
        for ch in 5..=6 {
            p.set(&format!("SERVO{ch}_FUNCTION"), 0.0);
        }
        let af = Airframe::from_params(&p).unwrap();
        let f = check(&shipped(), &af);
        let text: Vec<String> = f.iter().map(|x| x.to_string()).collect();
        assert_eq!(
            text[0],
            "rotors: config has 6 rotors, autopilot has 4 (ArduCopter FRAME_CLASS 1 (quad), FRAME_TYPE 1 (X))"
        );
        assert!(
            text.iter().any(|t| t.starts_with(
                "rotors[4].output_channel: channel 5: the autopilot drives no motor there"
            )),
            "{text:#?}"
        );
        assert!(
            text.iter()
                .any(|t| t.starts_with("rotors[0].position_b: at 90 deg")),
            "{text:#?}"
        );
        assert!(text.iter().any(|t| t == "rotors[0,1,2,3].pwm_min/pwm_max: 1000-2000 us, the autopilot's zero-to-full-thrust range is 1150-1950 us (MOT_PWM_MIN/MAX with MOT_SPIN_MIN/MAX)"), "{text:#?}");
        assert!(
            text.iter()
                .any(|t| t
                    .contains("thrust_model_factor: 0.5, the autopilot's thrust curve has 0.650")),
            "{text:#?}"
        );
        // A hexa whose only fault is the PWM range of one rotor.
        let af6 = Airframe::from_params(&ap_hexa()).unwrap();
        let mut cfg = Config::from_toml_str(
            &starting_config(
                &af6,
                &shipped(),
                "b",
                "udpin:0.0.0.0:14540",
                Measured::default(),
            )
            .unwrap(),
            "x",
        )
        .unwrap();
        cfg.rotors[2].pwm_max = 1900;
        let f = check(&cfg, &af6);
        assert_eq!(f.len(), 1, "{f:#?}");
        assert_eq!(f[0].key, "rotors[2].pwm_min/pwm_max");
        // Swapped channels and a reversed spin.
        cfg.rotors[2].pwm_max = 1950;
        cfg.rotors[0].output_channel = 2;
        cfg.rotors[1].output_channel = 1;
        cfg.rotors[3].spin = Spin::Cw;
        let keys: Vec<String> = check(&cfg, &af6).into_iter().map(|f| f.key).collect();
        assert_eq!(
            keys,
            [
                "rotors[0].output_channel",
                "rotors[1].output_channel",
                "rotors[3].spin"
            ]
        );
        // A thrust curve that hovers 30 % off.
        cfg.rotors[3].spin = Spin::Ccw;
        cfg.rotors[0].output_channel = 1;
        cfg.rotors[1].output_channel = 2;
        cfg.vehicle.mass *= 1.3;
        let f = check(&cfg, &af6);
        assert_eq!(f.len(), 1);
        assert!(
            f[0].message.contains("thrust_scale.initial = 1.30"),
            "{}",
            f[0]
        );
    }

    #[test]
    fn px4_airframe_from_control_allocation() {
        let mut p = AutopilotParams::new(Autopilot::Px4);
        // PX4's quad X (SIH): rotor 0 front right CCW, 1 rear left CCW, 2 front left CW,
        // 3 rear right CW.
        let rot = [
            (0.15, 0.25, 0.05),
            (-0.15, -0.19, 0.05),
            (0.15, -0.22, -0.05),
            (-0.15, 0.2, -0.05),
        ];
        p.set("CA_ROTOR_COUNT", 4.0);
        for (i, (x, y, km)) in rot.iter().enumerate() {
            p.set(&format!("CA_ROTOR{i}_PX"), *x);
            p.set(&format!("CA_ROTOR{i}_PY"), *y);
            p.set(&format!("CA_ROTOR{i}_PZ"), 0.0);
            p.set(&format!("CA_ROTOR{i}_KM"), *km);
        }
        for ch in 1..=8u8 {
            let f = if ch <= 4 { 100.0 + f64::from(ch) } else { 0.0 };
            p.set(&format!("PWM_MAIN_FUNC{ch}"), f);
            if ch <= 4 {
                p.set(&format!("PWM_MAIN_MIN{ch}"), 1100.0);
                p.set(&format!("PWM_MAIN_MAX{ch}"), 1900.0);
            }
        }
        p.set("THR_MDL_FAC", 0.3);
        p.set("MPC_THR_HOVER", 0.5);
        let af = Airframe::from_params(&p).unwrap();
        assert_eq!(af.rotors[1].spin, Spin::Ccw);
        assert_eq!(af.rotors[2].spin, Spin::Cw);
        assert_eq!(af.rotors[3].pwm_range, Some((1100.0, 1900.0)));
        let text = starting_config(
            &af,
            &shipped(),
            "b",
            "udpin:0.0.0.0:14540",
            Measured {
                mass: Some(1.5),
                ..Default::default()
            },
        )
        .unwrap();
        let cfg = Config::from_toml_str(&text, "x").unwrap();
        assert_eq!(cfg.rotors.len(), 4);
        assert_eq!(cfg.rotors[2].position_b, [0.15, -0.22, 0.0]);
        assert_eq!((cfg.rotors[0].pwm_min, cfg.rotors[0].pwm_max), (1100, 1900));
        assert_eq!(cfg.rotors[0].thrust_model_factor, 0.3);
        assert!((cfg.rotors[0].yaw_torque_coeff - 0.05).abs() < 1e-12);
        assert!((4.0 * cfg.rotors[0].thrust_max * 0.5 - 1.5 * 9.80665).abs() < 1e-3);
        assert_eq!(cfg.daemon.autopilot, "udpin:0.0.0.0:14540");
        assert_eq!(check(&cfg, &af), Vec::new());
        // PX4 SITL has no PWM_MAIN_MINn/MAXn: the range is not checked, configure writes
        // PX4's default and says so.
        let mut sitl = p.clone();
        for ch in 1..=4 {
            sitl.values.remove(&format!("PWM_MAIN_MIN{ch}"));
            sitl.values.remove(&format!("PWM_MAIN_MAX{ch}"));
        }
        let af_sitl = Airframe::from_params(&sitl).unwrap();
        assert_eq!(af_sitl.rotors[0].pwm_range, None);
        assert!(af_sitl
            .notes
            .iter()
            .any(|n| n.starts_with("PWM_MAIN_MIN1/MAX1 not read")));
        let text = starting_config(
            &af_sitl,
            &shipped(),
            "b",
            "udpin:0.0.0.0:14540",
            Measured::default(),
        )
        .unwrap();
        assert!(
            text.contains("pwm_min = 1000                     # [us] NOMINAL"),
            "{text}"
        );
        let c = Config::from_toml_str(&text, "x").unwrap();
        assert!(check(&c, &af_sitl).is_empty());
        // The hexa config against it: count first, geometry per rotor.
        let f = check(&shipped(), &af);
        assert_eq!(
            f[0].message,
            "config has 6 rotors, autopilot has 4 (PX4 CA_ROTOR_COUNT 4)"
        );
    }

    #[test]
    fn unknown_or_silent_autopilots_are_errors() {
        let mut p = AutopilotParams::new(Autopilot::ArduPilot);
        p.no_answer = true;
        assert_eq!(Airframe::from_params(&p), Err(AirframeError::NoAnswer));
        let mut p = ap_hexa();
        p.set("FRAME_CLASS", 5.0);
        assert!(matches!(
            Airframe::from_params(&p),
            Err(AirframeError::UnknownFrame(_))
        ));
        let mut p = ap_hexa();
        p.values.remove("FRAME_CLASS");
        assert_eq!(
            Airframe::from_params(&p),
            Err(AirframeError::Missing("FRAME_CLASS"))
        );
    }

    /// The EKF's drag model, where set, replaces the base's whole drag model: SITL's
    /// suggested coefficients for its 3 kg model (BCOEF 17.209 kg/m², MCOEF 0.209 /s) give
    /// μ2 = m ρ / (2 BCOEF), k_rd = MCOEF / g and no other linear term; unset (all zero),
    /// the base's model is kept.
    #[test]
    fn ekf_drag_model_replaces_the_base_drag() {
        // `configure --mass 3.0` on the autopilot's parameters `p`.
        let configure = |p: &AutopilotParams| {
            let text = starting_config(
                &Airframe::from_params(p).unwrap(),
                &shipped(),
                "base",
                "tcpout:127.0.0.1:5760",
                Measured {
                    mass: Some(3.0),
                    ..Default::default()
                },
            )
            .unwrap();
            Config::from_toml_str(&text, "c.toml").unwrap()
        };
        let mut p = ap_hexa();
        let nominal = configure(&p);
        let d = |c: &Config| (c.drag.mu1, c.drag.mu2, c.drag.rotor_drag_coeff);
        assert_eq!(d(&nominal), d(&shipped()));
        p.set("EK3_DRAG_BCOEF_X", 17.209);
        p.set("EK3_DRAG_BCOEF_Y", 17.209);
        p.set("EK3_DRAG_MCOEF", 0.209);
        let cfg = configure(&p);
        let rho = shipped().vehicle.air_density;
        assert_eq!(cfg.drag.mu1, 0.0);
        assert!((cfg.drag.mu2 - 3.0 * rho / (2.0 * 17.209)).abs() < 1e-6);
        assert!((cfg.drag.rotor_drag_coeff - 0.209 / shipped().vehicle.gravity).abs() < 1e-6);
        // In the EKF's form: per body axis (the base's is the paper's isotropic form).
        assert_eq!(
            nominal.drag.quadratic,
            crate::config::QuadraticDrag::Isotropic
        );
        assert_eq!(cfg.drag.quadratic, crate::config::QuadraticDrag::BodyAxes);
        // Momentum drag only: no bluff-body term either.
        p.set("EK3_DRAG_BCOEF_X", 0.0);
        p.set("EK3_DRAG_BCOEF_Y", 0.0);
        let cfg = configure(&p);
        assert_eq!((cfg.drag.mu1, cfg.drag.mu2), (0.0, 0.0));
        assert!(cfg.drag.rotor_drag_coeff > 0.02);
    }
}
