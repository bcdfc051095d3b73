import json

import pytest

from deepflight.cli import main
from deepflight.policy.baselines import make_policy
from deepflight.policy.crashes import anatomy, command_stats, fly
from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv

AHEAD = {"obstacles": [(6.0, 0.0, 0.5)], "start": (0.0, 0.0, 0.0)}  # one cylinder on the flight line


def test_a_straight_flight_into_a_cylinder_is_avoidable_until_shortly_before_it():
    env = ForestEnv()
    try:
        actions, info = fly(env, make_policy("straight"), seed=0, options=AHEAD)
        assert info["crashed"] and set(actions) == {4}
        crash = anatomy(env, 0, actions, info["obstacles_encountered"], options=AHEAD, lookbacks=(3, 30))
    finally:
        env.close()
    assert crash.step == len(actions) and abs(crash.bearing_deg) < 5  # hit head on
    assert crash.last_seen_steps_ago == 0  # in view to the end
    # 3 m out a turn still clears it; 0.3 m short of the crash distance no turn does.
    assert crash.rescued == {"map": {3: False, 30: True}, "camera": {3: False, 30: True}}


def test_a_cylinder_passed_too_close_is_hit_abeam_after_it_left_the_view():
    # Flying straight past a cylinder on the left, 1.2 m from its axis: within the crash distance.
    scene = {"obstacles": [(5.0, 1.2, 0.5)], "start": (0.0, 0.0, 0.0)}
    env = ForestEnv()
    try:
        actions, info = fly(env, make_policy("straight"), seed=0, options=scene)
        assert info["crashed"]
        crash = anatomy(env, 0, actions, info["obstacles_encountered"], options=scene, lookbacks=(3, 30))
    finally:
        env.close()
    assert 60 < crash.bearing_deg < 85  # ahead on the left (+: left, FLU)
    assert crash.last_seen_steps_ago > 3  # gone from the 4-frame observation before the crash
    assert crash.rescued["camera"] == {3: False, 30: True}


def test_crashes_command_summarizes_every_crash(tmp_path, capsys):
    out = tmp_path / "crashes.json"
    assert main(["crashes", "--policy", "straight", "--episodes", "2", "--lookback", "30", "3",
                 "--json", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr()
    assert "2 crashes in 2 episodes" in printed.out and "planner (camera)" in printed.out
    assert "episode" not in printed.err  # --no-progress
    summary = json.loads(out.read_text())
    assert summary["forest"] == "paper" and summary["crashes"] == len(summary["detail"]) == 2
    assert set(summary["rescued_share"]["map"]) == {"3", "30"}
    assert [c["seed"] for c in summary["detail"]] == [1_000_000, 1_000_001]
    assert summary["commands"] == {"mean_yaw_rate_change_rad_s": 0.0, "straight_share": 1.0, "reversals_per_s": 0.0}


def test_command_stats_measure_how_the_yaw_rate_command_moves():
    # Commands 0, +0.8, -0.8, 0, +0.8 rad/s (the episode starts straight): changes 0.8, 1.6, 0.8, 0.8.
    stats = command_stats([[8, 0, 4, 8], [4]], EnvConfig())
    assert stats["mean_yaw_rate_change_rad_s"] == pytest.approx(4.0 / 5)  # the second episode's 0 too
    assert stats["straight_share"] == pytest.approx(2 / 5)
    assert stats["reversals_per_s"] == pytest.approx(2 * 10 / 5)  # left-right-left, straight not counted


@pytest.mark.parametrize("argv, match", [
    (["--policy", "straight", "--lookback", "0"], "--lookback 0"),
    (["--policy", "no-such-policy"], "unknown policy"),
    (["--policy", "straight", "--episodes", "0"], "--episodes 0"),
])
def test_crashes_command_refuses_bad_arguments(argv, match, capsys):
    assert main(["crashes", *argv]) == 2
    assert match in capsys.readouterr().err
