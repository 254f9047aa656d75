//! The MAVLink link: endpoints from connection strings, one driver per transport,
//! framing with counted errors, identity, autopilot detection, stream requests, input
//! decoding with time alignment, and builders for everything the daemon sends.
//!
//! Layout (house style of bluerobotics/mavlink-server: a small transport trait, endpoints
//! from URL strings, tests beside the code):
//! - [`endpoint`]: `udpin:`/`udpout:`/`tcpin:`/`tcpout:`/`serial:` strings → [`Endpoint`].
//! - [`transport`]: the drivers behind the [`transport::Transport`] trait.
//! - [`framing`]: MAVLink 1/2 frame decoder that counts every kind of error.
//! - [`task`]: the link task ([`spawn`] → [`LinkHandle`]), [`OutputFanout`].
//! - [`streams`]: autopilot kind, stream sets, the SET_MESSAGE_INTERVAL state machine.
//! - [`params`]: the autopilot's parameters (PARAM_REQUEST_READ / PARAM_VALUE, both
//!   stacks' value encodings).
//! - [`inputs`]: typed input events (SI units, NED/FRD) and the [`Decoder`].
//! - [`timesync`]: the autopilot-clock → daemon-clock offset estimator.
//! - [`outputs`]: HEARTBEAT, COMMAND_LONG, STATUSTEXT, WIND_COV, WIND, DEBUG_VECT,
//!   AIRFLOW_ESTIMATE builders.
//! - [`signing`]: MAVLink 2 signing: the key file, signed sending, the signed-only check.
//! - [`counters`]: rx/tx/error/reconnect/signing counters.
//!
//! Why not the `mavlink` crate's `connect_async` connections: their readers drop
//! CRC-invalid frames silently (and the UDP one retries every error), so nothing could be
//! counted; the link uses the crate for the dialect (CRC_EXTRA, parsing, encoding) and
//! tokio for the sockets.
pub mod backoff;
pub mod counters;
pub mod endpoint;
pub mod framing;
pub mod inputs;
pub mod outputs;
pub mod params;
pub mod signing;
pub mod streams;
pub mod task;
pub mod timesync;
pub mod transport;

pub use counters::{CounterSnapshot, LinkCounters};
pub use endpoint::{Endpoint, EndpointError};
pub use inputs::{Decoder, DecoderConfig, InputEvent};
pub use params::{AutopilotParams, ParamReaderConfig};
pub use task::{
    spawn, AutopilotInfo, FrameRecord, LinkConfig, LinkEvent, LinkHandle, LinkRole, LinkSender,
    LinkStatus, OutputFanout, SharedIdentity, SourceId,
};
