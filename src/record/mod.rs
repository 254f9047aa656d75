//! Recording: `.tlog` files, the format QGroundControl and MAVProxy write (`docs/design.md` §2.6).
//!
//! A `.tlog` is a plain sequence of records, each an 8-byte **big-endian** timestamp
//! (microseconds since the UNIX epoch) followed by one raw MAVLink frame (MAVLink 2 when we
//! write; MAVLink 1 frames are accepted when reading ground-station logs). There is no file
//! header and no index, so a file cut short by a crash is still readable up to its last
//! complete record.
//!
//! - [`TlogWriter`]: write records (raw frames or messages of [`crate::dialect`]), with size
//!   rotation and a flush policy (see [`WriterOptions`]).
//! - [`TlogReader`]: iterate records; corrupt frames, bad CRCs, unknown message ids and a
//!   truncated tail are skipped and counted in [`ReadStats`], never a panic.
//!   [`TlogReader::open_segments`] reads a rotated recording as one.
//! - [`export`]: `whiskerd export FILE.tlog --csv DIR`, one CSV per message type.

mod error;
pub mod export;
mod frame;
mod reader;
mod writer;

pub use error::RecordError;
pub use reader::{RawRecord, ReadStats, Record, Segments, TlogReader};
pub use writer::{segment_path, RecordingSummary, TlogWriter, WriterOptions};

/// Microseconds since the UNIX epoch, from the system clock (0 if the clock is before 1970).
pub fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}
