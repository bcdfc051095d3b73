"""Fixtures for the runner tests: real exported model files and real processes on free ports.

The SITL vehicle helpers live in tests/autopilot_bridge/sitl_helpers.py; the runner's in
runner_helpers.py beside this file.
"""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "autopilot_bridge"))

from runner_helpers import ROOT, Flight  # noqa: E402


@pytest.fixture(scope="session")
def models(tmp_path_factory):
    """A folder with dqn.ts, dqn_int8.ts and dqn.onnx exported from a real (seeded, untrained) network."""
    import torch

    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.export import export
    from deepflight.policy.network import QNetwork

    root = tmp_path_factory.mktemp("runner-models")
    torch.manual_seed(5)
    net = QNetwork()
    ckpt = str(root / "net.pt")
    save_checkpoint(ckpt, {"model": net.state_dict(), "n_actions": 9, "in_channels": 4})
    out = root / "models"
    export(ckpt, str(out), calibration_frames=16, heldout_frames=16, min_int8_agreement=0.0, log=lambda *_: None)
    return out


@pytest.fixture(scope="session")
def shipped_model():
    path = ROOT / "models" / "dqn.ts"
    if not path.is_file():
        pytest.skip("no shipped model at models/dqn.ts yet (the trained DQN lands there on main)")
    return path


@pytest.fixture
def flight():
    """Make a vehicle + runner pair (``flight(...)``); both are stopped at the end."""
    made = []

    def make(*args, **kw):
        f = Flight(*args, **kw)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()
