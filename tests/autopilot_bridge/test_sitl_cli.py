"""``deepflight sitl`` with bad arguments: one line, ``deepflight sitl: error: ...``, exit 2.

Each used to print a Python traceback (issue 11). The checks run before a socket opens, so
the vehicle never starts; the addresses given are loopback anyway.
"""
import subprocess
import sys

import pytest

from sitl_helpers import free_udp_port


def _sitl(*args, cwd=None):
    cmd = [sys.executable, "-m", "deepflight.cli", "sitl", "--listen", "127.0.0.1:%d" % free_udp_port(),
           "--target", "127.0.0.1:%d" % free_udp_port(), "--camera-rate", "0", "--speed", "0",
           "--duration", "0.05"] + [str(a) for a in args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=cwd)


def _one_error_line(res, *fragments):
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("deepflight sitl: error: "), res.stderr
    assert "Traceback" not in res.stderr
    for frag in fragments:
        assert frag in lines[0], lines[0]


@pytest.mark.parametrize("args, fragments", [
    (("--seed", "-5"), ("--seed -5", "must be >= 0")),
    (("--speed", "-1"), ("--speed -1", "must be 0 (unpaced) or in [0.01, 1000]")),
    (("--speed", "nan"), ("--speed nan",)),
    (("--camera-rate", "1000"), ("--camera-rate 1000",)),
    (("--sysid", "0"), ("--sysid 0", "[1, 255]")),
    (("--duration", "-2"), ("--duration -2",)),
    (("--lockstep",), ("--speed has no meaning with --lockstep",)),  # _sitl passes --speed 0
    (("--lockstep-timeout", "0"), ("--lockstep-timeout 0", "[0.1, 3600]")),
    (("--linger", "-1"), ("--linger -1", "0 to 60 wall seconds")),
    (("--linger", "inf"), ("--linger inf", "0 to 60 wall seconds")),
])
def test_bad_numbers(args, fragments):
    _one_error_line(_sitl(*args), *fragments)


def test_missing_obstacles_file(tmp_path):
    _one_error_line(_sitl("--obstacles", "missing.json", cwd=tmp_path), "--obstacles missing.json",
                    "cannot read it")


@pytest.mark.parametrize("text, fragment", [
    ('{"obstacles": [[1, 2, ', "not valid JSON"),
    ("[[1, 2]]", "must be a triple (x, y, radius)"),
    ('[[1, 2, -0.5]]', "radius must be > 0"),
    ('[[1, 2, "big"]]', "must be a triple"),
    ('{"obstacles": 5}', "obstacles must be a list"),
    ('{"obstacles": [], "start": [0, 0]}', "start must be [x, y, heading_deg]"),
    ('{"obstacle": []}', "unknown key(s) 'obstacle'"),
    ("\xff\xfe", "not valid JSON"),
])
def test_malformed_obstacles_file(tmp_path, text, fragment):
    p = tmp_path / "scene.json"
    p.write_bytes(text.encode("latin-1"))
    _one_error_line(_sitl("--obstacles", p), "--obstacles %s" % p, fragment)


def test_good_arguments_still_run(tmp_path):
    p = tmp_path / "scene.json"
    p.write_text('{"obstacles": [[5, 0, 0.5]], "start": [0, 0, 90]}')
    res = _sitl("--obstacles", p, "--seed", "3")
    assert res.returncode == 0, res.stderr
    res = _sitl("--forest", "dense", "--seed", "0")
    assert res.returncode == 0, res.stderr
