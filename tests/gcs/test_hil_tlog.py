"""Ground-station conformance of a simulated flight: pymavlink reads a `hil fly --record`
recording (hil/src/recording.rs) with the project XML. Every record decodes, the counts per
message type are the ones the Rust side wrote, and the values are physically sound.

Run by hil/tests/recording.rs, which records the flight and sets WHISKERD_HIL_TLOG (the
file), WHISKERD_HIL_COUNTS (a JSON file of counts by message name) and
WHISKERD_HIL_EPOCH_US (the record time of simulation t = 0).
"""

import json
import math
import os
from pathlib import Path

import pytest


def test_hil_recording_decodes_with_exact_counts(dialect):
    path = os.environ.get("WHISKERD_HIL_TLOG")
    if not path:
        pytest.skip("WHISKERD_HIL_TLOG not set (this test is run by hil/tests/recording.rs)")
    expect = json.loads(Path(os.environ["WHISKERD_HIL_COUNTS"]).read_text())
    epoch_s = int(os.environ["WHISKERD_HIL_EPOCH_US"]) * 1e-6
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(path, dialect="whisker")
    counts = {}
    last_t = 0.0
    sensors = set()
    while True:
        m = conn.recv_match()
        if m is None:
            break
        kind = m.get_type()
        assert kind != "BAD_DATA", m
        counts[kind] = counts.get(kind, 0) + 1
        # tlog record times: non-decreasing, from the recording's epoch on.
        assert m._timestamp >= last_t
        last_t = m._timestamp
        assert m._timestamp >= epoch_s - 1e-6
        assert m.get_srcSystem() == 1
        if kind == "HEARTBEAT":
            assert m.get_srcComponent() == 1
            assert m.type == dialect.MAV_TYPE_HEXAROTOR
            assert m.autopilot == dialect.MAV_AUTOPILOT_PX4
        elif kind == "WHISKER_RAW":
            assert m.get_srcComponent() == 191
            # Stamped on the daemon's clock, which is the record timeline.
            assert m._timestamp == pytest.approx(m.time_usec * 1e-6, abs=1e-6)
            assert m.status == dialect.WHISKER_STATUS_OK
            assert math.isnan(m.temperature)
            assert abs(m.bz) > 1000.0  # the magnet's field at the chip [µT]
            sensors.add(m.sensor_id)
        elif kind == "WHISKER_SIM_TRUTH":
            assert m._timestamp == pytest.approx(epoch_s + m.time_usec * 1e-6, abs=1e-6)
            assert math.isclose(sum(c * c for c in m.q), 1.0, abs_tol=1e-5)
            assert m.thrust_total >= 0.0
        elif kind == "ODOMETRY":
            assert m.frame_id == dialect.MAV_FRAME_LOCAL_NED
            assert m.child_frame_id == dialect.MAV_FRAME_BODY_FRD
            assert math.isclose(sum(c * c for c in m.q), 1.0, abs_tol=1e-5)
        elif kind == "HIGHRES_IMU":
            # Specific force along body z: about −g on the ground and in hover [m/s²].
            assert -13.0 < m.zacc < -6.0, m.zacc
        elif kind == "SERVO_OUTPUT_RAW":
            pwm = [getattr(m, f"servo{i}_raw") for i in range(1, 7)]
            assert all(900 <= p <= 2100 for p in pwm), pwm
        elif kind == "COMMAND_ACK":
            assert m.result == dialect.MAV_RESULT_ACCEPTED
            assert m.target_component == 191
    assert counts == expect
    assert sensors == {0, 1, 2, 3}
