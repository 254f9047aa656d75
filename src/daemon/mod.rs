//! The live daemon (`whiskerd run`): links, whisker sampler, pipeline, outputs and recording
//! ([`run`]), and service notification ([`notify`]).

pub mod notify;
pub mod run;

pub use run::{run, DaemonClock, DaemonError, RunContext, RunSummary};
