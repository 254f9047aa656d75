//! Reading the autopilot's own parameters with the MAVLink parameter protocol
//! (PARAM_REQUEST_READ by name, PARAM_VALUE), for the vehicle-configuration check and
//! `whiskerd configure`.
//!
//! **Value encoding.** PARAM_VALUE carries every value in a float field; MAV_PARAM_TYPE
//! says what it is. The two stacks put integers there differently
//! (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE / `_C_CAST`):
//! - PX4 copies the integer's bytes into the float (an INT32 of 4 arrives as the float
//!   whose bit pattern is 0x0000_0004, a denormal);
//! - ArduPilot converts the integer to float (`(float)4` = 4.0).
//!
//! [`ParamEncoding`] decodes both; reading an INT32 the wrong way gives nonsense (4 read as
//! bytes of 4.0 is 1 082 130 432), which is why the encoding follows the autopilot kind.
//!
//! **Requests.** [`ParamReader`] keeps a few PARAM_REQUEST_READ in flight, retries each
//! name every `retry_us` up to `max_attempts` times and then books it as missing (a name
//! this firmware does not have: stacks answer unknown names with nothing). Some names are
//! only known after others arrive (PX4's `CA_ROTORn_*` after `CA_ROTOR_COUNT`, ArduPilot's
//! `RC3_MIN`/`RC3_MAX` when `MOT_PWM_MIN` is 0). If the autopilot answers none of the
//! first requests at all it does not speak the protocol (or drops our requests): the rest
//! is not asked for. Either way the reader ends, and the daemon estimates regardless.
//!
//! Pure logic over integer microseconds on the daemon's clock, like the stream requester.

use super::streams::Autopilot;
use crate::dialect::{self as d, MavMessage};
use std::collections::{BTreeMap, VecDeque};

/// How a stack puts integer parameters into PARAM_VALUE's float field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamEncoding {
    /// The integer's bytes in the float's bytes (PX4).
    Bytewise,
    /// The integer converted to float (ArduPilot, and what the spec assumes otherwise).
    CCast,
}

impl ParamEncoding {
    /// The encoding `kind` uses.
    pub fn of(kind: Autopilot) -> Self {
        match kind {
            Autopilot::Px4 => ParamEncoding::Bytewise,
            _ => ParamEncoding::CCast,
        }
    }

    /// The value of a PARAM_VALUE field `value` of type `ty`; `None` for a type that does
    /// not fit in the float field (64-bit) or a non-finite float.
    pub fn decode(self, value: f32, ty: d::MavParamType) -> Option<f64> {
        use d::MavParamType as T;
        let bits = value.to_bits();
        let v = match (self, ty) {
            // The shortest decimal that reads back as this f32 (0.65, not 0.649999976…):
            // the value the user typed into the autopilot.
            (_, T::MAV_PARAM_TYPE_REAL32) => value.to_string().parse().unwrap_or(f64::NAN),
            (ParamEncoding::CCast, T::MAV_PARAM_TYPE_UINT8 | T::MAV_PARAM_TYPE_INT8)
            | (ParamEncoding::CCast, T::MAV_PARAM_TYPE_UINT16 | T::MAV_PARAM_TYPE_INT16)
            | (ParamEncoding::CCast, T::MAV_PARAM_TYPE_UINT32 | T::MAV_PARAM_TYPE_INT32) => {
                f64::from(value)
            }
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT8) => f64::from(bits as u8),
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_INT8) => f64::from(bits as u8 as i8),
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT16) => f64::from(bits as u16),
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_INT16) => f64::from(bits as u16 as i16),
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT32) => f64::from(bits),
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_INT32) => f64::from(bits as i32),
            _ => return None,
        };
        v.is_finite().then_some(v)
    }

    /// The float field for `value` of type `ty` (the inverse of [`Self::decode`] for
    /// values the type holds; integers are rounded).
    pub fn encode(self, value: f64, ty: d::MavParamType) -> f32 {
        use d::MavParamType as T;
        let int = value.round();
        match (self, ty) {
            (_, T::MAV_PARAM_TYPE_REAL32 | T::MAV_PARAM_TYPE_REAL64) => value as f32,
            (ParamEncoding::CCast, _) => int as f32,
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT8) => {
                f32::from_bits(u32::from(int as u8))
            }
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_INT8) => {
                f32::from_bits(u32::from(int as i8 as u8))
            }
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT16) => {
                f32::from_bits(u32::from(int as u16))
            }
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_INT16) => {
                f32::from_bits(u32::from(int as i16 as u16))
            }
            (ParamEncoding::Bytewise, T::MAV_PARAM_TYPE_UINT32) => f32::from_bits(int as u32),
            (ParamEncoding::Bytewise, _) => f32::from_bits(int as i32 as u32),
        }
    }
}

