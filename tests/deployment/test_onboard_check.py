"""`deepflight onboard-check` against the simulated vehicle (`deepflight sitl`) and a video file,
and the service's command (`fly --config`) flying it."""
import subprocess
import sys

import cv2
import numpy as np
import pytest

from deploy_helpers import ROOT
from sitl_helpers import Vehicle, free_udp_port

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def vehicle():
    v = Vehicle(speed=2.0)
    yield v
    v.stop()


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("clip") / "clip.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    for i in range(30):
        w.write(np.full((120, 160, 3), 8 * i, np.uint8))
    w.release()
    return path


def _check(*args, timeout=90):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "onboard-check"] + [str(a) for a in args],
                         capture_output=True, text=True, cwd=str(ROOT), timeout=timeout)
    lines = {}
    for ln in res.stdout.splitlines():
        if ln.startswith("  ["):
            status, name = ln[3:7].strip(), ln[9:21].strip()
            lines[name] = (status, ln[22:])
    return res, lines


def _conf(tmp_path, models, vehicle, clip, port=None, model="dqn_int8.ts"):
    p = tmp_path / "onboard.conf"
    p.write_text("[vehicle]\nmavlink = udpin:127.0.0.1:%d\n[camera]\nsource = %s\n[model]\npath = %s\nbackend = int8\n"
                 % (port or vehicle.client_ports[0], clip, models / model))
    return p


def test_passes_on_the_simulated_vehicle_and_a_video_file(models, vehicle, clip, tmp_path):
    res, lines = _check("--config", _conf(tmp_path, models, vehicle, clip), "--inferences", 20)
    assert res.returncode == 0, res.stdout + res.stderr
    assert lines["config"][0] == "ok" and lines["torch"][0] == "ok"
    for b in ("ts", "int8", "onnx"):
        status, detail = lines["model %s" % b]
        assert status == "ok" and "20 inferences, p50" in detail, (b, detail)
    assert lines["model int8"][1].startswith(str(models / "dqn_int8.ts"))
    assert lines["model trt"] == ("skip", "TensorRT (the tensorrt module) or CUDA is absent")
    assert lines["camera"][0] == "ok" and "10 frames 120x160x3" in lines["camera"][1]
    status, detail = lines["link"]
    assert status == "ok" and "px4 autopilot (system 1)" in detail and "disarmed" in detail
    assert res.stdout.strip().splitlines()[-1] == "result: ok (9 checks, 1 skipped)"


def test_fails_on_a_wrong_port(models, vehicle, clip, tmp_path):
    res, lines = _check("--config", _conf(tmp_path, models, vehicle, clip, port=free_udp_port()),
                        "--skip", "model,camera", "--heartbeat-timeout", 1.5)
    assert res.returncode == 1
    assert lines["link"][0] == "FAIL" and "no autopilot heartbeat on udpin:127.0.0.1:" in lines["link"][1]
    assert res.stdout.strip().splitlines()[-1] == "result: FAIL (link)"


def test_fails_on_a_missing_model_a_camera_and_a_serial_device(models, vehicle, clip, tmp_path):
    res, lines = _check("--model", tmp_path / "gone.ts", "--camera", tmp_path / "none.avi",
                        "--mavlink", "serial:/dev/ttyTHS9:921600", "--heartbeat-timeout", 1)
    assert res.returncode == 1
    assert lines["model"] == ("FAIL", "%s: no such model file" % (tmp_path / "gone.ts"))
    assert lines["camera"] == ("FAIL", "camera %r: OpenCV cannot open it" % str(tmp_path / "none.avi"))
    assert lines["link"][0] == "FAIL" and "cannot open serial:/dev/ttyTHS9:921600" in lines["link"][1]
    assert res.stdout.strip().splitlines()[-1] == "result: FAIL (model, camera, link)"


def test_a_configured_backend_that_cannot_run_fails(models, vehicle, clip, tmp_path):
    res, lines = _check("--config", _conf(tmp_path, models, vehicle, clip), "--backend", "trt", "--backends", "ts",
                        "--inferences", 5, "--skip", "camera,link")
    assert res.returncode == 1 and lines["model ts"][0] == "ok"
    assert lines["model trt"][0] == "FAIL"


def test_a_bad_config_fails_first(tmp_path):
    p = tmp_path / "onboard.conf"
    p.write_text("[limits]\ngeofence_m = 1e9\n")
    res, lines = _check("--config", p)
    assert res.returncode == 1 and list(lines) == ["config"]
    assert "[limits] geofence_m = 1e9: out of range" in lines["config"][1]


def test_service_command_flies_from_the_config(models, tmp_path):
    """`fly --config FILE` (the unit's ExecStart) takes everything from the file and flies."""
    vehicle = Vehicle(speed=2.0, camera_port=free_udp_port(), log=tmp_path / "vehicle.jsonl")
    camera_port = int(vehicle.proc.args[vehicle.proc.args.index("--camera-target") + 1].rsplit(":", 1)[1])
    conf = tmp_path / "onboard.conf"
    conf.write_text("[vehicle]\nmavlink = udpin:127.0.0.1:%d\n[camera]\nsource = udp:127.0.0.1:%d\n"
                    "[model]\npath = %s\nbackend = ts\n[flight]\narm = yes\ntakeoff = yes\nduration_s = 2\n"
                    "log = %s\n[limits]\nmax_yaw_rate_rad_s = 0.4\n"
                    % (vehicle.client_ports[0], camera_port, models / "dqn_int8.ts", tmp_path / "run.jsonl"))
    try:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--config", str(conf)],
                             capture_output=True, text=True, cwd=str(ROOT), timeout=90)
    finally:
        vehicle.stop()
    assert res.returncode == 0, res.stderr
    assert "dqn.ts on ts" in res.stderr and "flight duration 2 s done" in res.stderr
    import json

    log = [json.loads(ln) for ln in (tmp_path / "run.jsonl").read_text().splitlines()]
    start = log[0]
    assert start["config"]["limits"]["max_yaw_rate_rad_s"] == 0.4 and start["duration_s"] == 2.0
    decisions = [r for r in log if r["type"] == "decision"]
    assert decisions and all(abs(d["yaw_rate_rad_s"]) <= 0.4 + 1e-9 for d in decisions)
