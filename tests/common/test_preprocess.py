import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from deepflight.common.preprocess import to_policy_frame

ROOT = Path(__file__).resolve().parents[2]


def test_84_square_render_is_converted_without_resampling():
    rgb = np.random.default_rng(0).integers(0, 256, (84, 84, 3), dtype=np.uint8)
    out = to_policy_frame(rgb)
    assert out.shape == (84, 84) and out.dtype == np.uint8
    assert np.array_equal(out, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))


def test_640x480_frame_is_squashed_with_inter_area():
    rgb = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    assert np.array_equal(to_policy_frame(rgb), cv2.resize(gray, (84, 84), interpolation=cv2.INTER_AREA))
    assert np.array_equal(to_policy_frame(gray), to_policy_frame(rgb))
    rgba = np.dstack([rgb, np.full((480, 640), 255, np.uint8)])
    assert np.array_equal(to_policy_frame(rgba), to_policy_frame(rgb))


@pytest.mark.parametrize("bad, match", [
    (np.zeros((84, 84, 3), np.float32), "uint8"),
    (np.zeros((84, 84, 2), np.uint8), "shape"),
    (np.zeros((0, 84, 3), np.uint8), "empty"),
])
def test_bad_images_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        to_policy_frame(bad)


def test_common_imports_without_pybullet_gymnasium_or_torch():
    code = ("import sys; import deepflight.common.preprocess, deepflight.common.clock; "
            "bad = [m for m in ('pybullet', 'gymnasium', 'torch', 'matplotlib') if m in sys.modules]; "
            "sys.exit(str(bad) if bad else 0)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


RUNNER_ENTRY_MODULES = ("deepflight.cli", "deepflight.cli.onboard.fly", "deepflight.onboard.runner",
                        "deepflight.onboard.inference", "deepflight.onboard.camera",
                        "deepflight.link.client", "deepflight.common.clock")


def runner_import_chain():
    """The files of every deepflight module that importing the runner loads."""
    code = ("import importlib, sys\n"
            "for m in %r: importlib.import_module(m)\n"
            "print('\\n'.join(sorted(m.__file__ for n, m in sys.modules.items() "
            "if n.startswith('deepflight') and getattr(m, '__file__', None))))" % (RUNNER_ENTRY_MODULES,))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    return res.stdout.split()


def test_common_and_onboard_are_python_3_6_compatible():
    """JetPack 4.6's Python 3.6: every package that ships (deploy.sh's) and every module the runner imports."""
    vermin = shutil.which("vermin", path=str(Path(sys.executable).parent)) or shutil.which("vermin")
    assert vermin, "vermin (a test dependency) is not installed"
    chain = runner_import_chain()
    names = {Path(p).relative_to(ROOT).as_posix() for p in chain}
    for must in ("deepflight/link/client.py", "deepflight/link/frames.py",
                 "deepflight/link/camera_stream.py", "deepflight/link/modes.py",
                 "deepflight/common/preprocess.py", "deepflight/onboard/runner.py", "deepflight/cli/__init__.py"):
        assert must in names, names
    res = subprocess.run([vermin, "--target=3.6-", "--violations", "--no-tips",
                          "--eval-annotations"] + [str(ROOT / "deepflight" / p) for p in (
                              "common", "link", "onboard", "cli/onboard", "cli/__init__.py", "__init__.py")] + chain,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
