//! `hil live`: fly a scenario in real time with the mock autopilot on a socket.
//!
//! ```text
//! hil live SCENARIO [--autopilot ENDPOINT] [--profile px4|ardupilot] [--bridge]
//!                   [--seed N] [--truth] [--sr HZ] [--speed X] [--odometry-ned]
//! ```
//!
//! - `--autopilot`: where the mock talks (default `udpout:127.0.0.1:14550`; also
//!   `udpin:`, `tcpin:`, `tcpout:`).
//! - `--profile`: `px4` (default) or `ardupilot`.
//! - `--bridge`: also publish WHISKER_RAW as the whisker bridge (component 158).
//! - `--truth`: also send WHISKER_SIM_TRUTH at the scenario's truth rate (simulation
//!   only: never on a real vehicle's link).
//! - `--sr HZ`: ArduPilot `SRx_*` rates of the groups the profile uses (default 0, as
//!   ArduCopter: nothing but HEARTBEAT until requested).
//! - `--speed X`: simulation seconds per wall second (default 1).
//! - `--odometry-ned`: ODOMETRY velocity in LOCAL_NED as PX4 ≥ 1.14 sends it (default
//!   BODY_FRD).
//!
//! The run ends with the scenario (landed, or `sim.max_duration`).

use std::path::PathBuf;
use std::time::Duration;

use super::messages::OdometryVelocityFrame;
use super::mock::{MockAutopilot, MockConfig, MockError};
use super::profile::{Profile, ProfileKind, SrRates};
use super::transport::{Endpoint, EndpointError};
use super::world::{World, WorldError};
use crate::scenario::{Scenario, ScenarioError};

/// Usage of `hil live`.
pub const USAGE: &str = "usage: hil live SCENARIO [--autopilot ENDPOINT] [--profile px4|ardupilot] [--bridge] [--seed N] [--truth] [--sr HZ] [--speed X] [--odometry-ned]";

/// Errors of `hil live`.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Bad command line.
    #[error("{0}\n{USAGE}")]
    Usage(String),
    /// Bad endpoint.
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
    /// The scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The mock.
    #[error(transparent)]
    Mock(#[from] MockError),
}

/// Parsed `hil live` command line.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveArgs {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Endpoint.
    pub autopilot: Endpoint,
    /// Profile.
    pub profile: ProfileKind,
    /// Run the whisker bridge.
    pub bridge: bool,
    /// Seed override.
    pub seed: Option<u64>,
    /// Send the truth message.
    pub truth: bool,
    /// ArduPilot SRx rates [Hz].
    pub sr_hz: f64,
    /// Speed factor.
    pub speed: f64,
    /// ODOMETRY velocity in NED.
    pub odometry_ned: bool,
}

fn value<'a>(it: &mut std::slice::Iter<'a, String>, opt: &str) -> Result<&'a String, LiveError> {
    it.next()
        .ok_or_else(|| LiveError::Usage(format!("{opt} needs a value")))
}

fn positive(v: &str, opt: &str, allow_zero: bool) -> Result<f64, LiveError> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && (x > 0.0 || (allow_zero && x == 0.0)) => Ok(x),
        _ => Err(LiveError::Usage(format!(
            "{opt}: `{v}` is not a valid number"
        ))),
    }
}

/// Parses the arguments after `live`.
pub fn parse_live(args: &[String]) -> Result<LiveArgs, LiveError> {
    let mut a = LiveArgs {
        scenario: PathBuf::new(),
        autopilot: Endpoint::UdpOut("127.0.0.1:14550".into()),
        profile: ProfileKind::Px4,
        bridge: false,
        seed: None,
        truth: false,
        sr_hz: 0.0,
        speed: 1.0,
        odometry_ned: false,
    };
    let mut scenario = None;
    let mut it = args.iter();
    while let Some(s) = it.next() {
        match s.as_str() {
            "--autopilot" => a.autopilot = value(&mut it, s)?.parse()?,
            "--profile" => a.profile = value(&mut it, s)?.parse().map_err(LiveError::Usage)?,
            "--bridge" => a.bridge = true,
            "--truth" => a.truth = true,
            "--odometry-ned" => a.odometry_ned = true,
            "--seed" => {
                let v = value(&mut it, s)?;
                a.seed = Some(v.parse().map_err(|_| {
                    LiveError::Usage(format!("--seed: `{v}` is not a non-negative integer"))
                })?)
            }
            "--sr" => a.sr_hz = positive(value(&mut it, s)?, s, true)?,
            "--speed" => a.speed = positive(value(&mut it, s)?, s, false)?,
            o if o.starts_with("--") => {
                return Err(LiveError::Usage(format!("unknown option `{o}`")))
            }
            f => {
                if scenario.replace(PathBuf::from(f)).is_some() {
                    return Err(LiveError::Usage("more than one scenario given".into()));
                }
            }
        }
    }
    a.scenario = scenario.ok_or_else(|| LiveError::Usage("no scenario given".into()))?;
    Ok(a)
}

