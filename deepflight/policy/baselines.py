"""The paper's two baselines (paper IV-B): fly straight, or pick a uniformly random yaw rate."""
from __future__ import annotations

import numpy as np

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


BASELINES = {"straight": StraightPolicy, "random": RandomPolicy}


def make_policy(name: str):
    """A policy by name; raises ValueError listing the known names."""
    try:
        return BASELINES[name]()
    except KeyError:
        raise ValueError(f"unknown policy {name!r}: known policies are {', '.join(BASELINES)}") from None