/// The parameter name of a PARAM_* message's `param_id` (up to 16 bytes, NUL-padded, not
/// NUL-terminated when 16 long); `None` if it is not ASCII.
pub fn param_name(id: &[u8; 16]) -> Option<String> {
    let n = id.iter().position(|&b| b == 0).unwrap_or(16);
    let s = &id[..n];
    (s.is_ascii() && !s.is_empty()).then(|| String::from_utf8_lossy(s).into_owned())
}

/// PARAM_REQUEST_READ of `name` (by name: `param_index` −1).
pub fn request_read(target_system: u8, target_component: u8, name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(d::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system,
        target_component,
        param_id: name.into(),
    })
}

/// The autopilot parameters the daemon reads first, per stack (more follow from their
/// values, see [`follow_ups`]).
pub fn initial_names(kind: Autopilot) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    match kind {
        Autopilot::ArduPilot => {
            for n in [
                "FRAME_CLASS",
                "FRAME_TYPE",
                "MOT_PWM_MIN",
                "MOT_PWM_MAX",
                "MOT_SPIN_MIN",
                "MOT_SPIN_MAX",
                "MOT_SPIN_ARM",
                "MOT_THST_EXPO",
                "MOT_THST_HOVER",
                "EK3_DRAG_BCOEF_X",
                "EK3_DRAG_BCOEF_Y",
                "EK3_DRAG_MCOEF",
            ] {
                v.push(n.into());
            }
            for ch in 1..=16 {
                v.push(format!("SERVO{ch}_FUNCTION"));
            }
        }
        Autopilot::Px4 => {
            for n in [
                "CA_ROTOR_COUNT",
                "THR_MDL_FAC",
                "MPC_THR_HOVER",
                "EKF2_BCOEF_X",
                "EKF2_BCOEF_Y",
                "EKF2_MCOEF",
                "EKF2_DRAG_CTRL",
            ] {
                v.push(n.into());
            }
            for ch in 1..=PX4_MAIN_CHANNELS {
                v.push(format!("PWM_MAIN_FUNC{ch}"));
            }
        }
        Autopilot::Other(_) => {}
    }
    v
}

/// PX4 output channels whose function is read (`PWM_MAIN_FUNC1..8`).
pub const PX4_MAIN_CHANNELS: u8 = 8;

/// The largest rotor count read from PX4's control allocation.
pub const MAX_PX4_ROTORS: usize = 12;

/// Names to read once `name` is known to be `value`.
pub fn follow_ups(kind: Autopilot, name: &str, value: f64) -> Vec<String> {
    match kind {
        Autopilot::Px4 if name == "CA_ROTOR_COUNT" => {
            let n = (value.max(0.0) as usize).min(MAX_PX4_ROTORS);
            (0..n)
                .flat_map(|i| ["PX", "PY", "PZ", "KM"].map(|f| format!("CA_ROTOR{i}_{f}")))
                .collect()
        }
        Autopilot::Px4 => match name.strip_prefix("PWM_MAIN_FUNC") {
            // 101..=112: Motor 1..12.
            Some(ch) if (101.0..=112.0).contains(&value) => {
                vec![format!("PWM_MAIN_MIN{ch}"), format!("PWM_MAIN_MAX{ch}")]
            }
            _ => Vec::new(),
        },
        Autopilot::ArduPilot if name == "MOT_PWM_MIN" && value == 0.0 => {
            // ArduPilot then takes the range of the throttle input channel.
            vec!["RC3_MIN".into(), "RC3_MAX".into()]
        }
        _ => Vec::new(),
    }
}

