import pytest

from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv


@pytest.fixture
def env():
    e = ForestEnv(EnvConfig())
    yield e
    e.close()
