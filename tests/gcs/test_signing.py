"""MAVLink 2 signing against a live daemon: pymavlink plays an ArduPilot autopilot that
signs with the daemon's key (as `signing setup` in MAVProxy leaves a vehicle), on the
daemon's signed-only autopilot link.

Run by tests/gcs_signing.rs, which sets:
- WHISKERD_SIGN_PORT: the daemon's `udpin:` port;
- WHISKERD_SIGN_KEY: the 32-byte key, as 64 hex digits;
- WHISKERD_SIGN_RESULT: a JSON file to write what was sent (the Rust side compares the
  daemon's counters with it once this script has ended).

Checked here: every frame the daemon sends is signed with the key (pymavlink verifies each
signature and its timestamp; a frame that fails is BAD_DATA), with link id 0, from
(system 1, component 191); the daemon acts on signed frames (it adopts the autopilot from a
signed HEARTBEAT and moves to its next stream request once a signed COMMAND_ACK accepts
the first one). Then unsigned frames, frames signed with another key and replays of frames
the autopilot signed earlier are sent, K of each kind, for the daemon to drop and count.
"""

import json
import os
import time
from pathlib import Path

import pytest

K = 40
SYS, COMP = 1, 1


def _env(name):
    v = os.environ.get(name)
    if not v:
        pytest.skip(f"{name} not set (this test is run by tests/gcs_signing.rs)")
    return v


def test_signed_exchange_then_attacks(dialect):
    port = int(_env("WHISKERD_SIGN_PORT"))
    key = bytes.fromhex(_env("WHISKERD_SIGN_KEY"))
    result = Path(_env("WHISKERD_SIGN_RESULT"))
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", dialect="whisker", source_system=SYS, source_component=COMP
    )
    conn.setup_signing(key, sign_outgoing=True, link_id=3)
    mav = conn.mav
    d = dialect

    signed_sent = []

    def send(msg):
        mav.send(msg)
        signed_sent.append(bytes(msg.get_msgbuf()))

    def heartbeat():
        return d.MAVLink_heartbeat_message(
            d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, d.MAV_STATE_STANDBY, 3
        )

    from_daemon = []
    before_reply = None
    bad = 0
    acked = []
    last_hb = 0.0
    deadline = time.monotonic() + 30.0
    # The exchange: until the daemon has sent 3 HEARTBEATs and asked for a second stream.
    while time.monotonic() < deadline:
        now = time.monotonic()
        if now - last_hb > 0.5:
            send(heartbeat())
            last_hb = now
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if before_reply is None:
            # Frames sent before the daemon's first reply may have gone out before its
            # socket was bound; every one after it reaches the daemon.
            before_reply = len(signed_sent) - 1
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        from_daemon.append(m)
        if (
            m.get_type() == "COMMAND_LONG"
            and m.command == d.MAV_CMD_SET_MESSAGE_INTERVAL
            and int(m.param1) not in acked
        ):
            acked.append(int(m.param1))
            send(
                d.MAVLink_command_ack_message(
                    d.MAV_CMD_SET_MESSAGE_INTERVAL,
                    d.MAV_RESULT_ACCEPTED,
                    0,
                    0,
                    m.get_srcSystem(),
                    m.get_srcComponent(),
                )
            )
        hbs = [x for x in from_daemon if x.get_type() == "HEARTBEAT"]
        if len(hbs) >= 3 and len(acked) >= 2:
            break

    assert bad == 0, f"{bad} frames from the daemon failed pymavlink's signature check"
    assert from_daemon, "nothing received from the daemon"
    for m in from_daemon:
        assert m.get_signed(), m
        assert m._link_id == 0, m
        assert (m.get_srcSystem(), m.get_srcComponent()) == (SYS, 191), m
    hbs = [x for x in from_daemon if x.get_type() == "HEARTBEAT"]
    assert len(hbs) >= 3 and all(h.type == d.MAV_TYPE_ONBOARD_CONTROLLER for h in hbs)
    # The second request proves the daemon accepted the signed ACK of the first.
    assert len(acked) >= 2, acked
    assert mav.signing.goodsig_count == len(from_daemon)
    assert mav.signing.badsig_count == 0

    # The attacks, paced so that no datagram is lost on the loopback.
    plain = d.MAVLink(None, srcSystem=SYS, srcComponent=COMP)
    other = d.MAVLink(None, srcSystem=SYS, srcComponent=COMP)
    other.signing.secret_key = bytes(b ^ 0x55 for b in key)
    other.signing.sign_outgoing = True
    other.signing.link_id = 3
    other.signing.timestamp = mav.signing.timestamp + 1000
    replays = [signed_sent[i % len(signed_sent)] for i in range(K)]
    for i in range(K):
        conn.write(heartbeat().pack(plain))
        time.sleep(0.002)
        conn.write(heartbeat().pack(other))
        time.sleep(0.002)
        conn.write(replays[i])
        time.sleep(0.002)
    # A last good frame, then quiet so that the daemon has read everything.
    send(heartbeat())
    time.sleep(0.5)
    result.write_text(
        json.dumps(
            {
                "unsigned": K,
                "wrong_key": K,
                "replayed": K,
                "signed": len(signed_sent),
                "signed_maybe_lost": before_reply,
                "received": len(from_daemon),
            }
        )
    )
    conn.close()