/// What was read.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotParams {
    /// The flight stack.
    pub kind: Autopilot,
    /// Values by name (decoded per [`ParamEncoding`]).
    pub values: BTreeMap<String, f64>,
    /// Names asked for and never answered.
    pub missing: Vec<String>,
    /// The autopilot answered no request at all.
    pub no_answer: bool,
}

impl AutopilotParams {
    /// Empty, for `kind`.
    pub fn new(kind: Autopilot) -> Self {
        Self {
            kind,
            values: BTreeMap::new(),
            missing: Vec::new(),
            no_answer: false,
        }
    }
    /// The value of `name`, if read.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.get(name).copied()
    }
    /// Sets `name` (tests, and tools that read parameters elsewhere).
    pub fn set(&mut self, name: &str, value: f64) {
        self.values.insert(name.to_string(), value);
    }
}

/// Retry tuning of the [`ParamReader`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamReaderConfig {
    /// Requests in flight at once. Default 4.
    pub in_flight: usize,
    /// Re-send an unanswered request after this long [µs]. Default 500 ms.
    pub retry_us: i64,
    /// Attempts per name before it is booked missing. Default 4.
    pub max_attempts: u32,
}

impl Default for ParamReaderConfig {
    fn default() -> Self {
        Self {
            in_flight: 4,
            retry_us: 500_000,
            max_attempts: 4,
        }
    }
}

#[derive(Debug, Clone)]
struct InFlight {
    name: String,
    attempts: u32,
    last_us: i64,
}

/// The read-by-name state machine (see the module docs).
#[derive(Debug, Clone)]
pub struct ParamReader {
    cfg: ParamReaderConfig,
    encoding: ParamEncoding,
    queue: VecDeque<String>,
    flying: Vec<InFlight>,
    out: AutopilotParams,
    answered: u64,
    sent: u64,
}

impl ParamReader {
    /// A reader of [`initial_names`] for `kind`.
    pub fn new(kind: Autopilot, cfg: ParamReaderConfig) -> Self {
        Self {
            cfg,
            encoding: ParamEncoding::of(kind),
            queue: initial_names(kind).into(),
            flying: Vec::new(),
            out: AutopilotParams::new(kind),
            answered: 0,
            sent: 0,
        }
    }

    /// Requests sent so far (first sends and retries).
    pub fn requests_sent(&self) -> u64 {
        self.sent
    }

    /// Whether every name is answered or given up.
    pub fn is_done(&self) -> bool {
        self.queue.is_empty() && self.flying.is_empty()
    }

    /// The names to request now (first sends and retries), at `now_us`.
    pub fn poll(&mut self, now_us: i64) -> Vec<String> {
        let mut send = Vec::new();
        let mut gave_up = Vec::new();
        for f in &mut self.flying {
            if now_us - f.last_us >= self.cfg.retry_us {
                if f.attempts >= self.cfg.max_attempts {
                    gave_up.push(f.name.clone());
                } else {
                    f.attempts += 1;
                    f.last_us = now_us;
                    send.push(f.name.clone());
                }
            }
        }
        if !gave_up.is_empty() {
            self.flying.retain(|f| !gave_up.contains(&f.name));
            self.out.missing.extend(gave_up);
            if self.answered == 0 && self.flying.is_empty() {
                // Not one answer to a full round of retried requests: stop asking.
                self.out.no_answer = true;
                self.out.missing.extend(self.queue.drain(..));
            }
        }
        while self.flying.len() < self.cfg.in_flight.max(1) {
            let Some(name) = self.queue.pop_front() else {
                break;
            };
            self.flying.push(InFlight {
                name: name.clone(),
                attempts: 1,
                last_us: now_us,
            });
            send.push(name);
        }
        self.sent += send.len() as u64;
        send
    }

