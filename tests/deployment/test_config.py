"""onboard.conf: the shipped defaults, good values, and every kind of bad value as one clear line."""
import subprocess
import sys

import pytest

from deploy_helpers import JETSON, ROOT
from deepflight.onboard.config import ConfigError, load, merge_into
from deepflight.onboard.safety import Limits

GOOD = """
[vehicle]
mavlink = udpin:127.0.0.1:14540
on_link_loss = exit
[camera]
source = /dev/video0
[model]
path = models/dqn.ts
backend = onnx
[flight]
arm = yes
takeoff = true
altitude_m = 3.5
duration_s = 20
log =
mission = yes
mission_weight = 4.5
[limits]
max_yaw_rate_rad_s = 0.6
max_forward_m_s = 0.8
max_flight_s = 120
geofence_m = 40
stale_frame_s = 0.25
link_timeout_s = 2
"""


def _write(tmp_path, text, name="onboard.conf"):
    p = tmp_path / name
    p.write_text(text)
    (tmp_path / "models").mkdir(exist_ok=True)
    (tmp_path / "models" / "dqn.ts").write_bytes(b"PK\x03\x04")
    return p


def test_shipped_defaults():
    cfg = load(str(JETSON / "onboard.conf"), check_model=False)
    assert cfg.mavlink == "serial:/dev/ttyTHS2:921600"
    assert cfg.camera.startswith("nvarguscamerasrc ") and cfg.camera.endswith("appsink drop=true max-buffers=1 sync=false")
    assert "nvvidconv" in cfg.camera and "format=BGR" in cfg.camera
    assert "# source = /dev/video0" in (JETSON / "onboard.conf").read_text()
    assert (cfg.model, cfg.backend) == ("/opt/deepflight/models/dqn_int8.ts", "int8")
    assert (cfg.arm, cfg.takeoff, cfg.altitude_m, cfg.duration_s) == (False, False, 2.0, None)
    assert cfg.log == "/var/log/deepflight/flight.jsonl" and cfg.on_link_loss == "wait"
    assert cfg.limits == Limits()
    assert (cfg.mission, cfg.mission_weight) == (False, 2.0)  # the goal rule's measured weight


def test_good_values_parse(tmp_path):
    cfg = load(str(_write(tmp_path, GOOD)))
    assert cfg.model == str(tmp_path / "models" / "dqn.ts")  # relative to the file's folder
    assert (cfg.mavlink, cfg.camera, cfg.backend, cfg.on_link_loss) == ("udpin:127.0.0.1:14540", "/dev/video0",
                                                                      "onnx", "exit")
    assert (cfg.arm, cfg.takeoff, cfg.altitude_m, cfg.duration_s, cfg.log) == (True, True, 3.5, 20.0, None)
    assert cfg.limits == Limits(0.6, 0.8, 120.0, 40.0, 0.25, 2.0)
    assert (cfg.mission, cfg.mission_weight) == (True, 4.5)


def test_empty_file_gives_flys_defaults(tmp_path):
    cfg = load(str(_write(tmp_path, "")), check_model=False)
    assert (cfg.mavlink, cfg.camera, cfg.backend) == ("udpin:127.0.0.1:14540", "udp:5600", "auto")  # loopback
    assert cfg.camera_size == (84, 84)
    assert cfg.limits == Limits()


