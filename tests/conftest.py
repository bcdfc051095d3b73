"""Fixtures every test folder shares."""
import pytest

from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv


@pytest.fixture
def env():
    e = ForestEnv(EnvConfig())
    yield e
    e.close()


@pytest.fixture(scope="session")
def models(tmp_path_factory):
    """A folder with dqn.ts, dqn_int8.ts and dqn.onnx exported from a real (seeded, untrained) network."""
    import torch

    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.export import export
    from deepflight.policy.network import QNetwork

    root = tmp_path_factory.mktemp("models")
    torch.manual_seed(5)
    net = QNetwork()
    ckpt = str(root / "net.pt")
    save_checkpoint(ckpt, {"model": net.state_dict(), "n_actions": 9, "in_channels": 4})
    out = root / "models"
    export(ckpt, str(out), calibration_frames=16, heldout_frames=16, min_int8_agreement=0.0, adaround_iterations=20,
           log=lambda *_: None)
    return out


def sensor_network(sensor, seed=7):
    """A seeded, untrained network of ``sensor``'s whose argmax follows its input: the output
    layer's bias zeroed and its weights scaled up, so the features, not the biases, pick the
    action (an untrained network's Q-values otherwise tie on one action everywhere)."""
    import torch

    from deepflight.policy.network import make_qnetwork

    torch.manual_seed(seed)
    net = make_qnetwork(sensor)
    with torch.no_grad():
        net.head[2].bias.zero_()
        net.head[2].weight.mul_(30.0)
    return net.eval()


@pytest.fixture(scope="session")
def sensor_models(tmp_path_factory):
    """``{sensor: (checkpoint, folder)}`` for depth and laser: a checkpoint of
    :func:`sensor_network` as the trainer writes it (sensor, record) and its exported files."""
    from deepflight.common.modelfile import model_record
    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.export import export

    out = {}
    for sensor in ("depth", "laser"):
        root = tmp_path_factory.mktemp("models_" + sensor)
        ckpt = str(root / "net.pt")
        save_checkpoint(ckpt, {"model": sensor_network(sensor).state_dict(), "n_actions": 9, "in_channels": 4,
                               "sensor": sensor, "record": model_record(sensor=sensor)})
        export(ckpt, str(root / "models"), calibration_frames=16, heldout_frames=12, min_int8_agreement=0.0,
               adaround_iterations=20, log=lambda *_: None)
        out[sensor] = (ckpt, root / "models")
    return out


@pytest.fixture(scope="session")
def shipped_model():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "models" / "dqn.ts"
    assert path.is_file(), "no shipped model at models/dqn.ts: main ships one (deepflight export writes it)"
    return path


@pytest.fixture(scope="module")
def ray_local():
    """A real local Ray for one test module (about 6 s to start): 2 CPUs, no dashboard, a
    small object store; the commands given ``--ray`` in this process use it as it is."""
    import ray

    from deepflight.scale.cluster import LOCAL, connect

    connect(LOCAL, num_cpus=2, object_store_memory=120 * 1024 ** 2)
    yield ray
    ray.shutdown()


def pytest_report_header(config):
    """Free disk space where the tests write, so that a run which fills the disk says so at its top."""
    import os
    import shutil
    import tempfile

    base = config.option.basetemp or tempfile.gettempdir()
    while not os.path.isdir(base):
        base = os.path.dirname(base)
    return f"free disk space under {base}: {shutil.disk_usage(base).free / 2 ** 30:.1f} GiB"