/// Builds the mock's configuration for `a` (the scenario gives the truth rate and the
/// odometry noise reported in ODOMETRY's covariances).
pub fn mock_config(a: &LiveArgs, scenario: &Scenario) -> MockConfig {
    let profile = match a.profile {
        ProfileKind::Px4 => Profile::px4(),
        ProfileKind::ArduPilot => Profile::ardupilot_with(SrRates::uniform(a.sr_hz)),
    };
    let mut cfg = MockConfig::new(a.autopilot.clone(), profile);
    cfg.bridge = a.bridge;
    cfg.speed = a.speed;
    if a.truth {
        cfg.options.truth_rate_hz = Some(scenario.sensors.truth_rate());
    }
    if a.odometry_ned {
        cfg.options.odometry_velocity_frame = OdometryVelocityFrame::LocalNed;
    }
    let o = &scenario.sensors.odometry;
    cfg.options.odometry_sigmas = super::messages::OdometrySigmas {
        position: o.position_noise,
        attitude: o.attitude_noise,
        velocity: o.velocity_noise,
    };
    cfg
}

/// Runs `hil live` to the end of the scenario, printing progress once a second.
pub fn run_live(a: &LiveArgs) -> Result<(), LiveError> {
    let loaded = Scenario::load(&a.scenario)?;
    let world = World::new(&loaded.scenario, &loaded.vehicle, a.seed)?;
    let cfg = mock_config(a, &loaded.scenario);
    let mock = MockAutopilot::start(cfg, world, &loaded.vehicle)?;
    println!(
        "hil live: {} ({}) as {} on {}{}{}",
        loaded.scenario.name,
        a.scenario.display(),
        a.profile,
        a.autopilot,
        mock.local_addr()
            .map(|l| format!(" (local {l})"))
            .unwrap_or_default(),
        if a.bridge { ", whisker bridge on" } else { "" }
    );
    while !mock.wait_finished(Duration::from_secs(1)) {
        let c = mock.core_counters();
        println!(
            "t = {:7.2} s  boot {:9.3} s  received {:6}  acks {:?}",
            mock.sim_time(),
            mock.time_boot_us() as f64 * 1e-6,
            mock.received().len(),
            c.acks
        );
    }
    let mut sent: Vec<_> = mock.sent_counts().into_iter().collect();
    sent.sort();
    println!(
        "finished at t = {:.2} s; sent (component, id) → count:",
        mock.sim_time()
    );
    for ((c, id), n) in sent {
        println!("  ({c:3}, {id:5}) {n}");
    }
    mock.stop();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(s: &[&str]) -> Vec<String> {
        s.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn cli_parsing_table() {
        let a = parse_live(&v(&["s.toml"])).unwrap();
        assert_eq!(a.autopilot, Endpoint::UdpOut("127.0.0.1:14550".into()));
        assert_eq!(
            (a.profile, a.bridge, a.truth, a.speed),
            (ProfileKind::Px4, false, false, 1.0)
        );
        let a = parse_live(&v(&[
            "--profile",
            "ardupilot",
            "s.toml",
            "--autopilot",
            "tcpin:0.0.0.0:5760",
            "--bridge",
            "--seed",
            "9",
            "--truth",
            "--sr",
            "10",
            "--speed",
            "2.5",
            "--odometry-ned",
        ]))
        .unwrap();
        assert_eq!(
            a,
            LiveArgs {
                scenario: "s.toml".into(),
                autopilot: Endpoint::TcpIn("0.0.0.0:5760".into()),
                profile: ProfileKind::ArduPilot,
                bridge: true,
                seed: Some(9),
                truth: true,
                sr_hz: 10.0,
                speed: 2.5,
                odometry_ned: true,
            }
        );
        let bad = [
            (vec![], "no scenario"),
            (
                vec!["s.toml", "--profile", "inav"],
                "unknown autopilot profile",
            ),
            (
                vec!["s.toml", "--autopilot", "serial:/dev/ttyS0:57600"],
                "endpoint",
            ),
            (vec!["s.toml", "--seed", "x"], "not a non-negative integer"),
            (vec!["s.toml", "--speed", "0"], "not a valid number"),
            (vec!["s.toml", "--sr", "-1"], "not a valid number"),
            (vec!["s.toml", "--seed"], "needs a value"),
            (vec!["s.toml", "--brige"], "unknown option `--brige`"),
            (vec!["a.toml", "b.toml"], "more than one scenario"),
        ];
        for (args, msg) in bad {
            let e = parse_live(&v(&args)).unwrap_err().to_string();
            assert!(e.contains(msg), "{args:?}: {e}");
        }
    }
}
