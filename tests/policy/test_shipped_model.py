"""The shipped model (models/): its evaluation record is what the files fly, in both forests,
its exports passed their checks, and each file carries this build's model record, added
without changing what the file computes."""
import json
from pathlib import Path

import numpy as np
import pytest

from deepflight.sim.config import FORESTS
from records import assert_flies_its_record

MODELS = Path(__file__).resolve().parents[2] / "models"
RECORDS = {"paper": "eval.json", "dense": "eval_dense.json"}
EPISODES = 6  # evaluation forests of each record re-flown in process (records.py says which)


def _row(forest, policy):
    rows = json.loads((MODELS / RECORDS[forest]).read_text())
    return next(r for r in rows if r["policy"] == policy)


@pytest.mark.slow
@pytest.mark.parametrize("forest", sorted(RECORDS))
def test_shipped_model_flies_its_recorded_evaluation_episode_by_episode(forest):
    assert_flies_its_record(str(MODELS / "dqn.ts"), _row(forest, "dqn.ts"), forest, EPISODES)


def test_shipped_model_record_in_the_papers_forest_and_in_dense():
    paper, dense = _row("paper", "dqn.ts"), _row("dense", "dqn.ts")
    # Table I's 96 % and Fig. 8's bar (about 0.6 at 50 m) are met (97.1 %, 0.84; README)
    assert paper["avoidance_rate"] >= 0.96 and paper["collision_free"]["50"] >= 0.6
    assert dense["avoidance_rate"] >= 0.836  # not below the model shipped before stage 2 (issue 10: 83.6 %)
    assert _row("paper", "dqn_int8.ts")["avoidance_rate"] >= 0.96
    straight = _row("paper", "straight")
    assert straight["avoidance_rate"] < 0.6  # the forest is the authors': straight about 51 %


def test_shipped_exports_passed_their_checks_in_both_forests():
    report = json.loads((MODELS / "export.json").read_text())
    int8 = report["dqn_int8.ts"]
    assert int8["min_agreement"] >= 0.99 and int8["argmax_agreement"] >= 0.99  # the export's default gate
    assert int8["qconfig"] == "qnnpack" and int8["argmax_agreement"] == int8["argmax_agreement_qnnpack"]
    assert int8["float_layers"] == ["conv3", "hidden", "out"]  # --int8-float-conv3 (README)
    assert int8["weight_rounding"] == "adaround, 1000 steps per layer"  # the export's default
    for forest in FORESTS:  # each half (1 000 frames, one standard error about 0.3 points) at least
        # the 98.5 % that the file shipped when issue 10 was filed agreed on in dense
        assert int8[f"argmax_agreement_qnnpack_{forest}"] >= 0.985
        assert 0 <= int8[f"argmax_agreement_fbgemm_{forest}"] <= 1  # reported, not required (README)
    assert report["heldout_forests"] == {"paper": 1000, "dense": 1000}
    assert report["dqn.onnx"]["max_abs_diff_vs_torchscript"] <= 1e-4


def test_shipped_files_carry_the_record_and_give_the_q_values_they_gave_before_it():
    """The records were added to files exported before records (common/modelfile.py
    write_record); shipped_q_values.json holds what those files gave, on frames made again here."""
    from deepflight.common.modelfile import model_record, read_record
    from deepflight.policy.model_policy import load_model

    golden = json.loads((Path(__file__).parent / "shipped_q_values.json").read_text())
    frames = np.random.default_rng(0).integers(0, 256, (16, 4, 84, 84), dtype=np.uint8)
    frames = np.concatenate([frames, np.zeros((1, 4, 84, 84), np.uint8), np.full((1, 4, 84, 84), 255, np.uint8)])
    assert golden["int8_engine"] == "qnnpack" and sorted(golden["q_values"]) == [
        "checkpoint.pt", "dqn.onnx", "dqn.ts", "dqn_int8.ts"]
    for name, q in golden["q_values"].items():
        assert read_record(str(MODELS / name)) == model_record(), name
        run = load_model(str(MODELS / name), engine="qnnpack")  # checks the record as eval and the runner do
        got = np.concatenate([run(f[None]) for f in frames])
        np.testing.assert_allclose(got, np.asarray(q, np.float32), rtol=1e-5, atol=1e-5, err_msg=name)
        assert (got.argmax(1) == np.asarray(q).argmax(1)).all(), name
