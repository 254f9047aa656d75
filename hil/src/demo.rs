//! The whole system with no hardware: the simulated world behind the mock autopilot on a
//! UDP socket, its whiskers on the emulated I2C bus (read in process by the daemon's
//! sampler, exactly as from `/dev/i2c-N`) or forwarded by the whisker bridge, and the real
//! daemon ([`whiskerd::daemon::run`]) talking to both. `hil demo` and the daemon's
//! integration tests (`tests/daemon_live.rs`) are both built on [`prepare`].

use std::path::{Path, PathBuf};

use whiskerd::config::{Config, ConfigError, WhiskerSource};
use whiskerd::daemon::RunContext;
use whiskerd::sensor::bus::SharedBus;
use whiskerd::sensor::sampler::{Sampler, SamplerError};

use crate::autopilot::{Endpoint, MockAutopilot, MockConfig, MockError, Profile, ProfileKind};
use crate::autopilot::{SrRates, World};
use crate::scenario::{Scenario, ScenarioError};

/// How to set the system up.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Seed override.
    pub seed: Option<u64>,
    /// Autopilot profile.
    pub profile: ProfileKind,
    /// `I2c`: the daemon samples the emulated bus in process; `Mavlink`: the mock's whisker
    /// bridge sends WHISKER_RAW; `None`: no whiskers.
    pub whiskers: WhiskerSource,
    /// Daemon configuration (vehicle + `[daemon]`); default: the scenario's vehicle file.
    pub config: Option<PathBuf>,
    /// Where the daemon records (default: no recording).
    pub record_dir: Option<PathBuf>,
    /// Extra output endpoints of the daemon (a ground station), e.g. `udpout:127.0.0.1:14550`.
    pub outputs: Vec<String>,
    /// The mock sends WHISKER_SIM_TRUTH (the daemon records it and prints it beside its
    /// estimates).
    pub truth: bool,
}

impl DemoOptions {
    /// Defaults for `scenario`: PX4, in-process I2C, truth on, no recording.
    pub fn new(scenario: impl Into<PathBuf>) -> Self {
        Self {
            scenario: scenario.into(),
            seed: None,
            profile: ProfileKind::Px4,
            whiskers: WhiskerSource::I2c,
            config: None,
            record_dir: None,
            outputs: Vec::new(),
            truth: true,
        }
    }
}

/// Why the system could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world.
    #[error(transparent)]
    World(#[from] crate::autopilot::world::WorldError),
    /// The daemon configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The mock autopilot.
    #[error(transparent)]
    Mock(#[from] MockError),
    /// The daemon's sampler on the emulated bus.
    #[error(transparent)]
    Sampler(#[from] SamplerError),
    /// Sockets or threads.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// A running mock autopilot and the daemon's configuration and context to run against it.
pub struct Demo {
    /// The mock autopilot (stop it after the daemon).
    pub mock: MockAutopilot,
    /// The daemon's configuration.
    pub config: Config,
    /// The daemon's run context (sampler attached for in-process I2C).
    pub context: RunContext,
    /// Simulated seconds the scenario lasts at most.
    pub max_duration_s: f64,
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> std::io::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Starts the world and the mock autopilot and prepares the daemon for them. As PX4's
/// onboard link and a companion computer are usually set up, the autopilot sends to the
/// daemon's UDP port (`udpin:` on the daemon's side) and the daemon answers to where the
/// datagrams come from.
pub fn prepare(opts: &DemoOptions) -> Result<Demo, DemoError> {
    let loaded = Scenario::load(&opts.scenario)?;
    let mut world = World::new(&loaded.scenario, &loaded.truth, opts.seed)?;
    let config_path: PathBuf = opts
        .config
        .clone()
        .unwrap_or_else(|| loaded.config_file.clone());
    let mut cfg = Config::load(&config_path)?;
    let port = free_udp_port()?;
    let d = &mut cfg.daemon;
    d.autopilot = format!("udpin:127.0.0.1:{port}");
    d.whisker_source = opts.whiskers;
    d.record_dir = opts.record_dir.clone();
    d.outputs.extend(opts.outputs.iter().cloned());
    let mut ctx = RunContext::new(None);
    ctx.offsets = vec![[0.0; 2]; cfg.whiskers.len()];
    if opts.whiskers == WhiskerSource::I2c {
        let mut bus = world.take_bus();
        let sampler = Sampler::from_config(
            &cfg,
            &ctx.offsets,
            |_path: &str| {
                bus.take()
                    .map(SharedBus::new)
                    .ok_or("the emulated bus is already taken")
            },
            ctx.clock.timebase(),
        )?;
        ctx.sampler = Some(sampler.spawn(64)?);
    }
    let profile = match opts.profile {
        ProfileKind::Px4 => Profile::px4(),
        // ArduCopter sends nothing but HEARTBEAT until streams are requested (SRx = 0).
        ProfileKind::ArduPilot => Profile::ardupilot_with(SrRates::uniform(0.0)),
    };
    let mut mc = MockConfig::new(Endpoint::UdpOut(format!("127.0.0.1:{port}")), profile);
    mc.bridge = opts.whiskers == WhiskerSource::Mavlink;
    if opts.truth {
        mc.options.truth_rate_hz = Some(loaded.scenario.sensors.truth_rate());
    }
    let mock = MockAutopilot::start(mc, world, &loaded.truth)?;
    Ok(Demo {
        mock,
        config: cfg,
        context: ctx,
        max_duration_s: loaded.scenario.sim.max_duration,
    })
}

/// The scenario path relative to the workspace root, wherever the command is run from.
pub fn workspace_path(rel: &str) -> PathBuf {
    let p = Path::new(rel);
    if p.exists() {
        return p.to_path_buf();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}
