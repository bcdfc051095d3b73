"""`deepflight fly` against `deepflight sitl`: separate processes, loopback UDP, free ports.

One test per safety rule (issue 5), both autopilot personalities flown by the same runner,
and the refusal of a bad model before anything is armed.
"""
import math
import signal
import time

import numpy as np
import pytest

from deepflight.harness.relay import CameraFaults
from runner_helpers import states

pytestmark = pytest.mark.slow


def _takeover_free_flight_checks(f, rc, err, hold_mode):
    log = f.log()
    assert rc == 0, err
    end = [r for r in log if r["type"] == "end"][-1]
    decisions = [r for r in log if r["type"] == "decision"]
    assert end["decision_rate_camera_hz"] == pytest.approx(10.0, abs=0.5)  # 10 Hz of vehicle time
    assert np.median(np.diff([d["frame_t_s"] for d in decisions])) == pytest.approx(0.1, abs=0.01)
    assert end["setpoint_rate_hz"] >= 10.0
    # The vehicle turned the way the policy asked: FLU yaw rate, sent as -rate FRD, read back as FLU.
    vstates = states(f.vlog())
    rates = {round(s["setpoint"]["yaw_rate_rad_s"], 6) for s in vstates
             if s["mode"] in ("OFFBOARD", "GUIDED") and s["setpoint"] and "yaw_rate_rad_s" in s["setpoint"]}
    asked = {round(d["yaw_rate_rad_s"], 6) for d in decisions} | {0.0}
    assert rates and rates <= asked, (rates, asked)
    flying = [s for s in vstates if s["mode"] in ("OFFBOARD", "GUIDED") and s["pose"]["z"] > 1.8]
    assert len(flying) >= 30  # >= 3 s under the policy, at 2 m
    assert vstates[-1]["mode"] == hold_mode  # handed back in hold at the end
    return log


def test_px4_flight_streams_policy_setpoints_then_holds(flight, models, tmp_path):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "3")
    rc, err = f.wait_runner(90)
    time.sleep(0.5)
    log = _takeover_free_flight_checks(f, rc, err, "AUTO.LOITER")
    assert any(r.get("autopilot") == "px4" for r in log)
    assert "flight duration" in [r for r in log if r["type"] == "end"][-1]["reason"]


def test_ardupilot_personality_flown_by_the_same_runner(flight, models, tmp_path):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "3", autopilot="ardupilot")
    rc, err = f.wait_runner(90)
    time.sleep(0.5)
    log = _takeover_free_flight_checks(f, rc, err, "LOITER")
    assert any(r.get("autopilot") == "ardupilot" for r in log)


@pytest.mark.parametrize("bad", ["garbage", "checkpoint", "missing", "wrong_camera", "takeoff_without_arm"])
def test_refuses_to_start_before_arming(flight, models, tmp_path, bad):
    args = ["--takeoff"] if bad == "takeoff_without_arm" else ["--arm", "--takeoff"]
    model = models / "dqn.ts"
    if bad == "garbage":
        model = tmp_path / "dqn.ts"
        model.write_bytes(b"PK\x03\x04 not really a model" * 10)
    elif bad == "checkpoint":
        model = models.parent / "net.pt"
    elif bad == "missing":
        model = tmp_path / "nothing.ts"
    f = flight(tmp_path, model, *args, gcs=True, run_runner=False)
    cmd = f.runner_cmd(model, *args)
    if bad == "wrong_camera":
        cmd[cmd.index("--camera") + 1] = str(tmp_path / "no-such-video.avi")
    import subprocess

    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "refusing to start" in res.stderr
    hb = f.gcs.recv("HEARTBEAT", timeout=10)
    assert hb is not None and not hb.base_mode & 128  # never armed
    assert not any(r["armed"] for r in states(f.vlog()))


def test_wrong_output_shape_is_refused(flight, tmp_path):
    torch = pytest.importorskip("torch")

    class Five(torch.nn.Module):
        def forward(self, x):
            return x.float().mean(dim=(2, 3))[:, :1].repeat(1, 5)

    from deepflight.common.modelfile import stamp_manifest

    path = tmp_path / "five.ts"
    torch.jit.script(Five()).save(str(path))
    stamp_manifest(str(tmp_path), [path.name])  # listed as exported: the I/O check behind the sha256 is the test
    f = flight(tmp_path, path, "--arm", gcs=True, run_runner=False)
    import subprocess

    res = subprocess.run(f.runner_cmd(path, "--arm"), capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "expected float32 (1, 9)" in res.stderr, res.stderr
    hb = f.gcs.recv("HEARTBEAT", timeout=10)
    assert hb is not None and not hb.base_mode & 128


def test_stale_frames_hover_and_say_so_until_fresh_frames_return(flight, models, tmp_path):
    # the vehicle's own frames (its clock: a frame is judged late against its telemetry), stalled
    # for 1 s on their way to the runner
    faults = CameraFaults()
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "6", camera_faults=faults)
    f.wait_in_control()
    time.sleep(1.5)
    faults.mode = "stall"
    time.sleep(1.0)  # no frames: hover
    faults.mode = None
    rc, err = f.wait_runner(30)
    assert rc == 0, err
    verdicts = [r for r in f.log() if r["type"] == "safety"]
    acts = [v["action"] for v in verdicts]
    i = acts.index("hover", acts.index("fly"))
    assert "no camera frame" in verdicts[i]["reason"] and "hovering" in verdicts[i]["reason"]
    assert "fly" in acts[i:]  # fresh frames: back to the policy
    assert "no camera frame" in err
    # The vehicle was told zero speed and zero yaw rate while the frames were missing.
    hover_t = [r["t_s"] for r in f.log() if r["type"] == "safety"][i]
    decisions = [r for r in f.log() if r["type"] == "decision"]
    assert not any(hover_t < d["t_s"] < hover_t + 0.6 for d in decisions)
    vst = [s for s in states(f.vlog()) if s["mode"] == "OFFBOARD" and s["setpoint"]]
    assert any(s["setpoint"]["velocity"] == [0.0, 0.0] and s["setpoint"]["yaw_rate_rad_s"] == 0.0 for s in vst)


