"""Missions (the goal task, SPEC §1): the policies with a goal, the mission summary and
``deepflight eval --goal``."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from deepflight.cli import main
from deepflight.common.goal import goal_action, heading_error_removed, toward_goal, toward_goal_action
from deepflight.policy.baselines import ExpertPolicy, StraightToGoalPolicy, make_policy, policy_label
from deepflight.policy.evaluate import evaluate, format_mission_table, run_episode, summarize
from deepflight.sim.config import EnvConfig, GoalConfig
from deepflight.sim.env import ForestEnv

STRAIGHT = 4


@pytest.mark.parametrize("bearing, action", [
    (0.0, STRAIGHT), (0.05, STRAIGHT), (-0.05, STRAIGHT),
    (0.3, 5), (-0.3, 3),  # 0.3 rad off: 0.2 and 0.4 rad/s remove as much; the gentler wins
    (0.45, 6), (1.0, 8), (-1.0, 0), (3.0, 8), (-3.0, 0),
])
def test_the_straight_to_goal_turn_is_proportional_and_saturates(bearing, action):
    assert toward_goal_action(bearing) == action


def test_the_rule_is_the_network_at_weight_zero_and_its_best_turn_toward_the_goal_at_a_large_weight():
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.normal(20.0, 2.0, 9)
        b = float(rng.uniform(-math.pi, math.pi))
        assert goal_action(q, b, 0.0) == int(np.argmax(q))
        toward = toward_goal(b)
        assert toward[toward_goal_action(b)]
        assert goal_action(q, b, 1e6) == int(np.argmax(np.where(toward, q, -np.inf)))
    assert list(np.flatnonzero(toward_goal(1.0))) == [5, 6, 7, 8]  # every left turn: all remove error
    assert list(np.flatnonzero(toward_goal(0.3))) == [5, 6]  # 0.6 rad/s would overshoot in 1 s
    assert list(np.flatnonzero(toward_goal(0.0))) == [STRAIGHT]
    assert list(np.flatnonzero(toward_goal(-2.0))) == [0, 1, 2, 3]
    q = np.zeros(9)
    q[2] = 5.0  # the network turns right hard; the goal is 1 rad to the left
    assert goal_action(q, 1.0, 4.0) == 2 and goal_action(q, 1.0, 6.0) == 5  # the bonus is w x 1 rad
    q[7] = 1.0
    assert goal_action(q, 1.0, 6.0) == 7  # among the turns toward the goal, the network's favourite
    assert goal_action(q, 0.5, 6.0) == 2  # a goal nearer ahead pulls less: 3 < 5
    assert heading_error_removed(1.0)[8] == pytest.approx(0.8, abs=1e-5)
    with pytest.raises(ValueError, match="goal weight -1.0 must be a finite number >= 0"):
        goal_action(q, 0.0, -1.0)
    with pytest.raises(ValueError, match="9 values"):
        goal_action(np.zeros(5), 0.0, 1.0)


def test_policies_that_fly_to_a_goal_need_an_env_with_one(env):
    obs, info = env.reset(seed=1000000)
    with pytest.raises(ValueError, match="straight-to-goal flies to a goal: the env has none"):
        StraightToGoalPolicy().act(obs, info)
    with pytest.raises(ValueError, match="straight-to-goal flies to a goal"):
        run_episode(env, StraightToGoalPolicy(), 1000000)


def test_the_planner_with_a_goal_reaches_it_through_a_wall_with_a_gap():
    wall = [(10.0, y, 0.5) for y in np.arange(-12.0, 12.5, 1.5) if abs(y - 3.0) > 2.0]
    env = ForestEnv(EnvConfig(goal=GoalConfig(distance_m=30.0)))
    try:
        policy = ExpertPolicy()
        obs, info = env.reset(options={"obstacles": wall, "start": (0.0, 0.0, 0.0), "goal": (20.0, 6.0)})
        policy.attach(env)
        while True:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            if terminated or truncated:
                break
        assert info["reached"] and info["distance_m"] < 1.15 * math.hypot(20.0, 6.0)
    finally:
        env.close()


def test_missions_of_the_planner_and_the_autopilot_are_summarized_as_the_table_says():
    config = EnvConfig(goal=GoalConfig(distance_m=25.0))
    rows = []
    for name in ("straight-to-goal", "expert"):
        results = evaluate(lambda n=name: make_policy(n), 3, 1000000, config, progress=False)
        s = summarize(name, results, 1000000, config)
        m = s["mission"]
        assert m["reached"] + m["collided"] + m["timed_out"] == 3 == m["episodes"]
        assert m["collided"] == s["crashes"] and m["time_limit_s"] == 50.0
        for r in results:
            assert r.mission["reached"] == (not r.crashed and not r.mission["timed_out"])
            assert r.mission["straight_m"] == pytest.approx(25.0)
            if r.mission["reached"]:
                assert r.mission["goal_distance_m"] <= 2.0
                assert r.mission["path_over_straight"] == pytest.approx(r.distance_m / 23.0)
        assert all("mission" in e for e in s["episodes_detail"])
        rows.append(s)
    assert rows[1]["mission"]["reached"] == 3 and 1.0 <= rows[1]["mission"]["path_over_straight"] < 1.3
    table = format_mission_table(rows)
    assert "goal 25 m" in table and "expert" in table and "100.0%" in table
    plain = summarize("straight", evaluate(lambda: make_policy("straight"), 1, 1000000, progress=False), 1000000)
    assert "mission" not in plain and "mission" not in plain["episodes_detail"][0]


def test_a_model_is_flown_to_the_goal_by_the_rule_over_its_q_values(shipped_model):
    env = ForestEnv(EnvConfig(goal=GoalConfig(distance_m=30.0)))
    try:
        greedy, leaning = make_policy(str(shipped_model)), make_policy(str(shipped_model), 1e6)
        blind = make_policy(str(shipped_model), 0.0)
        assert policy_label(str(shipped_model), 2.0) == "dqn.ts w=2"
        obs, info = env.reset(seed=1000001)
        for _ in range(20):
            q = greedy.q_values(obs)
            assert blind.act(obs, info) == greedy.act(obs) == int(np.argmax(q))
            toward = toward_goal(info["goal_bearing_rad"])
            assert leaning.act(obs, info) == int(np.argmax(np.where(toward, q, -np.inf)))
            obs, _, terminated, truncated, info = env.step(leaning.act(obs, info))
            if terminated or truncated:
                break
    finally:
        env.close()


def test_eval_goal_prints_and_writes_the_mission_table(tmp_path, capsys):
    out, fig = tmp_path / "m.json", tmp_path / "paths.png"
    rc = main(["eval", "--goal", "20", "--policy", "straight-to-goal", "expert", "--episodes", "2",
               "--json", str(out), "--trajectories", str(fig), "--trajectory-count", "2", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "missions: goal 20 m, arrival within 2 m, time limit 40 s, forest paper" in text
    for col in ("reached", "collided", "timed out", "mean time", "path/line"):
        assert col in text
    assert "straight-to-goal" in text and "expert" in text and "93 / 49 / 47 %" not in text
    data = json.loads(out.read_text())
    assert [d["policy"] for d in data] == ["straight-to-goal", "expert"]
    m = data[1]["mission"]
    for key in ("reached", "collided", "timed_out", "reached_rate", "collided_rate", "timed_out_rate",
                "mean_time_s", "path_over_straight", "goal_distance_m", "arrival_radius_m", "time_limit_s"):
        assert key in m
    assert m["goal_distance_m"] == 20.0 and m["episodes"] == 2
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, match", [
    (["--goal", "-5"], "--goal -5: the goal's distance must be > 0 m"),
    (["--goal", "0"], "--goal 0: the goal's distance must be > 0 m"),
    (["--goal", "150"], "goal.distance_m=150.0 is out of range: the forest reaches 135 m"),
    (["--goal", "--goal-radius", "-1"], "--goal-radius -1: must be > 0 m"),
    (["--goal", "10", "--goal-radius", "20"], "arrival_radius_m=20.0 is out of range: must be below distance_m"),
    (["--goal", "--goal-weight", "-2"], "goal weight -2.0 must be a finite number >= 0"),
    (["--goal-weight", "2"], "--goal-weight applies to missions: add --goal"),
    (["--goal-radius", "2"], "--goal-radius applies to missions: add --goal"),
    (["--policy", "straight-to-goal"], "--policy straight-to-goal flies to a goal: add --goal"),
])
def test_bad_mission_arguments_give_a_clear_error_and_exit_2(argv, match, tmp_path):
    out = tmp_path / "never.json"
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "eval", *argv, "--json", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    assert match in res.stderr
    assert not out.exists()


def test_the_missions_benchmark_runs_and_writes_its_table(tmp_path):
    import pathlib

    script = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "missions.py"
    out = tmp_path / "missions.json"
    res = subprocess.run([sys.executable, str(script), "--episodes", "1", "--goal", "10", "--forest", "paper",
                          "--policies", "straight-to-goal", "expert", "--no-progress", "--json", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "missions: goal 10 m" in res.stdout and "expert" in res.stdout
    data = json.loads(out.read_text())
    assert [s["policy"] for s in data["forests"]["paper"]] == ["straight-to-goal", "expert"]
    assert data["forests"]["paper"][1]["mission"]["episodes"] == 1
    bad = subprocess.run([sys.executable, str(script), "--goal", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "distance_m=-1.0 is out of range" in bad.stderr
