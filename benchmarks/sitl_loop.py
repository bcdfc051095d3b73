"""How fast the SITL vehicle runs, and how quickly it reacts (issue 3, "Speed").

Prints, in one run:

1. the highest real-time factor the vehicle holds on one core with the default telemetry
   and a 30 Hz camera stream (target >= 5x): the loop runs unpaced for a stretch of
   simulated flight, hovering in a random forest; then a paced run at 5x checks that it
   holds (no lag records);
2. the loopback latency at 1x from a setpoint sent (SET_POSITION_TARGET_LOCAL_NED) to the
   first telemetry message reflecting it (POSITION_TARGET_LOCAL_NED with the same value):
   median and p99 (target p99 < 5 ms + one 240 Hz physics tick = 9.2 ms). The vehicle runs
   in its own process, pinned to another core than the client when there are two.

    python benchmarks/sitl_loop.py [--sim-seconds 20] [--samples 300]
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _sink():
    """A bound socket nobody reads: sends to it cost what sends to a real client cost."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _hovering_sitl(speed: float):
    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig

    tel, cam = _sink(), _sink()
    cfg = SitlConfig(listen_host="127.0.0.1", listen_port=0, targets=(tel.getsockname(),),
                     camera_targets=(cam.getsockname(),), camera_rate_hz=30.0, speed=speed, seed=1)
    sitl = Sitl(cfg)
    sitl.autopilot.arm()
    sitl.autopilot.takeoff(2.0)
    return sitl, (tel, cam)


def realtime_factor(sim_seconds: float):
    sitl, socks = _hovering_sitl(0.0)
    try:
        sitl.run(3.0)  # take off first
        summary = sitl.run(sim_seconds)
        frames = sitl.camera.seq
    finally:
        sitl.close()
        for s in socks:
            s.close()
    return summary["speed_held"], frames


def paced_check(speed: float, sim_seconds: float):
    sitl, socks = _hovering_sitl(speed)
    try:
        summary = sitl.run(sim_seconds)
    finally:
        sitl.close()
        for s in socks:
            s.close()
    return summary


def latency(samples: int):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    cport, vport = _free_port(), _free_port()
    cmd = [sys.executable, "-m", "deepflight.cli", "sitl", "--listen", f"127.0.0.1:{vport}", "--target",
           f"127.0.0.1:{cport}", "--camera-rate", "30", "--camera-target", f"127.0.0.1:{_free_port()}",
           "--speed", "1"]
    pin = ["taskset", "-c", "0"] if (os.cpu_count() or 1) >= 2 and _has("taskset") else []
    proc = subprocess.Popen(pin + cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if pin:
        os.sched_setaffinity(0, {1})
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cport}", source_system=255)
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
        out = []
        for k in range(samples):
            vx = 0.2 + (k % 100) * 1e-3 + (k // 100) * 0.1
            t0 = time.perf_counter()
            conn.mav.set_position_target_local_ned_send(0, 1, 1, 8, 1479, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0)
            if k == 0:
                command(176, 1, 6)
            while True:
                m = conn.recv_match(type="POSITION_TARGET_LOCAL_NED", blocking=True, timeout=1.0)
                if m is None:
                    break
                if abs(m.vx - vx) < 1e-5:
                    out.append(time.perf_counter() - t0)
                    break
            time.sleep(0.05 - (time.perf_counter() - t0) % 0.05)  # 20 Hz, as MAVSDK streams
        return out
    finally:
        proc.terminate()
        proc.wait()
        conn.close()


def _has(tool: str) -> bool:
    from shutil import which

    return which(tool) is not None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=20.0)
    ap.add_argument("--samples", type=int, default=300)
    args = ap.parse_args(argv)
    if (os.cpu_count() or 1) >= 2:
        os.sched_setaffinity(0, {0})  # one core
    factor, frames = realtime_factor(args.sim_seconds)
    print(f"highest real-time factor (unpaced, one core, default telemetry + 30 Hz camera, "
          f"{frames} frames): {factor:.1f}x  (target >= 5x)")
    paced = paced_check(5.0, 10.0)
    print(f"paced at 5x for 10 simulated s: held {paced['speed_held']:.2f}x, lag records: {paced['lag_events']}")
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    lat = latency(args.samples)
    tick_ms = 1000 / 240
    if len(lat) < args.samples * 0.95:
        print(f"latency: only {len(lat)}/{args.samples} setpoints were reflected")
    lat_ms = sorted(x * 1000 for x in lat)
    p99 = lat_ms[min(len(lat_ms) - 1, int(round(0.99 * (len(lat_ms) - 1))))]
    print(f"setpoint -> telemetry latency at 1x over {len(lat_ms)} setpoints: median "
          f"{statistics.median(lat_ms):.2f} ms, p99 {p99:.2f} ms, max {lat_ms[-1]:.2f} ms "
          f"(target p99 < {5 + tick_ms:.1f} ms = 5 ms + one physics tick)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
