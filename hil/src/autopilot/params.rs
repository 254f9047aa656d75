//! The mock autopilot's parameters: what PX4 or ArduPilot would hold for the simulated
//! vehicle, answered over the MAVLink parameter protocol (PARAM_REQUEST_READ by name or
//! index, PARAM_REQUEST_LIST) with each stack's encoding of integers in PARAM_VALUE's
//! float field (PX4 bytewise, ArduPilot converted; [`whiskerd::link::params::ParamEncoding`]).
//!
//! The values describe the vehicle config the world was built from (frame, output
//! mapping, PWM range, thrust-curve shape: what the autopilot was set up with) and the
//! simulated truth where an autopilot learns it in flight (the hover thrust, from the
//! truth rotors and mass, as ArduPilot's MOT_THST_HOVER learning and PX4's hover-thrust
//! estimator converge to).
//!
//! - ArduPilot: FRAME_CLASS/FRAME_TYPE from the rotor count and the first rotor's
//!   direction (AP_MotorsMatrix's motor order), SERVOn_FUNCTION 33+k for motor k+1 on
//!   channel n, MOT_PWM_MIN/MAX the configured PWM range with MOT_SPIN_MIN 0 and
//!   MOT_SPIN_MAX 1 (the simulated ESCs produce thrust from the range's bottom), MOT_SPIN_ARM
//!   0, MOT_THST_EXPO the configured curve shape, MOT_THST_HOVER, EK3_DRAG_* 0 (unset).
//! - PX4: CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ, CA_ROTORn_KM (+k_m counter-clockwise, −k_m
//!   clockwise), PWM_MAIN_FUNCn 101+k, PWM_MAIN_MINn/MAXn, THR_MDL_FAC, MPC_THR_HOVER,
//!   EKF2_DRAG_CTRL 0 with PX4's default EKF2_BCOEF_X/Y 100 and EKF2_MCOEF 0.15.

use crate::truth::TruthVehicle;
use crate::vehicle::VehicleParams;
use whiskerd::config::Spin;
use whiskerd::dialect::*;
use whiskerd::link::params::ParamEncoding;
use whiskerd::link::streams::Autopilot;

use super::profile::ProfileKind;

/// One parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Name (at most 16 characters).
    pub name: String,
    /// Value.
    pub value: f64,
    /// Its MAVLink type.
    pub ty: MavParamType,
}

/// The parameter set of one mock autopilot.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamTable {
    encoding: ParamEncoding,
    params: Vec<Param>,
}

impl Default for ParamTable {
    fn default() -> Self {
        Self::empty(ProfileKind::Px4)
    }
}

