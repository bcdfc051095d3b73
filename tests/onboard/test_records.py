"""The runner's command and log records: frozen, named, and read back by the ground tools."""
import json

import pytest

from deepflight.ground.flightlog import LogError, _decisions
from deepflight.onboard.records import Command, DecisionRecord, SafetyRecord


def test_a_command_is_frozen_and_named():
    c = Command(1.0, -0.25, 3.4)
    assert (c.forward_m_s, c.yaw_rate_rad_s, c.frame_t_s) == (1.0, -0.25, 3.4)
    with pytest.raises(AttributeError):
        c.yaw_rate_rad_s = 0.0


def test_a_decision_round_trips_through_its_json_line():
    d = DecisionRecord(12.5, 12.4, 2, 0.5236, seq=7, forward_m_s=1.0, latency_ms=14.2, infer_ms=1.9, frame_index=3)
    line = json.loads(json.dumps(d.as_json()))
    assert line["type"] == "decision" and line["frame_index"] == 3
    assert DecisionRecord.from_json(line) == d
    unkept = DecisionRecord(12.5, 12.4, 2, 0.5236, seq=7, forward_m_s=1.0, latency_ms=14.2, infer_ms=1.9)
    assert "frame_index" not in unkept.as_json()  # frames not recorded: the key is absent, as before
    assert DecisionRecord.from_json(unkept.as_json()).frame_index is None


def test_a_line_of_another_version_names_what_it_lacks():
    line = DecisionRecord(1.0, 0.9, 4, 0.0, seq=1, forward_m_s=1.0, latency_ms=10.0, infer_ms=1.0).as_json()
    del line["yaw_rate_rad_s"]
    with pytest.raises(ValueError, match="a decision record lacks yaw_rate_rad_s"):
        DecisionRecord.from_json(line)
    with pytest.raises(ValueError, match="not a decision record"):
        DecisionRecord.from_json(SafetyRecord(1.0, "hover", "no frame for 0.5 s").as_json())
    with pytest.raises(LogError, match="run.jsonl: a decision record lacks yaw_rate_rad_s"):
        _decisions("run.jsonl", [line])


def test_the_flight_log_reads_the_runners_decisions():
    lines = [DecisionRecord(1.0 + i / 10, 0.9 + i / 10, i, 0.1 * i, seq=i, latency_ms=10.0).as_json() for i in range(3)]
    got = _decisions("run.jsonl", lines + [SafetyRecord(1.3, "fly", None).as_json()])
    assert [d.action for d in got] == [0, 1, 2] and [d.latency_ms for d in got] == [10.0] * 3
