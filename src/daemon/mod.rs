//! The live daemon (`whiskerd run`). On main so far: service notification ([`notify`]).
//! The task wiring (links, sampler, pipeline, outputs, recording) waits for the link,
//! dialect and record modules (see the `daemon-wip` branch).

pub mod notify;
