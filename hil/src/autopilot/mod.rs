//! The mock autopilot (issue 3, "Mock autopilot"): MAVLink 2 over UDP or TCP, imitating
//! PX4 or ArduPilot, fed by the simulated world.
//!
//! - [`profile`]: what each profile sends and at which default rate (checked against
//!   PX4's onboard-mode stream list and ArduCopter's `SRx_*` defaults).
//! - [`core`]: [`AutopilotCore`], the I/O-free state machine (streams, commands,
//!   TIMESYNC, boot clock, simulated reboot); drive it on the simulation clock in tests.
//! - [`messages`]: the message builders (units and frames).
//! - [`world`]: [`World`], the [`crate::sim::Sim`] with its whiskers wired to emulated
//!   MLX90393 chips on an emulated I2C bus ([`World::take_bus`] for an in-process daemon).
//! - [`bridge`]: [`WhiskerBridge`], WHISKER_RAW from the chips through the project's
//!   MLX90393 driver (component [`bridge::BRIDGE_COMPONENT_ID`]).
//! - [`transport`], [`mock`]: [`MockAutopilot`], everything on sockets in real time;
//!   it records every message it receives.
//! - [`peer`]: a test peer and stream-rate helpers.
//!
//! ```no_run
//! use hil::autopilot::{MockAutopilot, MockConfig, Peer, Profile, World};
//! use hil::scenario::Scenario;
//! let loaded = Scenario::load("hil/scenarios/hover.toml").unwrap();
//! let world = World::new(&loaded.scenario, &loaded.vehicle, None).unwrap();
//! let peer = Peer::bind().unwrap();
//! let mock = MockAutopilot::start(MockConfig::new(peer.endpoint(), Profile::px4()), world, &loaded.vehicle).unwrap();
//! // ... talk to it through `peer`, then:
//! let received = mock.received();
//! mock.stop();
//! # let _ = received;
//! ```

pub mod bridge;
pub mod core;
pub mod live;
pub mod messages;
pub mod mock;
pub mod peer;
pub mod profile;
pub mod streams;
pub mod transport;
pub mod world;

pub use self::core::{AutopilotCore, AutopilotOptions, CoreCounters, AUTOPILOT_COMPONENT_ID};
pub use bridge::{WhiskerBridge, BRIDGE_COMPONENT_ID};
pub use messages::OdometryVelocityFrame;
pub use mock::{
    statustexts, MockAutopilot, MockBuilder, MockConfig, MockError, Received, ReceivedText,
};
pub use peer::{rate_of, rates_hz, Heard, Peer};
pub use profile::{ids, Profile, ProfileKind, SrRates};
pub use transport::Endpoint;
pub use world::World;
