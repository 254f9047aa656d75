//! A sampler reading as the WHISKER_RAW message the daemon records (and may forward).

use crate::dialect::{WhiskerStatus, WHISKER_RAW_DATA};
use crate::sensor::whisker::{Fault, SampleStatus, SensorSample};

/// WHISKER_STATUS bits of a sample: `OK` only for a reading the sampler accepted;
/// every failure sets the bit that names it (no field, bad angle: `OUTLIER`, the reading
/// is unusable but the bus and the chip are fine).
pub fn status_bits(s: &SensorSample) -> WhiskerStatus {
    match s.status {
        SampleStatus::Ok => WhiskerStatus::WHISKER_STATUS_OK,
        SampleStatus::Outlier => WhiskerStatus::WHISKER_STATUS_OUTLIER,
        SampleStatus::Skipped => WhiskerStatus::empty(),
        SampleStatus::Fault(f) => match f {
            Fault::Bus => WhiskerStatus::WHISKER_STATUS_READ_ERROR,
            Fault::ChipError | Fault::Protocol => WhiskerStatus::WHISKER_STATUS_CHIP_ERROR,
            Fault::Reset => WhiskerStatus::WHISKER_STATUS_RESET_SEEN,
            Fault::Saturated => WhiskerStatus::WHISKER_STATUS_SATURATED,
            Fault::NoField | Fault::BadAngle => WhiskerStatus::WHISKER_STATUS_OUTLIER,
            Fault::Stuck => WhiskerStatus::WHISKER_STATUS_STUCK,
        },
    }
}

/// WHISKER_RAW for one sample taken at `time_usec` (field NaN where nothing was read).
pub fn whisker_raw(s: &SensorSample, time_usec: u64) -> WHISKER_RAW_DATA {
    let b = s.b_ut.map_or([f32::NAN; 3], |b| b.map(|x| x as f32));
    WHISKER_RAW_DATA {
        time_usec,
        sensor_id: s.id,
        status: status_bits(s),
        bx: b[0],
        by: b[1],
        bz: b[2],
        temperature: s.temperature_c.map_or(f32::NAN, |t| t as f32),
    }
}
