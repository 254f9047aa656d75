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
//! - [`params`]: [`ParamTable`], the parameters each profile answers with for the
//!   simulated vehicle (frame, output mapping, PWM range, thrust curve, hover thrust).
//! - [`transport`], [`mock`]: [`MockAutopilot`], everything on sockets in real time;
//!   it records every message it receives.
//! - [`peer`]: a test peer and stream-rate helpers.
//!
//! # For the daemon's integration tests
//! [`MockBuilder`] starts a mock in a few lines (scenario, vehicle, profile, seed,
//! endpoint); the running [`MockAutopilot`] then offers
//! - truth: [`MockAutopilot::truth_at`], [`MockAutopilot::truth_between`],
//!   [`MockAutopilot::truth_now`], [`MockAutopilot::boot_time`] (autopilot stamps →
//!   simulation time), [`MockAutopilot::sim_time_at`] (wall instants → simulation time);
//! - controls: [`MockAutopilot::stop_stream`] / [`MockAutopilot::resume_stream`],
//!   [`MockAutopilot::set_link_down`], [`MockAutopilot::apply_touch`],
//!   [`MockAutopilot::apply_wind`] (and `add_touch` / `add_wind` for full profiles),
//!   [`MockAutopilot::reboot`];
//! - what the daemon sent: [`MockAutopilot::received`], [`MockAutopilot::received_of`],
//!   [`MockAutopilot::received_texts`] (STATUSTEXT reassembled), and waits, blocking or
//!   async (`wait_for_received_async`, `wait_until_async`, `wait_sim_time_async`).
//!
//! A daemon that learns its system id from the autopilot speaks only after the
//! autopilot's first HEARTBEAT: give it a `udpin:` endpoint and start the mock with
//! [`MockBuilder::send_to`] its port (see `tests/mock_autopilot_link.rs` at the root).
//!
//! ```no_run
//! use hil::autopilot::{ids, MockBuilder, Profile};
//! use nalgebra::Vector3;
//! # fn daemon_port() -> std::net::SocketAddr { unimplemented!() }
//! let mock = MockBuilder::load("hil/scenarios/hover.toml")
//!     .unwrap()
//!     .profile(Profile::ardupilot())
//!     .seed(7)
//!     .max_duration(25.0)
//!     .send_to(daemon_port())
//!     .start()
//!     .unwrap();
//! mock.wait_sim_time(8.0, std::time::Duration::from_secs(10));
//! let t0 = mock.apply_touch(Vector3::new(0.0, 3.0, 0.0), Some(4.0)).unwrap();
//! let truth = mock.truth_at(t0 + 1.0).unwrap(); // f_touch_w = (0, 3, 0) N
//! mock.stop_stream(ids::ATTITUDE).unwrap();      // the daemon's odometry goes stale
//! let texts = mock.received_texts();             // e.g. "contact detected ..."
//! # let _ = (truth, texts);
//! ```

pub mod bridge;
pub mod core;
pub mod live;
pub mod messages;
pub mod mock;
pub mod params;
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
pub use params::ParamTable;
pub use peer::{rate_of, rates_hz, Heard, Peer};
pub use profile::{ids, Profile, ProfileKind, SrRates};
pub use transport::Endpoint;
pub use world::World;