@pytest.mark.parametrize("edit, match", [
    (("[limits]", "[limits]\nmax_yaw_rat_rad_s = 0.5"), r"\[limits\] unknown key 'max_yaw_rat_rad_s'"),
    (("[camera]", "[cameras]"), r"unknown section \[cameras\]"),
    (("geofence_m = 40", "geofence_m = 5000"), r"\[limits\] geofence_m = 5000: out of range \(0, 1000\] m"),
    (("stale_frame_s = 0.25", "stale_frame_s = 0"), r"stale_frame_s = 0: out of range \(0, 2\] s"),
    (("max_yaw_rate_rad_s = 0.6", "max_yaw_rate_rad_s = -1"), r"max_yaw_rate_rad_s = -1: out of range"),
    (("link_timeout_s = 2", "link_timeout_s = nan"), r"link_timeout_s = nan: out of range"),
    (("max_flight_s = 120", "max_flight_s = ten"), r"max_flight_s = ten: not a number"),
    (("arm = yes", "arm = maybe"), r"\[flight\] arm = maybe: expected yes or no"),
    (("mission = yes", "mission = sometimes"), r"\[flight\] mission = sometimes: expected yes or no"),
    (("mission_weight = 4.5", "mission_weight = -1"), r"mission_weight = -1: out of range \[0, 20\] Q units"),
    (("mission_weight = 4.5", "mission_weight = inf"), r"mission_weight = inf: out of range"),
    (("mission_weight = 4.5", "mission_weight = lots"), r"mission_weight = lots: not a number"),
    (("backend = onnx", "backend = tensorrt"), r"backend = tensorrt: expected one of auto, ts, int8, onnx, trt"),
    (("on_link_loss = exit", "on_link_loss = panic"), r"on_link_loss = panic: expected one of wait, exit"),
    (("mavlink = udpin:127.0.0.1:14540", "mavlink = /dev/ttyTHS2"), r"mavlink = /dev/ttyTHS2: expected serial"),
    (("mavlink = udpin:127.0.0.1:14540", "mavlink = serial:/dev/ttyTHS2"), r"expected serial:DEVICE:BAUD"),
    (("altitude_m = 3.5", "altitude_m = 0.1"), r"altitude_m = 0.1: out of range \[0.5, 20\] m"),
    (("path = models/dqn.ts", "path = models/nothing.ts"), r"\[model\] path = models/nothing.ts: no such model file"),
    (("[vehicle]", "mavlink = x\n[vehicle]"), r"not a valid INI file"),
    (("arm = yes", "arm = no"), r"\[flight\] takeoff = true: needs arm = yes"),
    (("source = /dev/video0", "source = udp:5600\nsize = 65535x65535"),
     r"\[camera\] size = 65535x65535: camera size 65535x65535: each side must be in \[1, 1920\] px"),
    (("source = /dev/video0", "source = udp:5600\nsize = big"), r"\[camera\] size = big: camera size 'big': expected"),
])
def test_bad_values_are_one_clear_line(tmp_path, edit, match):
    p = _write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ConfigError, match=match) as e:
        load(str(p))
    assert "\n" not in str(e.value) and str(e.value).startswith(str(p))


def test_camera_size_from_the_file(tmp_path):
    cfg = load(str(_write(tmp_path, GOOD.replace("source = /dev/video0", "source = udp:5600\nsize = 640x480"))))
    assert cfg.camera_size == (640, 480)


def test_unreadable_and_missing_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the configuration file") as e:
        load(str(tmp_path / "nothing.conf"))
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="cannot read the configuration file"):
        load(str(tmp_path))  # a folder


def test_command_line_overrides_only_what_it_sets(tmp_path):
    import argparse

    from deepflight.cli.onboard import fly as fly_cli

    p = argparse.ArgumentParser()
    fly_cli.configure(p)
    args = p.parse_args(["--duration", "7", "--camera", "udp:6000"])
    merge_into(args, load(str(_write(tmp_path, GOOD))), args._fly_defaults)
    assert (args.duration, args.camera) == (7.0, "udp:6000")  # given: kept
    assert (args.mavlink, args.backend, args.arm, args.geofence, args.max_yaw_rate) == (
        "udpin:127.0.0.1:14540", "onnx", True, 40.0, 0.6)  # not given: the file's
    assert (args.mission, args.mission_weight) == (True, 4.5)
    args = p.parse_args(["--mission-weight", "1"])
    merge_into(args, load(str(_write(tmp_path, GOOD))), args._fly_defaults)
    assert args.mission_weight == 1.0
    with pytest.raises(SystemExit):
        p.parse_args(["--mission-weight", "-3"])


@pytest.mark.parametrize("kind", ["bad limit", "missing model", "unreadable"])
def test_fly_with_a_bad_config_fails_fast_with_one_line(tmp_path, kind):
    """What the service's journal shows: one line, exit 2 (the unit does not restart on 2)."""
    if kind == "unreadable":
        path = tmp_path / "absent.conf"
    else:
        text = GOOD.replace("geofence_m = 40", "geofence_m = -3") if kind == "bad limit" else \
            GOOD.replace("models/dqn.ts", "models/gone.ts")
        path = _write(tmp_path, text)
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--config", str(path)],
                         capture_output=True, text=True, cwd=str(ROOT), timeout=60)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("deepflight fly: refusing to start: %s" % path), res.stderr
    assert {"bad limit": "geofence_m = -3: out of range", "missing model": "no such model file",
            "unreadable": "cannot read"}[kind] in lines[0]
