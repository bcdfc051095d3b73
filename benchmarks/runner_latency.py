"""The onboard runner's frame-capture-to-setpoint latency on loopback, per backend (issue 5, "Speed").

For each backend (float32 TorchScript, int8 TorchScript, ONNX Runtime) this starts
``deepflight fly`` as its own process, one inference thread, against a stand-in autopilot
and camera in this process, both on loopback UDP:

- the camera sends 84x84 RGB frames at 30 Hz in the simulator's stream format, each
  stamped with its capture time on the OS monotonic clock (shared by every process);
- the autopilot is a PX4 heartbeat already armed, airborne and in OFFBOARD, so the runner
  takes control at once, and it records every SET_POSITION_TARGET_LOCAL_NED it receives.

Latency is the runner's setpoint write time (its log's decision ``t_s`` mapped onto the
monotonic clock) minus the capture time of the frame that drove the decision. The
setpoint rate is what arrived at the autopilot per second (and the longest gap), the CPU
share the runner process's user+system time over the flight (100 % = one core).

    python benchmarks/runner_latency.py models/ [--seconds 20]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from deepflight.link.camera_stream import CameraStreamWriter  # noqa: E402
from deepflight.link.modes import px4_custom_mode  # noqa: E402
from deepflight.harness.sitl_eval import free_udp_port  # noqa: E402

M = mavutil.mavlink
BACKENDS = [("float32 TorchScript", "ts"), ("int8 TorchScript", "int8"), ("ONNX Runtime", "onnx")]
CAMERA_HZ = 30.0


def cpu_s(pid):
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_backend(model, backend, seconds, workdir, extra=(), name=None):
    """One flight of ``seconds``; ``extra``: more ``deepflight fly`` options (``name`` tells the
    flight's log from the others' in ``workdir``)."""
    mav_port, cam_port = free_udp_port(), free_udp_port()
    log = os.path.join(workdir, "runner-%s.jsonl" % (name or backend))
    runner = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "fly", "--model", model, "--backend", backend,
                               "--mavlink", "udpin:127.0.0.1:%d" % mav_port, "--camera", "udp:127.0.0.1:%d" % cam_port,
                               "--log", log, "--duration", str(seconds)] + list(extra),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ap = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % mav_port, source_system=1, source_component=1)
    cam = CameraStreamWriter((("127.0.0.1", cam_port),))
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (84, 84, 3), dtype=np.uint8) for _ in range(8)]
    capture = {}  # seq -> capture time (monotonic s)
    setpoints = []  # receive times (monotonic s)
    t0 = time.monotonic()
    next_frame = next_hb = t0
    cpu0 = None
    t_cpu0 = None
    try:
        while runner.poll() is None and time.monotonic() - t0 < seconds + 60:
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 0.5
                boot_ms = int((now - t0) * 1000)
                ap.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                      M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                                      px4_custom_mode(6), M.MAV_STATE_ACTIVE)
                ap.mav.extended_sys_state_send(0, M.MAV_LANDED_STATE_IN_AIR)
                ap.mav.global_position_int_send(boot_ms, 473977420, 85455940, 490000, 2000, 0, 0, 0, 0)
            if now >= next_frame:
                next_frame += 1.0 / CAMERA_HZ
                t_us = int(time.monotonic() * 1e6)
                seq = cam.send(t_us, t_us, images[len(capture) % len(images)])
                capture[seq] = t_us * 1e-6
            while True:
                m = ap.recv_match(type="SET_POSITION_TARGET_LOCAL_NED", blocking=False)
                if m is None:
                    break
                setpoints.append(time.monotonic())
                if cpu0 is None:  # the runner is in control: its CPU use counts from here
                    cpu0, t_cpu0 = cpu_s(runner.pid), time.monotonic()
            if runner.poll() is None and cpu0 is not None:
                cpu1, t_cpu1 = cpu_s(runner.pid), time.monotonic()
            time.sleep(max(0.0, min(next_frame, next_hb) - time.monotonic()))
    finally:
        if runner.poll() is None:
            runner.terminate()
        err = runner.communicate()[1]
        cam.close()
        ap.close()
    recs = [json.loads(line) for line in open(log)]
    start = next(r for r in recs if r["type"] == "start")
    offset = start["monotonic_minus_t_s"]
    lat = np.array([(d["t_s"] + offset - capture[d["seq"]]) * 1e3 for d in recs if d["type"] == "decision"])
    if lat.size == 0:
        raise RuntimeError("runner made no decision:\n" + err)
    sp = np.array(setpoints)
    sp = sp[sp >= sp[0] + 1.0]  # past the first second
    return {"latency_ms_p50": float(np.percentile(lat, 50)), "latency_ms_p99": float(np.percentile(lat, 99)),
            "decisions": int(lat.size), "setpoint_hz": (len(sp) - 1) / (sp[-1] - sp[0]),
            "max_gap_ms": float(np.max(np.diff(sp)) * 1e3),
            "cpu_share": (cpu1 - cpu0) / (t_cpu1 - t_cpu0) if cpu0 is not None else float("nan")}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", help="folder with dqn.ts, dqn_int8.ts and dqn.onnx (deepflight export)")
    p.add_argument("--seconds", type=float, default=20.0, help="flight per backend (default 20)")
    p.add_argument("--json", help="write the figures here")
    args = p.parse_args()
    model = os.path.join(args.models, "dqn.ts")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, backend in BACKENDS:
            rows[backend] = run_backend(model, backend, args.seconds, tmp)
            rows[backend]["label"] = label
    print("runner on loopback, camera %.0f Hz, 1 inference thread, %.0f s per backend, %d CPUs"
          % (CAMERA_HZ, args.seconds, os.cpu_count()))
    print("%-22s%10s%10s%11s%14s%13s%11s" % ("backend", "p50 ms", "p99 ms", "decisions", "setpoints Hz",
                                             "max gap ms", "CPU share"))
    for r in rows.values():
        print("%-22s%10.2f%10.2f%11d%14.1f%13.1f%10.1f%%" % (r["label"], r["latency_ms_p50"], r["latency_ms_p99"],
                                                              r["decisions"], r["setpoint_hz"], r["max_gap_ms"],
                                                              100 * r["cpu_share"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
