"""The paper's two baselines (paper IV-B): fly straight, or pick a uniformly random yaw rate;
beside them the privileged ``expert`` (an upper bound that reads the map), and for the goal
task (SPEC §1) ``straight-to-goal``, what an autopilot's mission does: turn toward the goal,
blind to the trees. ``make_policy`` also builds a trained model's policy from its file.

A policy that flies to a goal says so with ``reads_goal = True``; :func:`run_episode
<deepflight.policy.evaluate.run_episode>` then calls ``act(obs, info)`` with the env's
``info`` (``goal_distance_m``, ``goal_bearing_rad``). The expert needs no flag: it reads the
goal from the env it is attached to, as it reads the map."""
from __future__ import annotations

import os

import numpy as np

from deepflight.common.goal import toward_goal_action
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


class StraightToGoalPolicy:
    """The autopilot's mission leg: the turn toward the goal (:func:`deepflight.common.goal.toward_goal_action`),
    blind to obstacles. Needs an env with a goal."""

    name = "straight-to-goal"
    reads_goal = True

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> int:
        return toward_goal_action(goal_bearing(info, self.name))


def goal_bearing(info: dict, who: str) -> float:
    """``info["goal_bearing_rad"]``, or ValueError saying that ``who`` needs an env with a goal."""
    if info is None or "goal_bearing_rad" not in info:
        raise ValueError(f"{who} flies to a goal: the env has none (EnvConfig(goal=GoalConfig()), eval --goal)")
    return info["goal_bearing_rad"]


BASELINES = {"straight": StraightPolicy, "random": RandomPolicy, "expert": ExpertPolicy,
             "expert-fov": ExpertFovPolicy, "straight-to-goal": StraightToGoalPolicy}
GOAL_ONLY = ("straight-to-goal",)  # baselines that need the goal task


def is_model_path(name: str) -> bool:
    """Whether a ``--policy`` argument names a model file rather than a baseline."""
    return name not in BASELINES and (name.endswith(SUFFIXES) or "/" in name or os.path.exists(name))


def policy_label(name: str, goal_weight: float | None = None) -> str:
    """The name a policy goes by in tables and JSON: a baseline's name, a model's file name
    (with ``goal_weight``, the goal rule's weight after it: ``dqn.ts w=4``)."""
    if not is_model_path(name):
        return name
    base = os.path.basename(name)
    return base if goal_weight is None else f"{base} w={goal_weight:g}"


def make_policy(name: str, goal_weight: float | None = None):
    """A baseline by name, or a QPolicy for a model file (checkpoint, TorchScript or ONNX);
    with ``goal_weight``, a model file's :class:`~deepflight.policy.model_policy.GoalQPolicy`
    (baselines ignore it: the expert reads the goal from its env).

    Raises ValueError listing the known names, or ModelFileError (a ValueError) for a bad file.
    """
    if name in BASELINES:
        return BASELINES[name]()
    if is_model_path(name):
        from deepflight.policy.model_policy import GoalQPolicy, QPolicy

        return QPolicy(name) if goal_weight is None else GoalQPolicy(name, goal_weight)
    raise ValueError(f"unknown policy {name!r}: known policies are {', '.join(BASELINES)}, "
                     f"or a model file (.pt checkpoint, .ts TorchScript, .onnx)")
