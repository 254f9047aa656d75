//! What each autopilot profile sends, at which default rate, and what it can be asked
//! for with MAV_CMD_SET_MESSAGE_INTERVAL.
//!
//! # PX4 (`mavlink` module in onboard mode, `MAV_x_MODE = Onboard`)
//! Default rates of the onboard mode of PX4's `mavlink` module: ATTITUDE_QUATERNION
//! 50 Hz, HIGHRES_IMU 50 Hz, LOCAL_POSITION_NED 30 Hz, ODOMETRY 30 Hz,
//! SERVO_OUTPUT_RAW 10 Hz, TIMESYNC 10 Hz (its own time-sync requests), HEARTBEAT 1 Hz.
//! ACTUATOR_OUTPUT_STATUS is not in the onboard mode's list: off until requested.
//! PX4's onboard mode also streams ATTITUDE at 100 Hz; this profile keeps ATTITUDE off
//! by default (it can be requested) so that the daemon's PX4 path is exercised on
//! ODOMETRY / ATTITUDE_QUATERNION and its ArduPilot path on ATTITUDE.
//!
//! # ArduPilot (ArduCopter `SRx_*` stream groups)
//! ArduCopter's default stream rates are all 0 on every port: a vehicle sends only
//! HEARTBEAT until a ground station or companion asks (REQUEST_DATA_STREAM, or
//! SET_MESSAGE_INTERVAL per message). The groups used here: `SRx_RAW_SENS` → RAW_IMU,
//! `SRx_POSITION` → LOCAL_POSITION_NED, `SRx_RC_CHAN` → SERVO_OUTPUT_RAW,
//! `SRx_EXTRA1` → ATTITUDE. SCALED_IMU belongs to no group: only SET_MESSAGE_INTERVAL
//! turns it on. [`SrRates`] sets the group rates as the `SRx_*` parameters would.
//!
//! The simulator's truth message (WHISKER_SIM_TRUTH) is supported by either profile
//! only when the mock was built with truth enabled ([`super::AutopilotOptions`]).

use whiskerd::dialect::WHISKER_SIM_TRUTH_ID;

/// MAVLink message ids the mock can send: the link's ids (one table for both sides) and
/// the replies only the autopilot sends.
pub mod ids {
    pub use whiskerd::link::streams::msg_id::*;
    /// COMMAND_ACK.
    pub const COMMAND_ACK: u32 = 77;
    /// STATUSTEXT.
    pub const STATUSTEXT: u32 = 253;
}

/// Which autopilot the mock imitates (on the command line: `px4`, `ardupilot`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum ProfileKind {
    /// PX4 (MAV_AUTOPILOT_PX4).
    Px4,
    /// ArduPilot / ArduCopter (MAV_AUTOPILOT_ARDUPILOTMEGA).
    #[value(name = "ardupilot", alias = "apm", alias = "arducopter")]
    ArduPilot,
}

impl std::str::FromStr for ProfileKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "px4" => Ok(ProfileKind::Px4),
            "ardupilot" | "apm" | "arducopter" => Ok(ProfileKind::ArduPilot),
            _ => Err(format!(
                "unknown autopilot profile `{s}` (expected `px4` or `ardupilot`)"
            )),
        }
    }
}

impl std::fmt::Display for ProfileKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ProfileKind::Px4 => "px4",
            ProfileKind::ArduPilot => "ardupilot",
        })
    }
}

/// ArduPilot `SRx_*` stream-group rates [Hz] (0 = off), as the parameters set them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SrRates {
    /// `SRx_RAW_SENS`: RAW_IMU.
    pub raw_sens: f64,
    /// `SRx_POSITION`: LOCAL_POSITION_NED.
    pub position: f64,
    /// `SRx_RC_CHAN`: SERVO_OUTPUT_RAW.
    pub rc_chan: f64,
    /// `SRx_EXTRA1`: ATTITUDE.
    pub extra1: f64,
}

impl SrRates {
    /// Every group at `hz`.
    pub fn uniform(hz: f64) -> Self {
        SrRates {
            raw_sens: hz,
            position: hz,
            rc_chan: hz,
            extra1: hz,
        }
    }
}

/// ArduPilot's legacy data-stream groups (REQUEST_DATA_STREAM `req_stream_id`).
pub(crate) fn ardupilot_stream_group(req_stream_id: u8) -> &'static [u32] {
    // MAV_DATA_STREAM_RAW_SENSORS = 1, RC_CHANNELS = 3, POSITION = 6, EXTRA1 = 10.
    match req_stream_id {
        1 => &[ids::RAW_IMU],
        3 => &[ids::SERVO_OUTPUT_RAW],
        6 => &[ids::LOCAL_POSITION_NED],
        10 => &[ids::ATTITUDE],
        0 => &[
            ids::RAW_IMU,
            ids::SERVO_OUTPUT_RAW,
            ids::LOCAL_POSITION_NED,
            ids::ATTITUDE,
        ],
        _ => &[],
    }
}

/// One stream the profile can send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSpec {
    /// MAVLink message id.
    pub id: u32,
    /// Message name.
    pub name: &'static str,
    /// Default rate [Hz]; 0 = off until requested.
    pub default_hz: f64,
}

/// A profile: identity and stream table.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Which autopilot.
    pub kind: ProfileKind,
    /// Every stream it can send, with its default rate.
    pub streams: Vec<StreamSpec>,
}

