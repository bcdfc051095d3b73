"""Re-flying a model's recorded evaluation (the shipped model's and the stage-3 candidate's)."""
from __future__ import annotations

import pytest

from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.sim.config import FORESTS, EnvConfig


def assert_flies_its_record(model_path: str, row: dict, forest: str, episodes: int) -> None:
    """The first ``episodes`` of an eval JSON row (200 episodes from seed 1 000 000 in
    ``forest``), re-flown in process, end exactly as recorded."""
    assert row["forest"] == forest and row["episodes"] == 200 and row["seed"] == 1_000_000
    results = evaluate(lambda: make_policy(model_path), episodes, row["seed"],
                       EnvConfig(forest=FORESTS[forest]), progress=False)
    for r, rec in zip(results, row["episodes_detail"]):
        assert (r.seed, r.crashed, r.obstacles_encountered, r.steps) == \
            (rec["seed"], rec["crashed"], rec["obstacles_encountered"], rec["steps"])
        assert r.distance_m == pytest.approx(rec["distance_m"], abs=1e-6)
