"""The stage-3 candidate (experiments/stage3/, not shipped): its evaluation record is what the
checkpoint flies, and the record says why it is not the shipped model."""
import json
from pathlib import Path

import pytest

from records import assert_flies_its_record

STAGE3 = Path(__file__).resolve().parents[2] / "experiments" / "stage3"
RECORDS = {"paper": "eval.json", "dense": "eval_dense.json"}
EPISODES = 4


@pytest.mark.slow
@pytest.mark.parametrize("forest", sorted(RECORDS))
def test_candidate_flies_its_recorded_evaluation_episode_by_episode(forest):
    row = json.loads((STAGE3 / RECORDS[forest]).read_text())
    assert_flies_its_record(str(STAGE3 / "candidate.pt"), row, forest, EPISODES)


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