@pytest.mark.parametrize("policy", ["exit", "wait"])
def test_link_loss_stops_commanding_then_exits_or_waits(flight, models, tmp_path, policy):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "9", "--on-link-loss", policy,
               autopilot="ardupilot")
    f.wait_in_control()
    time.sleep(1.0)
    f.vehicle.proc.send_signal(signal.SIGSTOP)  # the autopilot falls silent
    t_stop = time.monotonic()
    try:
        if policy == "exit":
            rc, err = f.wait_runner(15)
            assert rc == 3, err
            assert 2.5 < time.monotonic() - t_stop < 8
            assert "link lost" in err
        else:
            f.wait_log(lambda r: r["type"] == "safety" and r["action"] == "pause", 10, "pause")
            n = len([r for r in f.log() if r["type"] == "decision"])
            time.sleep(1.0)
            assert len([r for r in f.log() if r["type"] == "decision"]) == n  # nothing commanded
    finally:
        f.vehicle.proc.send_signal(signal.SIGCONT)
    if policy == "wait":
        rc, err = f.wait_runner(30)
        assert rc == 0, err
        acts = [r["action"] for r in f.log() if r["type"] == "safety"]
        assert "fly" in acts[acts.index("pause"):]  # the link came back, the vehicle still GUIDED
        assert f.log()[-1]["reason"].startswith("flight duration")


def test_pilot_takeover_stops_setpoints_at_once_and_never_retakes(flight, models, tmp_path):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "20", gcs=True)
    f.wait_in_control()
    time.sleep(1.5)
    f.gcs.drain()  # a full socket buffer would drop the ACK
    ack = f.gcs.command(176, 1, 3)  # the ground station: POSCTL
    assert ack is not None and ack.result == 0
    rc, err = f.wait_runner(15)
    assert rc == 0, err
    end = f.log()[-1]
    assert "pilot or ground station took over" in end["reason"] and "POSCTL" in end["reason"]
    time.sleep(2.0)
    vst = states(f.vlog())
    t_switch = next(s["t_s"] for s in vst if s["mode"] == "POSCTL")
    after = [s for s in vst if s["t_s"] > t_switch]
    assert after and all(s["mode"] == "POSCTL" for s in after)  # never retaken
    # The runner learns of the switch from the next HEARTBEAT (1 Hz of vehicle time) and stops
    # at once: no setpoint reaches the vehicle later than that.
    runner_t = [r for r in f.log() if r["type"] == "decision"]
    last_sp = max(s["setpoint"]["t_s"] for s in vst if s["setpoint"] and "yaw_rate_rad_s" in s["setpoint"])
    assert last_sp <= t_switch + 1.1 and runner_t
    assert "commanded hold" not in err  # a takeover is not answered with a mode change


@pytest.mark.parametrize("rule", ["flight_time", "geofence"])
def test_limit_holds_position_and_hands_back(flight, models, tmp_path, rule):
    args = ["--max-flight-time", "2.5"] if rule == "flight_time" else ["--geofence", "1.5"]
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "20", *args, gcs=True)
    rc, err = f.wait_runner(60)
    assert rc == 0, err
    end = f.log()[-1]
    assert ("flight time limit" if rule == "flight_time" else "geofence") in end["reason"]
    assert end["flown_s"] < 8
    assert "commanded hold (AUTO.LOITER)" in err
    hb = f.gcs.recv("HEARTBEAT", timeout=5, cond=lambda m: m.custom_mode == (4 << 16) | (3 << 24))
    assert hb is not None  # AUTO.LOITER: held, the pilot's again
    if rule == "geofence":
        start = next(r for r in f.log() if r.get("text", "").startswith("in control"))["pose"]
        last = states(f.vlog())[-1]["pose"]
        assert math.hypot(last["x"] - start["x"], last["y"] - start["y"]) < 3.0


def test_speed_and_yaw_rate_limits_clamp_every_command(flight, models, tmp_path):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "3", "--max-speed", "0.5",
               "--max-yaw-rate", "0.2")
    rc, err = f.wait_runner(60)
    assert rc == 0, err
    d = [r for r in f.log() if r["type"] == "decision"]
    assert d and all(r["forward_m_s"] == 0.5 and abs(r["yaw_rate_rad_s"]) <= 0.2 + 1e-9 for r in d)
    vst = [s for s in states(f.vlog()) if s["mode"] == "OFFBOARD" and s["setpoint"] and s["setpoint"]["velocity"]]
    assert vst and all(s["setpoint"]["velocity"][0] <= 0.5 + 1e-9 for s in vst)
    speeds = [math.hypot(s["velocity"]["vx"], s["velocity"]["vy"]) for s in vst]
    assert max(speeds) < 0.5 * 1.25


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_commands_hold_and_exits_cleanly(flight, models, tmp_path, signum):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", gcs=True)
    f.wait_in_control()
    time.sleep(1.0)
    f.signal_runner(signum)
    rc, err = f.wait_runner(10)
    assert rc == 0, err
    assert f.log()[-1]["reason"] == "signal %d" % signum
    assert "commanded hold" in err
    hb = f.gcs.recv("HEARTBEAT", timeout=5, cond=lambda m: m.custom_mode == (4 << 16) | (3 << 24))
    assert hb is not None
