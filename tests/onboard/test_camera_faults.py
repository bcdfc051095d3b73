"""The runner under camera faults (issue 30), the vehicle's own camera stream passing through a
fault-injecting relay (deepflight/harness/relay.py CameraFaults) on its way to the runner.

A frozen image (new timestamps, the old picture) is caught by its pixels: hover, said on
stderr, in the log and to the autopilot by STATUSTEXT, and flight again when real frames
return. A frozen timestamp, a stall and frames later than one decision period leave the
runner without a fresh frame: hover after --stale-frame. Half rate and frames out of order
carry enough: the runner flies on, dropping (and counting) the older frames. Real time
promises verdicts, not outcomes.
"""
import time

import pytest

from deepflight.harness.relay import CameraFaults
from runner_helpers import states

pytestmark = pytest.mark.slow

# (fault, wall seconds at the vehicle's 3x: three times as much camera time)
PHASES = (("freeze_image", 1.2), (None, 1.2), ("freeze_time", 0.8), (None, 1.0), ("late", 0.8), (None, 1.0),
          ("half_rate", 1.2), ("reorder", 1.2), (None, 0.6))


def test_camera_faults_hover_until_real_frames_return_and_thin_streams_fly_on(flight, models, tmp_path):
    faults = CameraFaults(late_s=0.15)  # 0.45 s of camera time at 3x: older than one decision period
    total = sum(p[1] for p in PHASES)
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "%.1f" % (total + 1.5),
               camera_faults=faults)
    f.wait_in_control()
    time.sleep(1.0)
    switched = []
    for mode, seconds in PHASES:
        faults.mode = mode
        switched.append((time.monotonic(), mode))
        time.sleep(seconds)
    rc, err = f.wait_runner(30)
    assert rc == 0, err
    log = f.log()
    offset = log[0]["monotonic_minus_t_s"]  # the runner's t_s on this process's monotonic clock

    def fault_at(t_s):
        t = t_s + offset
        return [m for ts, m in switched if ts <= t][-1:] or ["before"]

    verdicts = [(r["t_s"], r["action"], r["reason"], fault_at(r["t_s"])[0]) for r in log if r["type"] == "safety"]
    print("\n" + "\n".join("%7.2f %-5s %-14s %s" % (t, a, m, why) for t, a, why, m in verdicts))
    hovers = [(m, why) for _, a, why, m in verdicts if a == "hover"]
    assert ("freeze_image", "camera frozen (one image 0.5 s, moving): hovering") in hovers, verdicts
    assert any(m == "freeze_time" and "no camera frame" in why for m, why in hovers), verdicts
    assert any(m == "late" and "no camera frame" in why for m, why in hovers), verdicts
    # thin streams fly on: no hover while at half rate or out of order (a recovery's verdict aside)
    assert not [m for m, _ in hovers if m in ("half_rate", "reorder")], verdicts
    # each hover ended: real frames brought the policy back, and the flight ended by its duration
    acts = [a for _, a, _, _ in verdicts]
    assert acts[-1] == "fly" and log[-1]["reason"].startswith("flight duration")
    drops = log[-1]["camera_drops"]
    assert drops["late"] > 0 and drops["not_newer"] > 0 and drops["stale"] > 0, drops
    assert "camera frozen" in err
    vlog = f.vlog()
    said = [r["text"] for r in vlog if r["type"] == "companion_statustext"]
    assert any(t.startswith("camera frozen") for t in said), said  # the autopilot heard it
    # hovering means zero speed and yaw rate at the vehicle
    vst = [s for s in states(vlog) if s["mode"] == "OFFBOARD" and s["setpoint"] and s["setpoint"].get("velocity")]
    assert any(s["setpoint"]["velocity"] == [0.0, 0.0] and s["setpoint"]["yaw_rate_rad_s"] == 0.0 for s in vst)
    rate = log[-1]["decision_rate_camera_hz"]
    print("decision rate %.2f Hz of camera time, drops %s" % (rate, drops))
