"""Re-flying a model's recorded evaluation (the shipped model's and the stage-3 candidate's)."""
from __future__ import annotations

import pytest

from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import run_episode
from deepflight.sim.config import FORESTS, EnvConfig
from deepflight.sim.env import ForestEnv


def assert_flies_its_record(model_path: str, row: dict, forest: str, episodes: int) -> None:
    """``episodes`` of an eval JSON row (200 episodes from seed 1 000 000 in ``forest``),
    re-flown in process, end exactly as recorded: the row's first episode that reached the time
    limit and its first crashes (a flight to the limit is long and says less)."""
    assert row["forest"] == forest and row["episodes"] == 200 and row["seed"] == 1_000_000
    chosen, limits = [], 0
    for rec in row["episodes_detail"]:
        if rec["crashed"] or not limits:
            chosen.append(rec)
            limits += not rec["crashed"]
        if len(chosen) == episodes:
            break
    env, policy = ForestEnv(EnvConfig(forest=FORESTS[forest])), make_policy(model_path)
    try:
        for rec in chosen:
            r = run_episode(env, policy, rec["seed"])
            assert (r.seed, r.crashed, r.obstacles_encountered, r.steps) == \
                (rec["seed"], rec["crashed"], rec["obstacles_encountered"], rec["steps"])
            assert r.distance_m == pytest.approx(rec["distance_m"], abs=1e-6)
    finally:
        env.close()
