"""The stage-3 candidate (models/stage3/, not shipped): its evaluation record is what the
checkpoint flies, and the record says why it is not the shipped model."""
import json
from pathlib import Path

import pytest

from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.sim.config import FORESTS, EnvConfig

STAGE3 = Path(__file__).resolve().parents[2] / "models" / "stage3"
RECORDS = {"paper": "eval.json", "dense": "eval_dense.json"}
EPISODES = 4


@pytest.mark.slow
@pytest.mark.parametrize("forest", sorted(RECORDS))
def test_candidate_flies_its_recorded_evaluation_episode_by_episode(forest):
    row = json.loads((STAGE3 / RECORDS[forest]).read_text())
    assert row["forest"] == forest and row["episodes"] == 200 and row["seed"] == 1_000_000
    results = evaluate(lambda: make_policy(str(STAGE3 / "candidate.pt")), EPISODES, row["seed"],
                       EnvConfig(forest=FORESTS[forest]), progress=False)
    for r, rec in zip(results, row["episodes_detail"]):
        assert (r.seed, r.crashed, r.obstacles_encountered, r.steps) == \
            (rec["seed"], rec["crashed"], rec["obstacles_encountered"], rec["steps"])
        assert r.distance_m == pytest.approx(rec["distance_m"], abs=1e-6)


def test_candidate_record_matches_its_evaluations_and_counts_every_stage():
    sel = json.loads((STAGE3 / "selection.json").read_text())
    for forest, name in RECORDS.items():
        row = json.loads((STAGE3 / name).read_text())
        assert sel["test"][forest]["avoidance_rate"] == row["avoidance_rate"]
        assert sel["test"][forest]["crashes"] == row["crashes"]
    steps = sel["environment_steps"]
    assert steps["total"] == steps["stage 1"] + steps["stage 2"] + steps["stage 3"] <= 1_400_000
    # chosen on validation, not on the evaluation forests: the candidate is the best validated in paper
    paper = sel["validation"]["paper"]
    chosen = paper["mean of steps 125000, 150000 (candidate.pt)"]["avoidance_rate"]
    assert chosen == max(v["avoidance_rate"] for v in paper.values())
