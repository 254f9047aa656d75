"""Ground-station conformance: pymavlink decodes a whiskerd recording with the project XML.

The dialect is built with pymavlink's own generator (mavgen, with XML schema validation)
from mavlink/whisker.xml (the `dialect` fixture of conftest.py), and a .tlog written
by whiskerd's TlogWriter (examples/write_sample_tlog.rs) is read through mavutil exactly
as mavlogdump.py / MAVExplorer read one.

Environment: WHISKERD_SAMPLE_TLOG may point at an already written sample; otherwise the
test runs `cargo run --example write_sample_tlog`.
"""

import math
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_765_000_000_000_000  # µs, first record of the sample


@pytest.fixture(scope="session")
def sample(tmp_path_factory):
    given = os.environ.get("WHISKERD_SAMPLE_TLOG")
    if given:
        return Path(given)
    out = tmp_path_factory.mktemp("tlog") / "sample.tlog"
    subprocess.run(
        ["cargo", "run", "--quiet", "--example", "write_sample_tlog", "--", str(out)],
        cwd=ROOT,
        check=True,
    )
    return out


def read_all(dialect, path):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="whisker", robust_parsing=True)
    msgs = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        msgs.append(m)
    return conn, msgs


def f32(x):
    """The float32 value nearest x, as pymavlink returns it (a Python float)."""
    import struct

    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_ids_and_crc_extra_agree_with_rust(dialect):
    assert dialect.MAVLINK_MSG_ID_WHISKER_RAW == 57400
    assert dialect.MAVLINK_MSG_ID_AIRFLOW_ESTIMATE == 57401
    assert dialect.MAVLINK_MSG_ID_WHISKER_SIM_TRUTH == 57402
    # Including ardupilotmega brings common's and ardupilotmega's messages.
    assert dialect.MAVLINK_MSG_ID_WIND_COV == 231
    assert dialect.MAVLINK_MSG_ID_WIND == 168


def test_ids_collide_with_no_pymavlink_dialect(dialect):
    """pymavlink ships its own copy of the definitions (the XML beside each generated
    dialect module); none of them uses our ids."""
    import re
    import pymavlink

    base = Path(pymavlink.__file__).parent
    xmls = sorted((base / "dialects" / "v20").glob("*.xml")) + sorted(
        (base / "message_definitions" / "v1.0").glob("*.xml")
    )
    names = {x.name for x in xmls}
    # The check must have something to check: the dialects we include are among them.
    assert {"common.xml", "ardupilotmega.xml", "all.xml"} <= names, names
    ours = {57400, 57401, 57402}
    for x in xmls:
        ids = {int(i) for i in re.findall(r'<message[^>]*\bid="(\d+)"', x.read_text())}
        assert not (ids & ours), f"{x.name} uses {ids & ours}"


def test_sample_decodes_with_all_values(dialect, sample):
    conn, msgs = read_all(dialect, sample)
    types = [m.get_type() for m in msgs]
    assert types == [
        "HEARTBEAT",
        "HEARTBEAT",
        "WHISKER_RAW",
        "AIRFLOW_ESTIMATE",
        "WIND_COV",
        "WHISKER_SIM_TRUTH",
    ], types
    # Nothing was rejected by pymavlink's parser (CRC, length, unknown id).
    assert all(m.get_type() != "BAD_DATA" for m in msgs)

    # tlog timestamps: 8-byte big-endian µs since the epoch.
    offsets = [0, 1_000, 20_000, 100_000, 100_500, 200_000]
    for m, off in zip(msgs, offsets):
        assert m._timestamp == pytest.approx((T0 + off) * 1e-6, abs=1e-6)

    hb2, hb1 = msgs[0], msgs[1]
    assert hb2.get_srcSystem() == 1 and hb2.get_srcComponent() == 191
    assert hb2.type == dialect.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb2.autopilot == dialect.MAV_AUTOPILOT_INVALID
    assert hb2.system_status == dialect.MAV_STATE_ACTIVE
    assert hb2.get_header().mlen > 0
    assert hb1.get_srcComponent() == 1
    assert hb1.get_msgbuf()[0] == 0xFE  # the MAVLink 1 frame
    assert hb2.get_msgbuf()[0] == 0xFD

    raw = msgs[2]
    assert raw.get_seq() == 1
    assert raw.time_usec == 123_456_789
    assert raw.sensor_id == 2
    assert raw.status == dialect.WHISKER_STATUS_OK | dialect.WHISKER_STATUS_RESET_SEEN
    assert (raw.bx, raw.by, raw.bz, raw.temperature) == (-12.5, 40.25, -1500.75, 31.5)

    est = msgs[3]
    assert est.time_usec == 123_500_000
    expect = dict(
        wind_n=3.5, wind_e=-1.25, wind_d=0.5,
        wind_var_n=0.04, wind_var_e=0.0625, wind_var_d=0.09,
        v_air_x=-2.0, v_air_y=0.75, v_air_z=-0.125,
        v_air_var_x=0.01, v_air_var_y=0.02, v_air_var_z=0.03,
        f_drag_n=0.375, f_drag_e=-0.0625, f_drag_d=0.03125,
        f_drag_var_n=0.001, f_drag_var_e=0.002, f_drag_var_d=0.003,
        f_touch_n=4.0, f_touch_e=0.0, f_touch_d=-0.5,
        f_touch_var_n=0.25, f_touch_var_e=0.125, f_touch_var_d=0.5,
        f_ext_n=4.375, f_ext_e=-0.0625, f_ext_d=-0.46875,
    )
    for k, v in expect.items():
        assert getattr(est, k) == f32(v), k
    assert est.airflow_source == dialect.AIRFLOW_SOURCE_LSTM
    assert est.health == (
        dialect.AIRFLOW_HEALTH_FILTER_OK
        | dialect.AIRFLOW_HEALTH_CONTACT_DETECTED
        | dialect.AIRFLOW_HEALTH_SENSOR_3_FAILED
    )

    wc = msgs[4]
    assert (wc.wind_x, wc.wind_y, wc.wind_z) == (3.5, -1.25, 0.5)
    assert wc.var_horiz == 0.25 and wc.var_vert == f32(0.3) and wc.wind_alt == -10.0

    t = msgs[5]
    assert t.get_srcComponent() == 1
    assert t.time_usec == 123_600_000
    assert list(t.q) == [0.5, -0.5, 0.5, -0.5]
    assert math.isclose(sum(c * c for c in t.q), 1.0)
    assert (t.x, t.y, t.z, t.vx, t.vy, t.vz) == (10.5, -3.25, -1.5, 2.5, -0.25, 0.125)
    assert (t.f_touch_n, t.f_touch_e, t.f_touch_d) == (4.0, 0.0, -0.5)
    assert (t.rollspeed, t.pitchspeed, t.yawspeed) == (0.0078125, -0.015625, 1.5)
    assert t.thrust_total == 24.5


def test_pymavlink_written_frames_read_back_identically(dialect, sample):
    """Frames re-packed by pymavlink are byte-identical to whiskerd's (same CRC_EXTRA,
    wire order and MAVLink 2 zero truncation)."""
    _, msgs = read_all(dialect, sample)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
    for m in msgs:
        buf = bytes(m.get_msgbuf())
        if buf[0] != 0xFD:
            continue
        mav.seq = m.get_seq()
        mav.srcSystem = m.get_srcSystem()
        mav.srcComponent = m.get_srcComponent()
        packed = bytes(m.pack(mav))
        assert packed == buf, m.get_type()