    /// Takes a PARAM_VALUE from the autopilot: a value we asked for (or any value the
    /// autopilot volunteers for a name we want) is stored. Returns the name if it was
    /// one we were waiting for.
    pub fn on_param_value(&mut self, p: &d::PARAM_VALUE_DATA) -> Option<String> {
        let name = param_name(&p.param_id)?;
        let wanted = self.flying.iter().position(|f| f.name == name);
        let queued = self.queue.iter().position(|n| *n == name);
        if wanted.is_none() && queued.is_none() {
            return None;
        }
        let Some(value) = self.encoding.decode(p.param_value, p.param_type) else {
            tracing::warn!(param = %name, value = p.param_value, ty = ?p.param_type, "autopilot parameter value not decodable: ignored");
            return None;
        };
        if let Some(i) = wanted {
            self.flying.swap_remove(i);
        }
        if let Some(i) = queued {
            self.queue.remove(i);
        }
        self.answered += 1;
        for n in follow_ups(self.out.kind, &name, value) {
            if !self.out.values.contains_key(&n)
                && !self.queue.contains(&n)
                && !self.flying.iter().any(|f| f.name == n)
            {
                self.queue.push_back(n);
            }
        }
        self.out.values.insert(name.clone(), value);
        Some(name)
    }

    /// What was read (complete once [`Self::is_done`]).
    pub fn result(&self) -> &AutopilotParams {
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use d::MavParamType as T;

    fn value(name: &str, v: f32, ty: T) -> d::PARAM_VALUE_DATA {
        d::PARAM_VALUE_DATA {
            param_value: v,
            param_count: 1000,
            param_index: 7,
            param_id: name.into(),
            param_type: ty,
        }
    }

    #[test]
    fn px4_integers_are_bytewise_ardupilot_integers_are_cast() {
        // PX4 CA_ROTOR_COUNT = 4: the int32's bytes 04 00 00 00 in the float field.
        let px4 = f32::from_le_bytes([4, 0, 0, 0]);
        assert_eq!(
            ParamEncoding::Bytewise.decode(px4, T::MAV_PARAM_TYPE_INT32),
            Some(4.0)
        );
        // Read as a cast it would be a denormal ~5.6e-45, not 4.
        assert!(ParamEncoding::CCast
            .decode(px4, T::MAV_PARAM_TYPE_INT32)
            .is_some_and(|v| v < 1e-40));
        // ArduPilot FRAME_CLASS = 2 (INT8): 2.0 in the float.
        assert_eq!(
            ParamEncoding::CCast.decode(2.0, T::MAV_PARAM_TYPE_INT8),
            Some(2.0)
        );
        // The wrong way round: 2.0's bytes are 0x4000_0000 = 1 073 741 824 as int32.
        assert_eq!(
            ParamEncoding::Bytewise.decode(2.0, T::MAV_PARAM_TYPE_INT32),
            Some(1_073_741_824.0)
        );
        // Negative and narrow integers, bytewise.
        let neg = ParamEncoding::Bytewise.encode(-3.0, T::MAV_PARAM_TYPE_INT16);
        assert_eq!(neg.to_bits(), 0x0000_FFFD);
        assert_eq!(
            ParamEncoding::Bytewise.decode(neg, T::MAV_PARAM_TYPE_INT16),
            Some(-3.0)
        );
        for enc in [ParamEncoding::Bytewise, ParamEncoding::CCast] {
            for (v, ty) in [
                (1000.0, T::MAV_PARAM_TYPE_INT16),
                (101.0, T::MAV_PARAM_TYPE_INT32),
                (-1.0, T::MAV_PARAM_TYPE_INT32),
                (200.0, T::MAV_PARAM_TYPE_UINT8),
                (0.15, T::MAV_PARAM_TYPE_REAL32),
            ] {
                let got = enc.decode(enc.encode(v, ty), ty).unwrap();
                assert!((got - v).abs() < 1e-6, "{enc:?} {ty:?} {v} -> {got}");
            }
        }
        assert_eq!(
            ParamEncoding::CCast.decode(f32::NAN, T::MAV_PARAM_TYPE_REAL32),
            None
        );
        // A float reads as the decimal the user set.
        assert_eq!(
            ParamEncoding::Bytewise.decode(0.65, T::MAV_PARAM_TYPE_REAL32),
            Some(0.65)
        );
    }

    #[test]
    fn names_are_nul_padded_or_sixteen_long() {
        let mut id = [0u8; 16];
        id[..11].copy_from_slice(b"FRAME_CLASS");
        assert_eq!(param_name(&id).as_deref(), Some("FRAME_CLASS"));
        let full = *b"SERVO16_FUNCTION";
        assert_eq!(param_name(&full).as_deref(), Some("SERVO16_FUNCTION"));
        assert_eq!(param_name(&[0u8; 16]), None);
        let mut bad = [0u8; 16];
        bad[0] = 0xC3;
        assert_eq!(param_name(&bad), None);
    }

    #[test]
    fn reader_retries_follows_up_and_books_missing() {
        let cfg = ParamReaderConfig {
            in_flight: 2,
            retry_us: 100,
            max_attempts: 3,
        };
        let mut r = ParamReader::new(Autopilot::Px4, cfg);
        let first = r.poll(0);
        assert_eq!(first, vec!["CA_ROTOR_COUNT", "THR_MDL_FAC"]);
        // Nothing new before the retry time.
        assert!(r.poll(50).is_empty());
        let count = ParamEncoding::Bytewise.encode(4.0, T::MAV_PARAM_TYPE_INT32);
        assert_eq!(
            r.on_param_value(&value("CA_ROTOR_COUNT", count, T::MAV_PARAM_TYPE_INT32)),
            Some("CA_ROTOR_COUNT".into())
        );
        assert_eq!(r.result().get("CA_ROTOR_COUNT"), Some(4.0));
        // A value nobody asked for is ignored.
        assert_eq!(
            r.on_param_value(&value("SYS_AUTOSTART", 1.0, T::MAV_PARAM_TYPE_REAL32)),
            None
        );
        // One slot freed: the next name goes out; THR_MDL_FAC is retried at 100.
        assert_eq!(r.poll(60), vec!["MPC_THR_HOVER"]);
        assert_eq!(r.poll(100), vec!["THR_MDL_FAC"]);
        // The rotor names were queued after CA_ROTOR_COUNT (4 rotors x 4 fields).
        let mut asked = Vec::new();
        let mut t = 100;
        while !r.is_done() {
            t += 100;
            asked.extend(r.poll(t));
            assert!(t < 100_000, "reader never ends");
        }
        for i in 0..4 {
            assert!(asked.contains(&format!("CA_ROTOR{i}_KM")), "{asked:?}");
        }
        assert!(!asked.contains(&"CA_ROTOR4_PX".to_string()));
        let res = r.result();
        assert!(res.missing.contains(&"THR_MDL_FAC".to_string()));
        assert!(res.missing.contains(&"CA_ROTOR3_PY".to_string()));
        assert!(!res.no_answer);
        // Three attempts per name, no more.
        let per_name = asked.iter().filter(|n| *n == "CA_ROTOR0_PX").count();
        assert_eq!(per_name, 3);
    }

    #[test]
    fn silent_autopilot_is_given_up_after_one_round() {
        let cfg = ParamReaderConfig::default();
        let mut r = ParamReader::new(Autopilot::ArduPilot, cfg);
        let mut t = 0;
        let mut sent = 0;
        while !r.is_done() {
            sent += r.poll(t).len();
            t += 100_000;
            assert!(t < 60_000_000);
        }
        // 4 names x 4 attempts, then nothing more; done within 2.5 s.
        assert_eq!(sent, 16);
        assert!(t <= 2_500_000, "gave up at {t} us");
        let res = r.result();
        assert!(res.no_answer);
        assert_eq!(res.missing.len(), initial_names(Autopilot::ArduPilot).len());
    }
}
