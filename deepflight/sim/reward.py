"""The paper's reward on the smallest laser range (paper III-A, SPEC §1). Pure functions."""
from __future__ import annotations

import math

from deepflight.sim.config import RewardConfig


def is_crash(d_obs_m: float, cfg: RewardConfig = RewardConfig()) -> bool:
    return d_obs_m < cfg.crash_distance_m


def reward(d_obs_m: float, cfg: RewardConfig = RewardConfig()) -> float:
    """``+0.25`` beyond 2.0 m; linear from 0 at 2.0 m to -5 at 0.75 m; ``-10`` (crash) below."""
    if math.isnan(d_obs_m):
        raise ValueError("d_obs_m is NaN")
    if d_obs_m > cfg.safe_distance_m:
        return cfg.safe_reward
    if d_obs_m >= cfg.crash_distance_m:
        frac = (cfg.safe_distance_m - d_obs_m) / (cfg.safe_distance_m - cfg.crash_distance_m)
        return cfg.edge_penalty * frac
    return cfg.crash_reward
