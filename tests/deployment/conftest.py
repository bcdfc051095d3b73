"""Fixtures for the deployment tests: real exported models, deploy.sh's --root install."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from deploy_helpers import deploy  # noqa: E402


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


@pytest.fixture(scope="module")
def installed(models, tmp_path_factory):
    """A whole install into a local tree: (root dir, deploy.sh's output)."""
    root = tmp_path_factory.mktemp("jetson-root") / "root"
    res = deploy("--root", root, "--models", models)
    return root, res.stdout

