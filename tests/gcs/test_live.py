"""Ground-station conformance against a live daemon: pymavlink listens on UDP, as MAVProxy
or QGroundControl do on a companion computer's GCS output, decodes what the daemon sends
with the project XML and checks it against the simulator's truth.

Run by tests/gcs_live.rs, which sets:
- WHISKERD_LIVE_PORT: the UDP port to listen on (the daemon has `udpout:127.0.0.1:PORT`);
- WHISKERD_LIVE_READY: a file to create once listening (the flight starts then);
- WHISKERD_LIVE_TRUTH: a JSON file the Rust side writes after the flight: the daemon's
  system/component id, the truth (WHISKER_SIM_TRUTH of the daemon's recording, on the
  estimates' timeline) with the check windows and tolerances, and the daemon's recording
  of the flight (its path and its record counts by message name as whiskerd reads them).

Conventions checked:
- WIND (#168): `direction` is where the wind comes FROM, degrees clockwise from north in
  [0, 360), as ArduPilot sends it (atan2(-wind_e, -wind_n)) and MAVProxy shows it;
  `speed` the horizontal speed, `speed_z` the NED down component (ArduPilot: wind.z).
- WIND_COV: wind_x/y/z NED [m/s]; var_horiz/var_vert the 1-sigma variability [m/s] and
  horiz_accuracy/vert_accuracy the 1-sigma accuracy [m/s] (link/outputs.rs).
"""

import json
import math
import os
import time
from pathlib import Path

import pytest


def _env(name):
    v = os.environ.get(name)
    if not v:
        pytest.skip(f"{name} not set (this test is run by tests/gcs_live.rs)")
    return v


@pytest.fixture(scope="module")
def live(dialect):
    """Everything received during the flight, then the truth file."""
    port = int(_env("WHISKERD_LIVE_PORT"))
    ready = Path(_env("WHISKERD_LIVE_READY"))
    truth_path = Path(_env("WHISKERD_LIVE_TRUTH"))
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="whisker")
    ready.write_text("listening\n")
    msgs = []
    bad = 0
    deadline = time.monotonic() + 240.0
    done_at = None
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is not None:
            if m.get_type() == "BAD_DATA":
                bad += 1
            else:
                msgs.append(m)
            continue
        # Quiet for 0.2 s: stop once the flight is over (the truth file exists).
        if truth_path.exists():
            done_at = done_at or time.monotonic()
            if time.monotonic() - done_at > 0.5:
                break
    assert truth_path.exists(), "the flight never ended"
    truth = json.loads(truth_path.read_text())
    conn.close()
    return {"msgs": msgs, "bad": bad, "truth": truth}


def of(live, kind):
    return [m for m in live["msgs"] if m.get_type() == kind]


def f32(x):
    import struct

    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_source_ids_and_rates(live):
    t = live["truth"]
    assert live["bad"] == 0
    assert live["msgs"], "nothing received"
    for m in live["msgs"]:
        assert m.get_srcSystem() == t["system_id"], m
        assert m.get_srcComponent() == t["component_id"] == 191, m
    kinds = {m.get_type() for m in live["msgs"]}
    assert {"HEARTBEAT", "WIND_COV", "WIND", "DEBUG_VECT", "AIRFLOW_ESTIMATE"} <= kinds, kinds
    hb = of(live, "HEARTBEAT")
    assert len(hb) >= t["flight_s"] - 3
    assert all(h.type == live_dialect().MAV_TYPE_ONBOARD_CONTROLLER for h in hb)
    # 10 Hz estimates once the filter runs.
    n = len(of(live, "AIRFLOW_ESTIMATE"))
    assert n > 8.0 * (t["flight_s"] - 4.0), n
    assert len(of(live, "WIND_COV")) > 8.0 * (t["flight_s"] - 5.0)


def live_dialect():
    import pymavlink.dialects.v20.whisker as w

    return w


