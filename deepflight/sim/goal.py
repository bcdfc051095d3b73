"""The goal point of an episode of the goal task (SPEC §1), drawn from the episode's seed.

The draw uses a stream of its own, ``np.random.default_rng([seed, GOAL_STREAM])``, never the
forest's ``default_rng(seed)``: the forest, start and looks of a seed are the same with and
without a goal, and a SITL vehicle given the seed can draw the same goal.
"""
from __future__ import annotations

import math

import numpy as np

from deepflight.sim.config import GoalConfig

GOAL_STREAM = 0x100C7  # second word of the goal's seed sequence (looks: 0x100C5, camera effects: 0x100C6)


def draw_goal(cfg: GoalConfig, seed: int, start) -> tuple:
    """The goal (x, y) (ENU, metres) of the episode of ``seed`` started at ``start`` = (x, y,
    yaw): ``cfg.distance_m`` away at a bearing from the start heading uniform in
    ±``cfg.bearing_spread_rad``."""
    x, y, yaw = start
    rng = np.random.default_rng([int(seed), GOAL_STREAM])
    bearing = yaw + float(rng.uniform(-cfg.bearing_spread_rad, cfg.bearing_spread_rad))
    return x + cfg.distance_m * math.cos(bearing), y + cfg.distance_m * math.sin(bearing)


def parse_goal(goal) -> tuple:
    """``options["goal"]`` as an (x, y) pair of finite floats, or ValueError naming it."""
    try:
        gx, gy = (float(v) for v in goal)
    except (TypeError, ValueError):
        raise ValueError(f"options['goal']={goal!r} must be a pair (x, y)") from None
    if not (math.isfinite(gx) and math.isfinite(gy)):
        raise ValueError(f"options['goal']={goal!r} has a non-finite value")
    return gx, gy