/// The throttle (actuator) at which the truth rotors carry the truth weight.
fn truth_hover_actuator(truth: &VehicleParams) -> f64 {
    let weight = truth.mass * truth.gravity;
    let total = |a: f64| -> f64 {
        truth
            .rotors
            .iter()
            .map(|r| r.thrust_max * ((1.0 - r.curve_factor) * a + r.curve_factor * a * a))
            .sum()
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if total(mid) < weight {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

impl ParamTable {
    /// No parameters (requests go unanswered, as for an unknown name).
    pub fn empty(kind: ProfileKind) -> Self {
        let encoding = match kind {
            ProfileKind::Px4 => ParamEncoding::of(Autopilot::Px4),
            ProfileKind::ArduPilot => ParamEncoding::of(Autopilot::ArduPilot),
        };
        Self {
            encoding,
            params: Vec::new(),
        }
    }

    /// The parameters `kind` would hold for the vehicle `cfg` flying as `truth`.
    pub fn for_vehicle(kind: ProfileKind, cfg: &TruthVehicle, truth: &VehicleParams) -> Self {
        let mut t = Self::empty(kind);
        let a_h = truth_hover_actuator(truth);
        let f_cfg = cfg.rotors.first().map_or(0.0, |r| r.thrust_model_factor);
        // The autopilot's hover thrust demand: its own curve at the real hover actuator.
        let hover = (1.0 - f_cfg) * a_h + f_cfg * a_h * a_h;
        use MavParamType as T;
        match kind {
            ProfileKind::ArduPilot => {
                let n = cfg.rotors.len();
                let first = cfg.rotors.first();
                let angle =
                    first.map_or(0.0, |r| r.position_b[1].atan2(r.position_b[0]).to_degrees());
                let near = |a: f64| (angle - a).abs() < 5.0;
                let class = match n {
                    4 => 1.0,
                    6 => 2.0,
                    8 => 3.0,
                    12 => 14.0,
                    _ => 15.0, // scripting matrix: no built-in geometry
                };
                let ty = match n {
                    4 if near(45.0) && first.is_some_and(|r| r.spin == Spin::Cw) => 3.0,
                    4 if near(90.0) => 0.0,
                    6 | 8 if near(0.0) => 0.0,
                    _ => 1.0,
                };
                t.push("FRAME_CLASS", class, T::MAV_PARAM_TYPE_INT8);
                t.push("FRAME_TYPE", ty, T::MAV_PARAM_TYPE_INT8);
                let (lo, hi) = first.map_or((1000, 2000), |r| (r.pwm_min, r.pwm_max));
                t.push("MOT_PWM_MIN", f64::from(lo), T::MAV_PARAM_TYPE_INT16);
                t.push("MOT_PWM_MAX", f64::from(hi), T::MAV_PARAM_TYPE_INT16);
                t.push("MOT_SPIN_ARM", 0.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("MOT_SPIN_MIN", 0.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("MOT_SPIN_MAX", 1.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("MOT_THST_EXPO", f_cfg, T::MAV_PARAM_TYPE_REAL32);
                t.push("MOT_THST_HOVER", hover, T::MAV_PARAM_TYPE_REAL32);
                t.push("EK3_DRAG_BCOEF_X", 0.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("EK3_DRAG_BCOEF_Y", 0.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("EK3_DRAG_MCOEF", 0.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("RC3_MIN", 1100.0, T::MAV_PARAM_TYPE_INT16);
                t.push("RC3_MAX", 1900.0, T::MAV_PARAM_TYPE_INT16);
                for ch in 1..=16u8 {
                    let f = cfg
                        .rotors
                        .iter()
                        .position(|r| r.output_channel == ch)
                        .map_or(0.0, |i| {
                            if i < 8 {
                                33.0 + i as f64
                            } else {
                                74.0 + i as f64
                            }
                        });
                    t.push(&format!("SERVO{ch}_FUNCTION"), f, T::MAV_PARAM_TYPE_INT16);
                }
                t.push("SYSID_THISMAV", 1.0, T::MAV_PARAM_TYPE_INT16);
            }
            ProfileKind::Px4 => {
                t.push(
                    "CA_ROTOR_COUNT",
                    cfg.rotors.len() as f64,
                    T::MAV_PARAM_TYPE_INT32,
                );
                for (i, r) in cfg.rotors.iter().enumerate() {
                    let [x, y, z] = r.position_b;
                    t.push(&format!("CA_ROTOR{i}_PX"), x, T::MAV_PARAM_TYPE_REAL32);
                    t.push(&format!("CA_ROTOR{i}_PY"), y, T::MAV_PARAM_TYPE_REAL32);
                    t.push(&format!("CA_ROTOR{i}_PZ"), z, T::MAV_PARAM_TYPE_REAL32);
                    let km = match r.spin {
                        Spin::Ccw => r.yaw_torque_coeff,
                        Spin::Cw => -r.yaw_torque_coeff,
                    };
                    t.push(&format!("CA_ROTOR{i}_KM"), km, T::MAV_PARAM_TYPE_REAL32);
                }
                for ch in 1..=8u8 {
                    let rotor = cfg
                        .rotors
                        .iter()
                        .enumerate()
                        .find(|(_, r)| r.output_channel == ch);
                    let f = rotor.map_or(0.0, |(i, _)| 101.0 + i as f64);
                    t.push(&format!("PWM_MAIN_FUNC{ch}"), f, T::MAV_PARAM_TYPE_INT32);
                    let (lo, hi) = rotor.map_or((1000, 2000), |(_, r)| (r.pwm_min, r.pwm_max));
                    t.push(
                        &format!("PWM_MAIN_MIN{ch}"),
                        f64::from(lo),
                        T::MAV_PARAM_TYPE_INT32,
                    );
                    t.push(
                        &format!("PWM_MAIN_MAX{ch}"),
                        f64::from(hi),
                        T::MAV_PARAM_TYPE_INT32,
                    );
                }
                t.push("THR_MDL_FAC", f_cfg, T::MAV_PARAM_TYPE_REAL32);
                t.push("MPC_THR_HOVER", hover, T::MAV_PARAM_TYPE_REAL32);
                t.push("EKF2_DRAG_CTRL", 0.0, T::MAV_PARAM_TYPE_INT32);
                t.push("EKF2_BCOEF_X", 100.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("EKF2_BCOEF_Y", 100.0, T::MAV_PARAM_TYPE_REAL32);
                t.push("EKF2_MCOEF", 0.15, T::MAV_PARAM_TYPE_REAL32);
                t.push("MAV_SYS_ID", 1.0, T::MAV_PARAM_TYPE_INT32);
            }
        }
        t
    }

    fn push(&mut self, name: &str, value: f64, ty: MavParamType) {
        debug_assert!(name.len() <= 16, "{name}");
        self.params.push(Param {
            name: name.to_string(),
            value,
            ty,
        });
    }

    /// Sets (or adds, as REAL32) a parameter (test control: a misconfigured autopilot).
    pub fn set(&mut self, name: &str, value: f64) {
        match self.params.iter_mut().find(|p| p.name == name) {
            Some(p) => p.value = value,
            None => self.push(name, value, MavParamType::MAV_PARAM_TYPE_REAL32),
        }
    }

    /// Removes a parameter (test control: a firmware without it).
    pub fn remove(&mut self, name: &str) {
        self.params.retain(|p| p.name != name);
    }

    /// The parameter called `name`.
    pub fn get(&self, name: &str) -> Option<&Param> {
        self.params.iter().find(|p| p.name == name)
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// No parameters.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// PARAM_VALUE for parameter `index`.
    pub fn value_message(&self, index: usize) -> Option<MavMessage> {
        let p = self.params.get(index)?;
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.encoding.encode(p.value, p.ty),
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: p.name.as_str().into(),
            param_type: p.ty,
        }))
    }

    /// The answer to PARAM_REQUEST_READ: by name when `param_index` is −1, else by index;
    /// nothing for an unknown one.
    pub fn read(&self, r: &PARAM_REQUEST_READ_DATA) -> Option<MavMessage> {
        let index = if r.param_index < 0 {
            let name = whiskerd::link::params::param_name(&r.param_id)?;
            self.params.iter().position(|p| p.name == name)?
        } else {
            r.param_index as usize
        };
        self.value_message(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::TruthConfig;

    fn hexa() -> TruthVehicle {
        TruthVehicle::hexa_guarded().unwrap()
    }

    #[test]
    fn hover_thrust_is_the_truth_weight_on_the_autopilot_curve() {
        let cfg = hexa();
        let truth = TruthConfig {
            thrust_scale: 0.9,
            ..TruthConfig::default()
        };
        let v = VehicleParams::from_truth(&cfg, &truth).unwrap();
        let t = ParamTable::for_vehicle(ProfileKind::ArduPilot, &cfg, &v);
        let h = t.get("MOT_THST_HOVER").unwrap().value;
        // Same curve shape: the demand is the weight over the real full thrust,
        // 1.31 g / (0.9 * 6 * 5.5) = 0.4326.
        assert!((h - 1.31 * 9.80665 / (0.9 * 33.0)).abs() < 1e-9, "{h}");
        assert_eq!(t.get("FRAME_CLASS").unwrap().value, 2.0);
        assert_eq!(t.get("FRAME_TYPE").unwrap().value, 1.0);
        assert_eq!(t.get("SERVO6_FUNCTION").unwrap().value, 38.0);
        assert_eq!(t.get("SERVO7_FUNCTION").unwrap().value, 0.0);
    }

    #[test]
    fn px4_answers_by_name_and_index_with_bytewise_integers() {
        let cfg = hexa();
        let v = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        let t = ParamTable::for_vehicle(ProfileKind::Px4, &cfg, &v);
        let req = |name: &str, index: i16| PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        };
        let Some(MavMessage::PARAM_VALUE(p)) = t.read(&req("CA_ROTOR_COUNT", -1)) else {
            panic!("no answer");
        };
        assert_eq!(p.param_value.to_bits(), 6);
        assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(p.param_index, 0);
        assert_eq!(usize::from(p.param_count), t.len());
        let Some(MavMessage::PARAM_VALUE(k)) = t.read(&req("", 4)) else {
            panic!("no answer by index");
        };
        assert_eq!(
            whiskerd::link::params::param_name(&k.param_id).unwrap(),
            "CA_ROTOR0_KM"
        );
        // Motor 1 of the shipped hexa spins clockwise: negative moment coefficient.
        assert!((f64::from(k.param_value) + 0.016).abs() < 1e-7);
        assert!(t.read(&req("NO_SUCH_PARAM", -1)).is_none());
    }
}
