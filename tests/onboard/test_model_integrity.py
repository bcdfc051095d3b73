"""Model integrity (issue 30): export.json lists each exported file's sha256, and the runner
and onboard-check refuse a file that no longer has it — one flipped byte, a file not listed,
no manifest beside it — before anything arms."""
import os
import shutil
import subprocess
import sys

import pytest

from deepflight.common.modelfile import MANIFEST_FILE, verify_export
from deepflight.onboard.inference import ModelRefused, Policy

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHIPPED = ("dqn.ts", "dqn_int8.ts", "dqn.onnx")


@pytest.fixture
def shipped_copy(tmp_path):
    for name in SHIPPED + (MANIFEST_FILE,):
        shutil.copy(os.path.join(ROOT, "models", name), tmp_path / name)
    return tmp_path


def _flip_one_byte(path):
    with open(path, "r+b") as f:
        f.seek(os.path.getsize(path) // 2)
        b = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([b[0] ^ 0x01]))


def test_the_shipped_files_match_their_manifest():
    for name in SHIPPED:
        verify_export(os.path.join(ROOT, "models", name))


@pytest.mark.parametrize("name", SHIPPED)
def test_one_flipped_byte_is_refused_by_the_runner(shipped_copy, name):
    path = str(shipped_copy / name)
    Policy(path, warmup=1)  # the copy as exported flies
    _flip_one_byte(path)
    with pytest.raises(ModelRefused, match="sha256 .* differs from export.json"):
        Policy(path, warmup=1)


def test_onboard_check_and_fly_refuse_a_damaged_model_before_the_link(shipped_copy, tmp_path):
    path = str(shipped_copy / "dqn.ts")
    _flip_one_byte(path)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    fly = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--model", path, "--mavlink",
                          "udpin:127.0.0.1:9"], capture_output=True, text=True, timeout=120, env=env)
    assert fly.returncode == 2 and "differs from export.json" in fly.stderr, fly.stderr
    check = subprocess.run([sys.executable, "-m", "deepflight.cli", "onboard-check", "--model", path, "--backend",
                            "ts", "--backends", "ts", "--skip", "camera,link"], capture_output=True, text=True, timeout=120,
                           env=env)
    assert check.returncode != 0 and "differs from export.json" in check.stdout + check.stderr


def test_a_file_not_listed_or_without_a_manifest_is_refused(shipped_copy, tmp_path):
    shutil.copy(shipped_copy / "dqn.ts", shipped_copy / "renamed.ts")
    with pytest.raises(ModelRefused, match="not listed with a sha256"):
        Policy(str(shipped_copy / "renamed.ts"), warmup=1)
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(shipped_copy / "dqn.ts", alone / "dqn.ts")
    with pytest.raises(ModelRefused, match="no export.json beside it"):
        Policy(str(alone / "dqn.ts"), warmup=1)
