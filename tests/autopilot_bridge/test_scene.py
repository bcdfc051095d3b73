"""The SITL vehicle flies the env's world: the same seed gives the same forest (SPEC §1)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
from deepflight.sim.config import FORESTS, EnvConfig
from deepflight.sim.env import ForestEnv


@pytest.mark.parametrize("name", sorted(FORESTS))
def test_same_seed_same_forest_in_env_and_sitl(name):
    config = EnvConfig(forest=FORESTS[name])
    env = ForestEnv(config)
    try:
        for seed in (0, 1_000_003):
            env.reset(seed=seed)
            sitl = Sitl(SitlConfig(seed=seed, listen_host="127.0.0.1", listen_port=0, targets=(),
                                   camera_rate_hz=0, env=config))
            try:
                assert len(sitl.forest) == len(env.forest) > 1000
                assert np.array_equal(sitl.forest.x, env.forest.x) and np.array_equal(sitl.forest.y, env.forest.y)
            finally:
                sitl.close()
    finally:
        env.close()


def test_sitl_forest_option_is_in_the_run_log_and_an_unknown_name_is_a_clear_error(tmp_path):
    log = tmp_path / "run.jsonl"
    from deepflight.harness.sitl_eval import free_udp_port

    base = [sys.executable, "-m", "deepflight.cli", "sitl", "--listen", f"127.0.0.1:{free_udp_port()}", "--target", "127.0.0.1:9",
            "--camera-rate", "0", "--speed", "0", "--duration", "0.2", "--seed", "5"]
    res = subprocess.run(base + ["--forest", "dense", "--log", str(log)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    scene = json.loads(log.read_text().splitlines()[0])
    assert scene["type"] == "scene" and scene["forest"] == "dense" and scene["seed"] == 5
    env = ForestEnv(forest="dense")
    env.reset(seed=5)
    assert scene["cylinders"] == len(env.forest)
    env.close()
    bad = subprocess.run(base + ["--forest", "jungle"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "choose one of paper, dense" in bad.stderr
