#!/usr/bin/env python3
"""The daemon at nominal rates against the simulated world's mock autopilot, as separate
processes over UDP loopback: start-up time to READY=1 and to the first HEARTBEAT, CPU use
and resident memory while it estimates.

usage: pkg/measure-daemon.py [--qemu] [--bin PATH] [--seconds S]

--qemu runs PATH (default: the aarch64 package's binary extracted by .ci/package-check)
under qemu-aarch64; without it PATH defaults to target/release/whiskerd. The mock is
target/release/hil (`hil live hil/scenarios/hover.toml --bridge`: PX4 streams at the rates
the daemon asks for, four whiskers at 50 Hz). Under qemu the CPU and memory are the
emulator's, which translates every aarch64 instruction: an upper bound for a real board of
similar clock.
"""

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HZ = os.sysconf("SC_CLK_TCK")


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def mavlink2_frames(data):
    """(sysid, compid, msgid) of each MAVLink 2 frame in a datagram."""
    i = 0
    while i + 10 <= len(data):
        if data[i] != 0xFD:
            i += 1
            continue
        n, incompat = data[i + 1], data[i + 2]
        sysid, compid = data[i + 5], data[i + 6]
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        yield sysid, compid, msgid
        i += 12 + n + (13 if incompat & 1 else 0)


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / HZ  # utime + stime


def rss_kb(pid):
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in ("VmRSS", "VmHWM"):
                out[k] = int(v.split()[0])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--qemu", action="store_true")
    ap.add_argument("--bin")
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    binary = args.bin or os.path.join(
        ROOT,
        "target/package-check/arm64/usr/bin/whiskerd" if args.qemu else "target/release/whiskerd",
    )
    cmd = (["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"] if args.qemu else []) + [binary]

    tmp = tempfile.mkdtemp(prefix="whiskerd-measure-")
    ap_port, gcs_port = free_port(), free_port()
    with open(os.path.join(ROOT, "config/hexarotor.toml")) as f:
        vehicle = f.read()
    config = os.path.join(tmp, "whiskerd.toml")
    with open(config, "w") as f:
        f.write(vehicle)
        f.write(
            f'\n[daemon]\nautopilot = "udpin:127.0.0.1:{ap_port}"\n'
            f'outputs = ["udpout:127.0.0.1:{gcs_port}"]\n'
            'whisker_source = "mavlink"\nsystem_id = 1\n'
            f'record_dir = "{tmp}/rec"\n'
        )
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.05)
    notify_path = os.path.join(tmp, "notify")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    notify.setblocking(False)

    mock = subprocess.Popen(
        [os.path.join(ROOT, "target/release/hil"), "live",
         os.path.join(ROOT, "hil/scenarios/hover.toml"),
         "--autopilot", f"udpout:127.0.0.1:{ap_port}", "--bridge"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    env = dict(os.environ, NOTIFY_SOCKET=notify_path, RUST_LOG="warn")
    t0 = time.monotonic()
    daemon = subprocess.Popen(cmd + ["run", "--config", config], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ready = heartbeat = None
    counts = {}
    window = None
    try:
        while time.monotonic() - t0 < args.seconds + 5.0:
            if daemon.poll() is not None:
                sys.exit(f"whiskerd exited: {daemon.stderr.read().decode()}")
            try:
                while True:
                    msg = notify.recv(4096).decode()
                    if ready is None and "READY=1" in msg.split("\n"):
                        ready = time.monotonic() - t0
            except BlockingIOError:
                pass
            try:
                data = gcs.recv(65536)
            except socket.timeout:
                data = b""
            now = time.monotonic() - t0
            for _sys, comp, msgid in mavlink2_frames(data):
                if comp != 191:
                    continue
                if msgid == 0 and heartbeat is None:
                    heartbeat = now
                if window is not None:
                    counts[msgid] = counts.get(msgid, 0) + 1
            # Measure over the last `seconds`, after 5 s of start-up and take-off.
            if window is None and now >= 5.0:
                window = (now, cpu_seconds(daemon.pid))
        t_end, cpu_end = time.monotonic() - t0, cpu_seconds(daemon.pid)
        mem = rss_kb(daemon.pid)
    finally:
        daemon.send_signal(signal.SIGTERM)
        try:
            daemon.wait(timeout=15)
        except subprocess.TimeoutExpired:
            daemon.kill()
        mock.terminate()
        mock.wait()
    span = t_end - window[0]
    cpu = (cpu_end - window[1]) / span
    label = "aarch64 under qemu-aarch64" if args.qemu else "native"
    print(f"whiskerd {label}: {' '.join(cmd)}")
    print(f"  binary {os.path.getsize(binary) / 1e6:.2f} MB")
    print(f"  start to READY=1 {ready:.3f} s, to first HEARTBEAT {heartbeat:.3f} s"
          if ready is not None and heartbeat is not None
          else f"  READY {ready}, HEARTBEAT {heartbeat}")
    print(f"  over {span:.1f} s at nominal rates: CPU {100 * cpu:.1f} % of one core, "
          f"RSS {mem['VmRSS'] / 1024:.1f} MB (peak {mem['VmHWM'] / 1024:.1f} MB)")
    rate = {name: counts.get(i, 0) / span for name, i in
            [("HEARTBEAT", 0), ("WIND_COV", 231), ("DEBUG_VECT", 250)]}
    print("  published per second at the GCS: "
          + ", ".join(f"{k} {v:.1f}" for k, v in rate.items()))
    print(f"  exit {daemon.returncode}")


if __name__ == "__main__":
    main()