def test_wind_cov_sigmas_and_accuracy(live):
    wc = of(live, "WIND_COV")
    est = {e.time_usec: e for e in of(live, "AIRFLOW_ESTIMATE")}
    for i, m in enumerate(wc):
        for k in ("wind_x", "wind_y", "wind_z", "var_horiz", "var_vert",
                  "horiz_accuracy", "vert_accuracy", "wind_alt"):
            assert math.isfinite(getattr(m, k)), (k, m)
        # 1-sigma accuracy from the covariance: always > 0; the variability needs a
        # second estimate.
        assert m.horiz_accuracy > 0.0 and m.vert_accuracy > 0.0, m
        if i > 0:
            assert m.var_horiz > 0.0 and m.var_vert > 0.0, m
        # Same estimate as the AIRFLOW_ESTIMATE of that time, bit for bit.
        e = est[m.time_usec]
        assert (m.wind_x, m.wind_y, m.wind_z) == (e.wind_n, e.wind_e, e.wind_d)
        # horiz_accuracy = sqrt(var_n + var_e), vert_accuracy = sqrt(var_d).
        assert m.horiz_accuracy == pytest.approx(math.sqrt(e.wind_var_n + e.wind_var_e), rel=1e-5)
        assert m.vert_accuracy == pytest.approx(math.sqrt(e.wind_var_d), rel=1e-5)
        # From the ground to the 1.5 m hover: altitude above the origin, up.
        assert -0.5 < m.wind_alt < 3.0, m


