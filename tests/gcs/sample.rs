//! The sample recording of the ground-station conformance test: a few messages with known
//! field values (exactly representable floats where possible), written by [`TlogWriter`].
//! Shared by `tests/gcs.rs` and `examples/write_sample_tlog.rs`; `tests/gcs/test_tlog.py`
//! checks every value below after decoding the file with pymavlink and the project XML.

use std::path::Path;

use mavlink::{MavHeader, MavlinkVersion};
use whiskerd::dialect::*;
use whiskerd::record::{RecordError, RecordingSummary, TlogWriter, WriterOptions};

/// First record time: 2025-12-06T05:46:40Z, in µs since the UNIX epoch.
pub const T0: u64 = 1_765_000_000_000_000;

/// Writes the sample to `path` (overwriting it).
pub fn write(path: &Path) -> Result<RecordingSummary, RecordError> {
    let opts = WriterOptions {
        overwrite: true,
        ..Default::default()
    };
    let mut w = TlogWriter::create(path, opts)?;
    let ap = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let us = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };

    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    w.write_message(T0, us, &hb)?;
    // A MAVLink 1 frame, as older ground-station logs contain.
    w.write_message_versioned(T0 + 1_000, MavlinkVersion::V1, ap, &hb)?;

    w.write_message(
        T0 + 20_000,
        MavHeader { sequence: 1, ..us },
        &MavMessage::WHISKER_RAW(WHISKER_RAW_DATA {
            time_usec: 123_456_789,
            sensor_id: 2,
            status: WhiskerStatus::WHISKER_STATUS_OK | WhiskerStatus::WHISKER_STATUS_RESET_SEEN,
            bx: -12.5,
            by: 40.25,
            bz: -1500.75,
            temperature: 31.5,
        }),
    )?;

    w.write_message(
        T0 + 100_000,
        MavHeader { sequence: 2, ..us },
        &MavMessage::AIRFLOW_ESTIMATE(AIRFLOW_ESTIMATE_DATA {
            time_usec: 123_500_000,
            wind_n: 3.5,
            wind_e: -1.25,
            wind_d: 0.5,
            wind_var_n: 0.04,
            wind_var_e: 0.0625,
            wind_var_d: 0.09,
            v_air_x: -2.0,
            v_air_y: 0.75,
            v_air_z: -0.125,
            v_air_var_x: 0.01,
            v_air_var_y: 0.02,
            v_air_var_z: 0.03,
            f_drag_n: 0.375,
            f_drag_e: -0.0625,
            f_drag_d: 0.03125,
            f_drag_var_n: 0.001,
            f_drag_var_e: 0.002,
            f_drag_var_d: 0.003,
            f_touch_n: 4.0,
            f_touch_e: 0.0,
            f_touch_d: -0.5,
            f_touch_var_n: 0.25,
            f_touch_var_e: 0.125,
            f_touch_var_d: 0.5,
            f_ext_n: 4.375,
            f_ext_e: -0.0625,
            f_ext_d: -0.46875,
            airflow_source: AirflowSource::AIRFLOW_SOURCE_LSTM,
            health: AirflowHealth::AIRFLOW_HEALTH_FILTER_OK
                | AirflowHealth::AIRFLOW_HEALTH_CONTACT_DETECTED
                | AirflowHealth::AIRFLOW_HEALTH_SENSOR_3_FAILED,
        }),
    )?;

    w.write_message(
        T0 + 100_500,
        MavHeader { sequence: 3, ..us },
        &MavMessage::WIND_COV(WIND_COV_DATA {
            time_usec: 123_500_000,
            wind_x: 3.5,
            wind_y: -1.25,
            wind_z: 0.5,
            var_horiz: 0.25,
            var_vert: 0.3,
            wind_alt: -10.0,
            horiz_accuracy: 0.0,
            vert_accuracy: 0.0,
        }),
    )?;

    w.write_message(
        T0 + 200_000,
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 1,
        },
        &MavMessage::WHISKER_SIM_TRUTH(WHISKER_SIM_TRUTH_DATA {
            time_usec: 123_600_000,
            wind_n: 3.5,
            wind_e: -1.25,
            wind_d: 0.5,
            v_air_x: -2.0,
            v_air_y: 0.75,
            v_air_z: -0.125,
            f_drag_n: 0.375,
            f_drag_e: -0.0625,
            f_drag_d: 0.03125,
            f_touch_n: 4.0,
            f_touch_e: 0.0,
            f_touch_d: -0.5,
            x: 10.5,
            y: -3.25,
            z: -1.5,
            vx: 2.5,
            vy: -0.25,
            vz: 0.125,
            q: [0.5, -0.5, 0.5, -0.5],
            rollspeed: 0.0078125,
            pitchspeed: -0.015625,
            yawspeed: 1.5,
            thrust_total: 24.5,
        }),
    )?;

    w.finish()
}
