//! MAVLink link: endpoints, transports, framing, identity, stream requests, input
//! decoding, time alignment and output builders.
pub mod backoff;
pub mod endpoint;
pub mod streams;
pub mod timesync;
