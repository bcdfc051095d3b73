"""Lockstep full-stack flights of a depth and a laser model (issue 29): ``sitl --sensor S
--lockstep --in-flight`` and ``fly --sensor S``, two processes over MAVLink and the sensor's
stream, decide as the env's episode of the seed does, step for step, and the vehicle flies
its poses; and a runner refuses a model of another sensor (exit 2, naming both)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from deepflight.harness.sitl_eval import fly_episode, scene_for_seed
from deepflight.policy.model_policy import QPolicy
from deepflight.sim.config import FORESTS, EnvConfig
from deepflight.sim.env import ForestEnv

SHORT_S = 5.0  # 50 env steps
SEED = 1000031


def _env_episode(model, sensor):
    env = ForestEnv(EnvConfig(forest=FORESTS["paper"], sensor=sensor, max_steps=int(round(SHORT_S * 10))))
    policy = QPolicy(model)
    obs, _ = env.reset(seed=SEED)
    actions, done = [], False
    while not done:
        actions.append(policy.act(obs))
        obs, _, term, trunc, _ = env.step(actions[-1])
        done = term or trunc
    trajectory = list(env.trajectory)
    forest, start = scene_for_seed(env, SEED)
    env.close()
    return actions, trajectory, forest, start


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["depth", "laser"])
def test_a_lockstep_flight_of_a_sensor_model_is_the_envs_episode(sensor_models, sensor, tmp_path):
    model = str(sensor_models[sensor][1] / "dqn.ts")
    actions, trajectory, forest, start = _env_episode(model, sensor)
    assert len(set(actions)) > 1  # the network's decisions follow what it reads
    run = fly_episode(model, forest, start, str(tmp_path), max_s=SHORT_S, lockstep=(SEED, "paper"), sensor=sensor)
    assert run.ended in ("collision", "time limit"), (tmp_path / "vehicle.err").read_text()
    decisions = [r["action"] for r in map(json.loads, open(run.runner_log)) if r["type"] == "decision"]
    assert decisions[:len(actions)] == actions
    states = [r for r in map(json.loads, open(run.vehicle_log)) if r["type"] == "state"]
    assert [(r["pose"]["x"], r["pose"]["y"], r["pose"]["yaw"]) for r in states][:len(trajectory)] == trajectory
    scene = json.loads(open(run.vehicle_log).readline())
    assert scene["sensor"] == sensor


def _fly(*args):
    return subprocess.run([sys.executable, "-m", "deepflight.cli", "fly"] + list(args), capture_output=True,
                          text=True, timeout=60)


def test_the_runner_refuses_a_model_of_another_sensor(sensor_models, tmp_path):
    depth = str(sensor_models["depth"][1] / "dqn.ts")
    laser = str(sensor_models["laser"][1] / "dqn.onnx")
    r = _fly("--model", depth)  # fed the camera (the default sensor)
    assert r.returncode == 2
    assert "refusing to start" in r.stderr and "the model reads the depth sensor, this runner feeds it rgb" in r.stderr
    r = _fly("--model", laser, "--sensor", "depth")
    assert r.returncode == 2 and "the model reads the laser sensor, this runner feeds it depth" in r.stderr
    conf = tmp_path / "onboard.conf"
    conf.write_text("[camera]\nsensor = rgb\n[model]\npath = %s\n" % laser)
    r = _fly("--config", str(conf))
    assert r.returncode == 2 and "the model reads the laser sensor, this runner feeds it rgb" in r.stderr
    conf.write_text("[camera]\nsensor = sonar\n[model]\npath = %s\n" % laser)
    r = _fly("--config", str(conf))
    assert r.returncode == 2 and "sensor" in r.stderr and "rgb, depth, laser" in r.stderr
