"""The onboard runner's frame-capture-to-setpoint latency on loopback, per sensor and backend (issues 5 and 29, "Speed").

For each model folder and each backend (float32 TorchScript, int8 TorchScript, ONNX
Runtime) this starts ``deepflight fly --sensor S`` as its own process, one inference
thread, with S the sensor the model's record names (``modelfile.file_sensor``), against a
stand-in autopilot and sensor stream in this process, both on loopback UDP:

- the stream sends 30 Hz readings in the simulated vehicle's format (``deepflight sitl
  --sensor S``, :mod:`deepflight.link.camera_stream`), each stamped with its capture time on
  the OS monotonic clock (shared by every process): rgb 84x84 RGB8 frames; depth 84x84
  DEPTH16 images (uint16 mm, 0 = no depth) on the camera port; laser SCAN16 scans (1 x 1081
  uint16 mm) on the port ``fly --camera`` reads for ``--sensor laser``, each with its
  OBSTACLE_DISTANCE on MAVLink as the vehicle sends it;
- the autopilot is a PX4 heartbeat already armed, airborne and in OFFBOARD, so the runner
  takes control at once, and it records every SET_POSITION_TARGET_LOCAL_NED it receives.

Latency is the runner's setpoint write time (its log's decision ``t_s`` mapped onto the
monotonic clock) minus the capture time of the reading that drove the decision. The
setpoint rate is what arrived at the autopilot per second (and the longest gap), the CPU
share the runner process's user+system time over the flight (100 % = one core).

    python benchmarks/runner_latency.py models/ [models/laser/ ...] [--seconds 20]
    python benchmarks/runner_latency.py --sensors rgb depth laser [--seconds 20]

``--sensors`` flies each sensor's shipped folder, or, for a sensor with none shipped (depth,
for now), a seeded untrained network exported into a temporary folder
(``benchmarks/sensor_models.py``); the lines above the table say which.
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sensor_models import model_dir  # noqa: E402

from deepflight.autopilot_bridge.protocol.obstacles import obstacle_distance, sector_of_beams  # noqa: E402
from deepflight.common.modelfile import FILE_NAMES, INT8, TS, ModelFileError, file_sensor  # noqa: E402
from deepflight.common.sensors import LASER_BEAMS, LASER_RANGE_M, MM_PER_M, SENSORS  # noqa: E402
from deepflight.link.camera_stream import DEPTH16, POLICY_SIZE, SCAN16, CameraStreamWriter  # noqa: E402
from deepflight.link.modes import px4_custom_mode  # noqa: E402
from deepflight.harness.sitl_eval import free_udp_port  # noqa: E402
from deepflight.sim.config import LaserConfig  # noqa: E402
from deepflight.sim.laser import beam_angles  # noqa: E402

M = mavutil.mavlink
BACKENDS = [("float32 TorchScript", "ts"), ("int8 TorchScript", "int8"), ("ONNX Runtime", "onnx")]
CAMERA_HZ = 30.0  # the vehicle's camera_rate_hz default, every sensor's stream alike
READINGS = 8  # distinct readings sent in turn: none repeats the one before (a frozen sensor hovers the runner)
DEPTH_MAX_MM = 12000  # depth readings 0 (no depth) to past the 10 m the depth frame encodes


def stand_in_readings(sensor, rng):
    """READINGS (image, pixel format) of ``sensor`` as the simulated vehicle streams them."""
    w, h = POLICY_SIZE
    if sensor == "rgb":
        return [(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), None) for _ in range(READINGS)]
    if sensor == "depth":
        return [(rng.integers(0, DEPTH_MAX_MM + 1, (h, w)).astype(np.uint16), DEPTH16) for _ in range(READINGS)]
    range_mm = int(LASER_RANGE_M * MM_PER_M)  # a beam without an echo reads the range
    return [(rng.integers(100, range_mm + 1, (1, LASER_BEAMS)).astype(np.uint16), SCAN16) for _ in range(READINGS)]


def cpu_s(pid):
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_backend(model, backend, seconds, workdir, extra=(), name=None, sensor=None):
    """One flight of ``seconds``; ``extra``: more ``deepflight fly`` options (``name`` tells the
    flight's log from the others' in ``workdir``); ``sensor``: what the stand-in streams and
    ``fly --sensor`` (None: the one ``model``'s record names)."""
    sensor = sensor or file_sensor(model)
    mav_port, cam_port = free_udp_port(), free_udp_port()
    log = os.path.join(workdir, "runner-%s.jsonl" % (name or "%s-%s" % (sensor, backend)))
    runner = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "fly", "--model", model, "--backend", backend,
                               "--sensor", sensor, "--mavlink", "udpin:127.0.0.1:%d" % mav_port,
                               "--camera", "udp:127.0.0.1:%d" % cam_port,
                               "--log", log, "--duration", str(seconds)] + list(extra),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ap = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % mav_port, source_system=1, source_component=1)
    cam = CameraStreamWriter((("127.0.0.1", cam_port),))
    readings = stand_in_readings(sensor, np.random.default_rng(0))
    sectors = sector_of_beams(beam_angles(LaserConfig())) if sensor == "laser" else None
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
                image, fmt = readings[len(capture) % len(readings)]
                t_us = int(time.monotonic() * 1e6)
                seq = cam.send(t_us, t_us, image, fmt)
                capture[seq] = t_us * 1e-6
                if fmt == SCAN16:  # the vehicle sends each scan's OBSTACLE_DISTANCE on MAVLink too
                    ap.mav.send(obstacle_distance(ap.mav, t_us, image[0], sectors, LASER_RANGE_M))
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
    p.add_argument("models", nargs="*", metavar="MODEL_DIR",
                   help="folders with dqn.ts, dqn_int8.ts and dqn.onnx (deepflight export)")
    p.add_argument("--sensors", nargs="+", choices=SENSORS, default=[], metavar="SENSOR",
                   help="also each of these sensors' model folder (%s): shipped, or untrained and exported here"
                        % ", ".join(SENSORS))
    p.add_argument("--seconds", type=float, default=20.0, help="flight per backend (default 20)")
    p.add_argument("--json", help="write the figures here")
    args = p.parse_args()
    if not args.models and not args.sensors:
        p.error("give a MODEL_DIR or --sensors")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folders = [(d, "given", "%s (given)" % d) for d in args.models] + [model_dir(s, tmp) for s in args.sensors]
        for folder, source, what in folders:
            model = os.path.join(folder, FILE_NAMES[TS])
            try:
                sensor = file_sensor(model)
            except ModelFileError as e:
                print("runner_latency.py: error: %s" % e, file=sys.stderr)
                return 2
            for label, backend in BACKENDS:
                row = {"sensor": sensor, "source": source, "folder": what, "backend": backend, "label": label}
                if backend == INT8 and not os.path.exists(os.path.join(folder, FILE_NAMES[INT8])):
                    row["missing"] = FILE_NAMES[INT8]  # a laser export whose int8 missed its gate
                else:
                    row.update(run_backend(model, backend, args.seconds, tmp, sensor=sensor,
                                           name="%d-%s-%s" % (len(rows), sensor, backend)))
                rows.append(row)
    print("runner on loopback, sensor stream %.0f Hz, 1 inference thread, %.0f s per backend, %d CPUs"
          % (CAMERA_HZ, args.seconds, os.cpu_count()))
    for what in dict.fromkeys(r["folder"] for r in rows):
        print(what)
    print("%-8s%-11s%-22s%10s%10s%11s%14s%13s%11s" % ("sensor", "source", "backend", "p50 ms", "p99 ms", "decisions",
                                                     "setpoints Hz", "max gap ms", "CPU share"))
    for r in rows:
        head = "%-8s%-11s%-22s" % (r["sensor"], r["source"], r["label"])
        if "missing" in r:
            print(head + "%20s" % ("no %s here" % r["missing"]))
            continue
        print(head + "%10.2f%10.2f%11d%14.1f%13.1f%10.1f%%" % (r["latency_ms_p50"], r["latency_ms_p99"], r["decisions"],
                                                              r["setpoint_hz"], r["max_gap_ms"], 100 * r["cpu_share"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