def test_wind_direction_speed_match_wind_cov(live):
    """WIND follows the WIND_COV of the same estimate on the link."""
    pairs = []
    last_cov = None
    for m in live["msgs"]:
        if m.get_type() == "WIND_COV":
            last_cov = m
        elif m.get_type() == "WIND":
            assert last_cov is not None
            pairs.append((last_cov, m))
            last_cov = None
    assert len(pairs) == len(of(live, "WIND")) == len(of(live, "WIND_COV"))
    strong = 0
    for c, w in pairs:
        assert 0.0 <= w.direction < 360.0, w
        assert w.speed == pytest.approx(math.hypot(c.wind_x, c.wind_y), rel=1e-5, abs=1e-6)
        assert w.speed_z == c.wind_z
        if w.speed > 0.5:
            strong += 1
            # Where the air comes from: opposite of (wind_x, wind_y).
            frm = math.degrees(math.atan2(-c.wind_y, -c.wind_x)) % 360.0
            d = (w.direction - frm + 180.0) % 360.0 - 180.0
            assert abs(d) < 0.01, (w, c)
    # The blowers blow from the south (air moving north): WIND says ~180°.
    t = live["truth"]
    in_wind = [w for c, w in pairs if t["wind_from_us"] <= c.time_usec]
    assert strong > 50 and len(in_wind) > 50
    dirs = [w.direction for w in in_wind[len(in_wind) // 4:]]
    mean = sum(dirs) / len(dirs)
    assert abs(mean - 180.0) < 15.0, mean


def test_debug_vect_names_and_values(live):
    dv = of(live, "DEBUG_VECT")
    est = {e.time_usec: e for e in of(live, "AIRFLOW_ESTIMATE")}
    names = {}
    for v in dv:
        assert v.name in ("F_TOUCH", "F_DRAG", "V_AIR"), v.name
        names[v.name] = names.get(v.name, 0) + 1
        e = est[v.time_usec]
        expect = {
            "F_TOUCH": (e.f_touch_n, e.f_touch_e, e.f_touch_d),
            "F_DRAG": (e.f_drag_n, e.f_drag_e, e.f_drag_d),
            "V_AIR": (e.v_air_x, e.v_air_y, e.v_air_z),
        }[v.name]
        assert (v.x, v.y, v.z) == expect, v
    n = len(of(live, "WIND_COV"))
    assert names == {"F_TOUCH": n, "F_DRAG": n, "V_AIR": n}, names


def interp(truth, t_us):
    """Truth row just before t_us (the truth is at 50 Hz; None outside)."""
    rows = truth["truth"]
    lo, hi = 0, len(rows)
    while lo < hi:
        mid = (lo + hi) // 2
        if rows[mid]["t_us"] <= t_us:
            lo = mid + 1
        else:
            hi = mid
    if lo == 0 or lo >= len(rows):
        return None
    return rows[lo - 1]


def test_airflow_estimate_against_truth(live):
    d = live_dialect()
    t = live["truth"]
    ok = d.AIRFLOW_HEALTH_FILTER_OK
    windows = {k: (a, b) for k, (a, b) in t["windows"].items()}
    err = {k: {"n": 0, "wind": [0.0, 0.0], "touch_max": 0.0, "drag": [0.0, 0.0],
               "touch_truth": 0.0, "wind_truth": 0.0} for k in windows}
    for e in of(live, "AIRFLOW_ESTIMATE"):
        # f_ext = f_drag + f_touch (float32 sums).
        for a, b, c in (("n", "n", "n"), ("e", "e", "e"), ("d", "d", "d")):
            x = getattr(e, f"f_ext_{a}")
            y = getattr(e, f"f_drag_{b}") + getattr(e, f"f_touch_{c}")
            if math.isnan(y):  # before the filter initialized: NaN throughout
                assert math.isnan(x), e
            else:
                assert x == pytest.approx(y, abs=1e-5), e
        if not (e.health & ok):
            continue
        assert e.airflow_source == d.AIRFLOW_SOURCE_WHISKER_MODEL, e
        for k in ("wind_var_n", "wind_var_e", "wind_var_d", "f_touch_var_n", "f_touch_var_e",
                  "f_touch_var_d", "v_air_var_x", "f_drag_var_n"):
            v = getattr(e, k)
            assert math.isfinite(v) and v > 0.0, (k, e)
        row = interp(t, e.time_usec)
        if row is None:
            continue
        for k, (a, b) in windows.items():
            if not (a <= row["sim_s"] <= b):
                continue
            w = err[k]
            w["n"] += 1
            for i, (ax) in enumerate(("n", "e")):
                w["wind"][i] += getattr(e, f"wind_{ax}") - row["wind"][i]
                w["drag"][i] += getattr(e, f"f_drag_{ax}") - row["drag"][i]
            w["touch_max"] = max(w["touch_max"], math.hypot(e.f_touch_n - row["touch"][0],
                                                            e.f_touch_e - row["touch"][1]))
            w["touch_truth"] = math.hypot(*row["touch"])
            w["wind_truth"] = math.hypot(*row["wind"])
    summary = {}
    for k, w in err.items():
        assert w["n"] >= 15, (k, w)
        mean_wind = math.hypot(*(x / w["n"] for x in w["wind"]))
        mean_drag = math.hypot(*(x / w["n"] for x in w["drag"]))
        summary[k] = dict(n=w["n"], mean_wind_xy=mean_wind, mean_drag_xy=mean_drag,
                          touch_xy_max=w["touch_max"], wind_truth=w["wind_truth"],
                          touch_truth=w["touch_truth"])
    # For the Rust side's log (pytest captures stdout).
    Path(os.environ["WHISKERD_LIVE_TRUTH"] + ".errors.json").write_text(json.dumps(summary))
    tol = t["tolerances"]
    for k, s in summary.items():
        assert s["mean_wind_xy"] < tol["wind_xy_mean"], (k, summary)
        assert s["mean_drag_xy"] < tol["drag_xy_mean"], (k, summary)
        assert s["touch_xy_max"] < tol["touch_xy_max"], (k, summary)
    assert summary["wind"]["wind_truth"] > 3.0, summary
    assert summary["pull"]["touch_truth"] > 3.4, summary


def test_daemon_recording_of_the_flight_decodes(live):
    """The daemon's own recording of this flight, as mavlogdump.py would read it."""
    from pymavlink import mavutil

    t = live["truth"]
    counts = {}
    last = 0.0
    for path in t["recording"]:
        conn = mavutil.mavlink_connection(path, dialect="whisker")
        while True:
            m = conn.recv_match()
            if m is None:
                break
            kind = m.get_type()
            assert kind != "BAD_DATA", m
            counts[kind] = counts.get(kind, 0) + 1
            assert m._timestamp >= last - 1e-6
            last = m._timestamp
        conn.close()
    assert counts == t["recorded_counts"]
    # What the recording must hold: the autopilot's inputs, our whisker readings and
    # every output.
    for kind in ("HEARTBEAT", "ODOMETRY", "HIGHRES_IMU", "SERVO_OUTPUT_RAW", "WHISKER_RAW",
                 "COMMAND_LONG", "COMMAND_ACK", "WIND_COV", "WIND", "DEBUG_VECT",
                 "AIRFLOW_ESTIMATE", "WHISKER_SIM_TRUTH"):
        assert counts.get(kind, 0) > 0, (kind, counts)
    # Everything the ground station got was recorded (the GCS link may still have been
    # starting when the first estimates went out, never the other way round).
    for kind in ("WIND_COV", "WIND", "DEBUG_VECT", "AIRFLOW_ESTIMATE"):
        assert counts[kind] >= len(of(live, kind)), kind
