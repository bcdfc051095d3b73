"""Fixtures for the deployment tests: real exported models, deploy.sh's --root install, shellcheck."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
JETSON = ROOT / "deployment" / "jetson"
sys.path.insert(0, str(ROOT / "tests" / "autopilot_bridge"))


@pytest.fixture(scope="session")
def models(tmp_path_factory):
    """dqn.ts, dqn_int8.ts and dqn.onnx exported from a real (seeded, untrained) network."""
    import torch

    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.export import export
    from deepflight.policy.network import QNetwork

    root = tmp_path_factory.mktemp("deploy-models")
    torch.manual_seed(6)
    net = QNetwork()
    ckpt = str(root / "net.pt")
    save_checkpoint(ckpt, {"model": net.state_dict(), "n_actions": 9, "in_channels": 4})
    out = root / "models"
    export(ckpt, str(out), calibration_frames=16, heldout_frames=16, min_int8_agreement=0.0, log=lambda *_: None)
    return out


def deploy(*args, check=True):
    res = subprocess.run(["bash", str(JETSON / "deploy.sh")] + [str(a) for a in args], capture_output=True,
                         text=True, cwd=str(ROOT))
    if check:
        assert res.returncode == 0, res.stdout + res.stderr
    return res


@pytest.fixture(scope="module")
def installed(models, tmp_path_factory):
    """A whole install into a local tree: (root dir, deploy.sh's output)."""
    root = tmp_path_factory.mktemp("jetson-root") / "root"
    res = deploy("--root", root, "--models", models)
    return root, res.stdout


def ensure_tool(name, package):
    """The tool's path; installs the Debian package if it is missing and we can; else skips."""
    path = shutil.which(name)
    if path:
        return path
    if shutil.which("apt-get") and hasattr(__import__("os"), "geteuid") and __import__("os").geteuid() == 0:
        subprocess.run(["apt-get", "install", "-y", "-q", package], capture_output=True, timeout=300)
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("%s is not installed and could not be installed (apt-get install %s)" % (name, package))
