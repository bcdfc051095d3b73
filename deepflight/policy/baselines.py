"""The paper's two baselines (paper IV-B): fly straight, or pick a uniformly random yaw rate;
beside them the privileged ``expert`` (an upper bound that reads the map). ``make_policy``
also builds a trained model's policy from its file."""
from __future__ import annotations

import os

import numpy as np

from deepflight.common.modelfile import SUFFIXES

STRAIGHT_ACTION = 4  # yaw rate 0


class StraightPolicy:
    """Always action 4: zero yaw rate."""

    name = "straight"

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> int:
        return STRAIGHT_ACTION


class RandomPolicy:
    """A uniformly random action each step, from a generator seeded per episode."""

    name = "random"

    def __init__(self, n_actions: int = 9):
        self.n_actions = n_actions
        self._rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> int:
        return int(self._rng.integers(self.n_actions))


class ExpertPolicy:
    """The privileged planner (:mod:`deepflight.sim.expert`): reads the forest map, not the
    camera. An upper bound on what the forest allows, not a policy a UAV could fly."""

    name = "expert"
    needs_env = True  # run_episode attaches the env before each episode

    def __init__(self, seen_frames: int = 0):
        from deepflight.sim.expert import PrivilegedPlanner

        self._planner = PrivilegedPlanner(seen_frames=seen_frames)
        self._env = None

    def attach(self, env) -> None:
        self._env = env

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray) -> int:
        if self._env is None:
            raise RuntimeError("the expert policy reads the forest: attach(env) before act()")
        return self._planner.act_in(self._env)


class ExpertFovPolicy(ExpertPolicy):
    """The planner knowing only the cylinders the camera saw in the observation's 4 frames."""

    name = "expert-fov"

    def __init__(self):
        super().__init__(seen_frames=4)


BASELINES = {"straight": StraightPolicy, "random": RandomPolicy, "expert": ExpertPolicy,
             "expert-fov": ExpertFovPolicy}


def is_model_path(name: str) -> bool:
    """Whether a ``--policy`` argument names a model file rather than a baseline."""
    return name not in BASELINES and (name.endswith(SUFFIXES) or "/" in name or os.path.exists(name))


def policy_label(name: str) -> str:
    """The name a policy goes by in tables and JSON: a baseline's name, a model's file name."""
    return os.path.basename(name) if is_model_path(name) else name


def make_policy(name: str):
    """A baseline by name, or a QPolicy for a model file (checkpoint, TorchScript or ONNX).

    Raises ValueError listing the known names, or ModelFileError (a ValueError) for a bad file.
    """
    if name in BASELINES:
        return BASELINES[name]()
    if is_model_path(name):
        from deepflight.policy.model_policy import QPolicy

        return QPolicy(name)
    raise ValueError(f"unknown policy {name!r}: known policies are {', '.join(BASELINES)}, "
                     f"or a model file (.pt checkpoint, .ts TorchScript, .onnx)")