impl Profile {
    /// PX4 in onboard mode (see the module docs for the rates).
    pub fn px4() -> Self {
        let s = |id, name, default_hz| StreamSpec {
            id,
            name,
            default_hz,
        };
        Profile {
            kind: ProfileKind::Px4,
            streams: vec![
                s(ids::HEARTBEAT, "HEARTBEAT", 1.0),
                s(ids::ATTITUDE_QUATERNION, "ATTITUDE_QUATERNION", 50.0),
                s(ids::HIGHRES_IMU, "HIGHRES_IMU", 50.0),
                s(ids::LOCAL_POSITION_NED, "LOCAL_POSITION_NED", 30.0),
                s(ids::ODOMETRY, "ODOMETRY", 30.0),
                s(ids::SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW", 10.0),
                s(ids::ACTUATOR_OUTPUT_STATUS, "ACTUATOR_OUTPUT_STATUS", 0.0),
                s(ids::TIMESYNC, "TIMESYNC", 10.0),
                s(ids::ATTITUDE, "ATTITUDE", 0.0),
            ],
        }
    }

    /// ArduCopter with its default `SRx_*` rates (all 0: HEARTBEAT only).
    pub fn ardupilot() -> Self {
        Self::ardupilot_with(SrRates::default())
    }

    /// ArduCopter with the given `SRx_*` group rates.
    pub fn ardupilot_with(sr: SrRates) -> Self {
        let s = |id, name, default_hz| StreamSpec {
            id,
            name,
            default_hz,
        };
        Profile {
            kind: ProfileKind::ArduPilot,
            streams: vec![
                s(ids::HEARTBEAT, "HEARTBEAT", 1.0),
                s(ids::ATTITUDE, "ATTITUDE", sr.extra1),
                s(ids::LOCAL_POSITION_NED, "LOCAL_POSITION_NED", sr.position),
                s(ids::RAW_IMU, "RAW_IMU", sr.raw_sens),
                s(ids::SCALED_IMU, "SCALED_IMU", 0.0),
                s(ids::SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW", sr.rc_chan),
            ],
        }
    }

    /// The profile of a kind with its defaults.
    pub fn of(kind: ProfileKind) -> Self {
        match kind {
            ProfileKind::Px4 => Self::px4(),
            ProfileKind::ArduPilot => Self::ardupilot(),
        }
    }

    /// Adds the truth message as a stream at `hz` (mock-only; see the module docs).
    pub fn with_truth(mut self, hz: f64) -> Self {
        self.streams.retain(|s| s.id != WHISKER_SIM_TRUTH_ID);
        self.streams.push(StreamSpec {
            id: WHISKER_SIM_TRUTH_ID,
            name: "WHISKER_SIM_TRUTH",
            default_hz: hz,
        });
        self
    }

    /// Every stream but HEARTBEAT off until requested (a PX4 whose `MAV_x_MODE` streams
    /// nothing, or ArduPilot with `SRx_*` = 0): only what the daemon asks for with
    /// MAV_CMD_SET_MESSAGE_INTERVAL flows. Interval 0 ("default") then means off too.
    pub fn quiet(mut self) -> Self {
        for s in &mut self.streams {
            if s.id != ids::HEARTBEAT {
                s.default_hz = 0.0;
            }
        }
        self
    }

    /// Sets the default rate of a stream the profile has; false if it has none.
    pub fn set_default_rate(&mut self, id: u32, hz: f64) -> bool {
        match self.streams.iter_mut().find(|s| s.id == id) {
            Some(s) => {
                s.default_hz = hz;
                true
            }
            None => false,
        }
    }

    /// The stream of a message id, if the profile can send it.
    pub fn stream(&self, id: u32) -> Option<&StreamSpec> {
        self.streams.iter().find(|s| s.id == id)
    }

    /// Ids of the streams on by default.
    pub fn default_ids(&self) -> Vec<u32> {
        self.streams
            .iter()
            .filter(|s| s.default_hz > 0.0)
            .map(|s| s.id)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_print_profile_names() {
        for (s, k) in [
            ("px4", ProfileKind::Px4),
            ("PX4", ProfileKind::Px4),
            ("ardupilot", ProfileKind::ArduPilot),
            ("arducopter", ProfileKind::ArduPilot),
        ] {
            assert_eq!(s.parse::<ProfileKind>().unwrap(), k);
        }
        assert!("betaflight".parse::<ProfileKind>().is_err());
        assert_eq!(ProfileKind::ArduPilot.to_string(), "ardupilot");
    }

    #[test]
    fn defaults_match_the_documented_rates() {
        let p = Profile::px4();
        assert_eq!(p.stream(ids::ODOMETRY).unwrap().default_hz, 30.0);
        assert_eq!(p.stream(ids::HIGHRES_IMU).unwrap().default_hz, 50.0);
        assert_eq!(
            p.stream(ids::ACTUATOR_OUTPUT_STATUS).unwrap().default_hz,
            0.0
        );
        assert!(p.stream(ids::RAW_IMU).is_none());
        let a = Profile::ardupilot();
        assert_eq!(a.default_ids(), vec![ids::HEARTBEAT]);
        assert!(a.stream(ids::ODOMETRY).is_none());
        let a = Profile::ardupilot_with(SrRates::uniform(10.0));
        assert_eq!(a.default_ids().len(), 5);
    }
}
