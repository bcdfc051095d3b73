"""How fast the SITL vehicle runs, and how quickly it reacts (issue 3, "Speed").

Prints, in one run:

1. the highest real-time factor the vehicle holds on one core with the default telemetry
   and a 30 Hz camera stream (target >= 5x): the loop runs unpaced for a stretch of
   simulated flight, hovering in a random forest; then a paced run at 5x checks that it
   holds (no lag records);
2. the loopback latency at 1x from a setpoint sent (SET_POSITION_TARGET_LOCAL_NED) to the
   first telemetry message reflecting it (POSITION_TARGET_LOCAL_NED with the same value):
   median and p99 (target p99 < 5 ms + one 240 Hz physics tick = 9.2 ms), taken at the
   client's socket (the kernel's receive timestamp) and, for comparison, as the Python
   client sees it. The vehicle runs in its own process; neither process is pinned. The
   vehicle's run-queue wait and the hypervisor's steal time over the same stretch are
   printed with it: CPU time taken by other load, not by the vehicle.

    python benchmarks/sitl_loop.py [--sim-seconds 20] [--samples 300]
"""
from __future__ import annotations

import argparse
import math
import os
import select
import socket
import statistics
import struct
import subprocess
import sys
import time

from deepflight.cli.options import add_forest_option
from deepflight.harness.sitl_eval import free_udp_port

# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS); the socket module names it only from Python 3.14.
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def _sink():
    """A bound socket nobody reads: sends to it cost what sends to a real client cost."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _hovering_sitl(speed: float, forest=None):
    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.sim.config import EnvConfig, forest_config

    tel, cam = _sink(), _sink()
    cfg = SitlConfig(listen_host="127.0.0.1", listen_port=0, targets=(tel.getsockname(),),
                     camera_targets=(cam.getsockname(),), camera_rate_hz=30.0, speed=speed, seed=1,
                     env=EnvConfig(forest=forest_config(forest)))
    sitl = Sitl(cfg)
    sitl.autopilot.arm()
    sitl.autopilot.takeoff(2.0)
    return sitl, (tel, cam)


def realtime_factor(sim_seconds: float, forest=None):
    sitl, socks = _hovering_sitl(0.0, forest)
    try:
        sitl.run(3.0)  # take off first
        summary = sitl.run(sim_seconds)
        frames = sitl.camera.seq
    finally:
        sitl.close()
        for s in socks:
            s.close()
    return summary["speed_held"], frames


def paced_check(speed: float, sim_seconds: float, forest=None):
    sitl, socks = _hovering_sitl(speed, forest)
    try:
        summary = sitl.run(sim_seconds)
    finally:
        sitl.close()
        for s in socks:
            s.close()
    return summary


def _cpu_interference(pid: int):
    """(run-queue wait of process ``pid``, steal of the whole machine), both in ms so far.

    Time the vehicle was ready to run but another task held its CPU, and time the
    hypervisor ran something else than this machine's CPUs: neither is the vehicle's doing,
    but either delays its answer. Printed with the latency so a bad p99 can be told apart.
    """
    try:
        with open(f"/proc/{pid}/schedstat") as f:
            wait_ms = int(f.read().split()[1]) * 1e-6
        with open("/proc/stat") as f:
            steal_ms = int(f.readline().split()[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
        return wait_ms, steal_ms
    except (OSError, IndexError, ValueError):
        return math.nan, math.nan


def latency(samples: int):
    """Setpoint -> reflection latencies (s): (at the client's socket, as pymavlink handed it over).

    The first is the vehicle's answer time: from just before the setpoint's ``sendto`` to
    the kernel's receive timestamp (SO_TIMESTAMPNS) of the datagram that carries the
    reflection, so the client's own wake-up and parsing do not count. The second adds
    them: it is what a Python client sees. Neither process is pinned: pinning the vehicle
    to one core makes it wait behind whatever else runs there while the other core idles.
    """
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    cport, vport = free_udp_port(), free_udp_port()
    cmd = [sys.executable, "-m", "deepflight.cli", "sitl", "--listen", f"127.0.0.1:{vport}", "--target",
           f"127.0.0.1:{cport}", "--camera-rate", "30", "--camera-target", f"127.0.0.1:{free_udp_port()}",
           "--speed", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cport}", source_system=255)
    sock = conn.port
    stamped = sys.platform.startswith("linux")
    if stamped:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    cmsg_room = socket.CMSG_SPACE(16)

    def reflection(vx: float, t_send_ns: int, deadline: float):
        """Read datagrams until the one reflecting ``vx``: (socket latency s, client latency s)."""
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                return None
            if not select.select([sock], [], [], left)[0]:
                continue
            data, anc, _, _ = sock.recvmsg(mavutil.UDP_MAX_PACKET_LEN, cmsg_room)
            t_seen = time.perf_counter()
            t_arrival_ns = None
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
                    sec, nsec = struct.unpack("qq", raw[:16])
                    t_arrival_ns = sec * 1_000_000_000 + nsec
            for m in conn.mav.parse_buffer(data) or []:
                if m.get_type() == "POSITION_TARGET_LOCAL_NED" and abs(m.vx - vx) < 1e-5:
                    at_socket = (t_arrival_ns - t_send_ns) * 1e-9 if t_arrival_ns is not None else math.nan
                    return at_socket, t_seen

    try:
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is not None, "no vehicle"

        def command(c, *p):
            p = list(p) + [0.0] * (7 - len(p))
            conn.mav.command_long_send(1, 1, c, 0, *p)
            return conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)

        command(400, 1)
        command(22, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))
        t_end = time.monotonic() + 6
        while time.monotonic() < t_end:
            conn.recv_match(blocking=True, timeout=0.1)
        # OFFBOARD needs a live setpoint: one first (a value no sample uses), then the switch,
        # so that no sample waits behind a command's round trip.
        conn.mav.set_position_target_local_ned_send(0, 1, 1, 8, 1479, 0, 0, 0, 0.1, 0, 0, 0, 0, 0, 0, 0)
        assert command(176, 1, 6).result == 0, "offboard refused"
        interference0 = _cpu_interference(proc.pid)
        at_socket, at_client = [], []
        for k in range(samples):
            vx = 0.2 + (k % 100) * 1e-3 + (k // 100) * 0.1
            t0 = time.perf_counter()
            t0_ns = time.time_ns()  # the clock of SO_TIMESTAMPNS
            conn.mav.set_position_target_local_ned_send(0, 1, 1, 8, 1479, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0)
            got = reflection(vx, t0_ns, t0 + 1.0)
            if got is not None:
                at_socket.append(got[0])
                at_client.append(got[1] - t0)
            time.sleep(0.05 - (time.perf_counter() - t0) % 0.05)  # 20 Hz, as MAVSDK streams
        interference1 = _cpu_interference(proc.pid)
        wait_ms, steal_ms = (b - a for a, b in zip(interference0, interference1))
        return at_socket if stamped else at_client, at_client, {"vehicle_rq_wait_ms": wait_ms,
                                                                "steal_ms": steal_ms}
    finally:
        proc.terminate()
        proc.wait()
        conn.close()


def _percentiles(seconds) -> str:
    ms = sorted(x * 1000 for x in seconds)
    if not ms:
        return "no samples"
    p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]
    return f"median {statistics.median(ms):.2f} ms, p99 {p99:.2f} ms, max {ms[-1]:.2f} ms"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=20.0)
    ap.add_argument("--samples", type=int, default=300)
    add_forest_option(ap)
    args = ap.parse_args(argv)
    if (os.cpu_count() or 1) >= 2:
        os.sched_setaffinity(0, {0})  # one core
    factor, frames = realtime_factor(args.sim_seconds, args.forest)
    print(f"highest real-time factor (unpaced, one core, default telemetry + 30 Hz camera, "
          f"{frames} frames): {factor:.1f}x  (target >= 5x)")
    paced = paced_check(5.0, 10.0, args.forest)
    print(f"paced at 5x for 10 simulated s: held {paced['speed_held']:.2f}x, lag records: {paced['lag_events']}")
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    lat, lat_client, interference = latency(args.samples)
    tick_ms = 1000 / 240
    if len(lat) < args.samples * 0.95:
        print(f"latency: only {len(lat)}/{args.samples} setpoints were reflected")
    target = f"(target p99 < {5 + tick_ms:.1f} ms = 5 ms + one physics tick)"
    print(f"setpoint -> telemetry latency at 1x over {len(lat)} setpoints, at the client's socket: "
          f"{_percentiles(lat)} {target}")
    print(f"  as a Python client sees it (pymavlink parse, client wake-up included): {_percentiles(lat_client)}")
    print(f"  meanwhile the vehicle waited {interference['vehicle_rq_wait_ms']:.0f} ms for a CPU held by other "
          f"tasks, and the hypervisor stole {interference['steal_ms']:.0f} ms of CPU time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
