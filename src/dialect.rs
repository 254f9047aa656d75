//! The project's MAVLink dialect, re-exported from the `whisker-mavlink` workspace crate
//! (`mavlink/`): `mavlink/whisker.xml`, which includes `ardupilotmega.xml` (and through it
//! `common.xml`). `whiskerd::dialect::MavMessage` is the message enum of every link and
//! recording of the project; see the crate's documentation for the project messages
//! (WHISKER_RAW 57400, AIRFLOW_ESTIMATE 57401, WHISKER_SIM_TRUTH 57402).

pub use whisker_mavlink::*;
