"""The model record (common/modelfile.py): what a model file says it expects, built from the
action table and the observation's homes, and the check that refuses any other, naming the
file, what differs and what to do. Pure: no model file is read here (tests/policy and
tests/onboard read them)."""
import json

import pytest

from deepflight.common import modelfile
from deepflight.common.actions import FORWARD_SPEED_M_S, N_ACTIONS, yaw_rate_of
from deepflight.common.modelfile import ModelFileError, check_record, model_record
from deepflight.common.observation import FRAME_SIZE, STACK


def test_the_record_of_this_build_is_the_homes_action_table_and_observation():
    record = model_record()
    assert record == {"format_version": 1,
                      "observation": {"stack": STACK, "height": FRAME_SIZE, "width": FRAME_SIZE, "dtype": "uint8"},
                      "actions": {"n": N_ACTIONS, "yaw_rates_rad_s": [yaw_rate_of(a) for a in range(N_ACTIONS)],
                                  "forward_m_s": FORWARD_SPEED_M_S}}
    assert json.loads(modelfile.record_json(record)) == record  # the float32 rates survive JSON exactly
    check_record("m.ts", record)  # nothing differs


def _refused(record, by="this runner"):
    with pytest.raises(ModelFileError) as e:
        check_record("models/x.ts", record, by)
    text = str(e.value)
    assert text.startswith("models/x.ts: ") and "\n" not in text, text
    return text


def test_another_action_table_is_refused_naming_both_tables_and_what_to_do():
    seven = model_record([yaw_rate_of(a, n_actions=7) for a in range(7)])
    text = _refused(seven)
    assert ("the model flies 7 actions [-0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6] rad/s, this runner flies 9 "
            "[-0.8, -0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6, 0.8] rad/s") in text
    assert "fly a model trained and exported for this action table" in text
    # nine actions as well, but other rates: the I/O check cannot tell, the record does
    wide = model_record([yaw_rate_of(a, step_rad_s=0.3) for a in range(9)])
    assert "the model flies 9 actions [-1.2, -0.9" in _refused(wide, "this evaluator")
    assert "this evaluator flies 9 [-0.8" in _refused(wide, "this evaluator")
    flipped = model_record([-yaw_rate_of(a) for a in range(9)])  # the other sign convention (not REP-103)
    assert "the model flies 9 actions [0.8, 0.6" in _refused(flipped)


def test_another_speed_or_observation_is_refused():
    assert "the model was trained at 2 m/s forward, this runner flies 1 m/s" in _refused(model_record(forward_m_s=2.0))
    text = _refused(model_record(stack=3))
    assert "the model takes uint8 (3, 84, 84) observations (3 frames of 84x84), this runner gives uint8 (4, 84, 84)" \
        in text
    assert "uint8 (4, 64, 64) observations" in _refused(model_record(height=64, width=64))
    two = _refused(model_record(forward_m_s=2.0, stack=3))
    assert "2 m/s forward" in two and "(3, 84, 84)" in two  # every difference is named


def test_rates_within_float32_rounding_are_the_same_action():
    check_record("m.ts", model_record([0.2 * (a - 4) for a in range(9)]))  # float64 0.2, not float32's


def test_a_file_without_a_record_or_with_a_damaged_or_newer_one_is_refused():
    assert "carries no record of the action set and observation it was built for" in _refused(None)
    assert "export it again with `deepflight export CHECKPOINT`" in _refused(None)
    newer = dict(model_record(), format_version=2)
    assert "format version 2, newer than this deepflight reads (1)" in _refused(newer)
    for damaged in ({}, [], {"format_version": 1, "actions": {}}, dict(model_record(), observation=None)):
        assert "its deepflight record is damaged" in _refused(damaged), damaged
    lying = model_record()
    lying["actions"] = dict(lying["actions"], n=7)
    assert "damaged (ValueError: n is 7 but 9 yaw rates are listed)" in _refused(lying)


def test_a_checkpoint_without_a_record_is_read_by_its_shape():
    assert modelfile.checkpoint_record({"n_actions": 9, "in_channels": 4}) == model_record()
    five = modelfile.checkpoint_record({"n_actions": 5, "in_channels": 3})
    assert five["actions"]["n"] == 5 and five["actions"]["yaw_rates_rad_s"][0] == yaw_rate_of(0, n_actions=5)
    assert five["observation"]["stack"] == 3
    own = model_record(forward_m_s=2.0)
    assert modelfile.checkpoint_record({"n_actions": 9, "in_channels": 4, "record": own}) == own
