//! `hil live`: fly a scenario in real time with the mock autopilot on a socket
//! (`hil live --help` lists the options: [`LiveArgs`]).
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

/// Errors of `hil live`.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Bad command line (the message and the usage).
    #[error("{0}")]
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
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct LiveArgs {
    /// Scenario file (TOML): vehicle, wind, touch, trajectory.
    #[arg(value_name = "SCENARIO")]
    pub scenario: PathBuf,
    /// Where the mock autopilot talks: `udpout:HOST:PORT`, `udpin:ADDR:PORT`,
    /// `tcpin:ADDR:PORT` or `tcpout:HOST:PORT`.
    #[arg(
        long,
        value_name = "ENDPOINT",
        default_value = "udpout:127.0.0.1:14550"
    )]
    pub autopilot: Endpoint,
    /// Which autopilot the mock imitates.
    #[arg(long, value_enum, ignore_case = true, default_value_t = ProfileKind::Px4)]
    pub profile: ProfileKind,
    /// Also publish WHISKER_RAW as the whisker bridge (component 158).
    #[arg(long)]
    pub bridge: bool,
    /// Seed of the world's noise [default: the scenario's].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Also send WHISKER_SIM_TRUTH at the scenario's truth rate (simulation only: never on
    /// a real vehicle's link).
    #[arg(long)]
    pub truth: bool,
    /// ArduPilot `SRx_*` rates of the stream groups the profile uses [Hz]; 0 is
    /// ArduCopter's default: nothing but HEARTBEAT until requested.
    #[arg(long = "sr", value_name = "HZ", value_parser = whiskerd::cli::non_negative, allow_negative_numbers = true, default_value_t = 0.0)]
    pub sr_hz: f64,
    /// Simulation seconds per wall-clock second.
    #[arg(long, value_name = "X", value_parser = whiskerd::cli::positive, allow_negative_numbers = true, default_value_t = 1.0)]
    pub speed: f64,
    /// ODOMETRY velocity in LOCAL_NED as PX4 >= 1.14 sends it [default: BODY_FRD].
    #[arg(long)]
    pub odometry_ned: bool,
}

/// `hil live` alone, for [`parse_live`].
#[derive(clap::Parser)]
#[command(name = "hil live")]
struct LiveCommand {
    #[command(flatten)]
    args: LiveArgs,
}

/// Parses the arguments after `live` (the grammar of `hil live`).
pub fn parse_live(args: &[String]) -> Result<LiveArgs, LiveError> {
    use clap::Parser;
    LiveCommand::try_parse_from(std::iter::once("live").chain(args.iter().map(String::as_str)))
        .map(|c| c.args)
        .map_err(|e| LiveError::Usage(e.to_string()))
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
    let world = World::new(&loaded.scenario, &loaded.truth, a.seed)?;
    let cfg = mock_config(a, &loaded.scenario);
    let mock = MockAutopilot::start(cfg, world, &loaded.truth)?;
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
            (vec![], "required arguments were not provided"),
            (
                vec!["s.toml", "--profile", "inav"],
                "invalid value 'inav' for '--profile <PROFILE>'",
            ),
            (
                vec!["s.toml", "--autopilot", "serial:/dev/ttyS0:57600"],
                "expected udpout:HOST:PORT",
            ),
            (
                vec!["s.toml", "--seed", "x"],
                "invalid value 'x' for '--seed <N>'",
            ),
            (
                vec!["s.toml", "--speed", "0"],
                "`0` is not a positive number",
            ),
            (vec!["s.toml", "--sr", "-1"], "`-1` is not a number >= 0"),
            (vec!["s.toml", "--sr", "nan"], "`nan` is not a number >= 0"),
            (
                vec!["s.toml", "--seed"],
                "a value is required for '--seed <N>'",
            ),
            (vec!["s.toml", "--brige"], "unexpected argument '--brige'"),
            (vec!["a.toml", "b.toml"], "unexpected argument 'b.toml'"),
        ];
        for (args, msg) in bad {
            let e = parse_live(&v(&args)).unwrap_err().to_string();
            assert!(e.contains(msg), "{args:?}: {e}");
        }
    }
}
