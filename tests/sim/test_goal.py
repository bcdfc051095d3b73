"""The goal task (SPEC §1): the goal's draw, its info, arrival and the time limit, and that
with the option off the env is the paper's."""
import math
from dataclasses import replace

import numpy as np
import pytest

from deepflight.common.goal import goal_relative, toward_goal_action
from deepflight.sim.config import FORESTS, EnvConfig, GoalConfig
from deepflight.sim.env import ForestEnv
from deepflight.sim.forest import start_yaw_and_forest
from deepflight.sim.goal import draw_goal

STRAIGHT = 4
PAPER_INFO_KEYS = {"crashed", "d_obs_m", "displacement_m", "distance_m", "looks", "obstacles_encountered", "pose",
                   "step", "t_s"}


@pytest.fixture(scope="module")
def goal_env():
    e = ForestEnv(goal=100.0)
    yield e
    e.close()


def _empty_forest(goal_m):
    """The dense forest with no cylinder at all, and a goal ``goal_m`` away."""
    return EnvConfig(forest=replace(FORESTS["dense"], density_per_m2=0.0), goal=GoalConfig(distance_m=goal_m))


def test_the_goal_is_drawn_from_the_seed_and_leaves_forest_start_and_frames_unchanged(goal_env):
    plain = ForestEnv()
    try:
        obs0, info0 = plain.reset(seed=1000007)
        forest0 = plain.forest
        obs1, info1 = goal_env.reset(seed=1000007)
        assert np.array_equal(obs0, obs1) and info0["pose"] == info1["pose"]
        for a in ("x", "y", "radius"):
            assert np.array_equal(getattr(forest0, a), getattr(goal_env.forest, a))
        goal = goal_env.goal
        assert math.hypot(*goal) == pytest.approx(100.0)
        yaw, _ = start_yaw_and_forest(FORESTS["paper"], np.random.default_rng(1000007))
        assert goal == draw_goal(GoalConfig(), 1000007, (0.0, 0.0, yaw))  # as a SITL vehicle given the seed can
        goal_env.reset(seed=1000008)
        assert goal_env.goal != goal
        goal_env.reset(seed=1000007)
        assert goal_env.goal == goal
        # the same actions give the same frames, rewards and poses with and without a goal
        for a in [4] * 5 + [7] * 10 + [1] * 10:
            o0, r0, t0, _, i0 = plain.step(a)
            o1, r1, t1, _, i1 = goal_env.step(a)
            assert np.array_equal(o0, o1) and r0 == r1 and t0 == t1 and i0["pose"] == i1["pose"]
            if t0:
                break
    finally:
        plain.close()


def test_goal_bearings_cover_every_direction_and_a_spread_narrows_them():
    start = (0.0, 0.0, 0.7)
    rel = [goal_relative(*start, *draw_goal(GoalConfig(), s, start))[1] for s in range(1000000, 1000400)]
    assert min(rel) < -2.8 and max(rel) > 2.8 and abs(np.mean(rel)) < 0.3
    narrow = [goal_relative(*start, *draw_goal(GoalConfig(bearing_spread_rad=0.5), s, start))[1]
              for s in range(1000000, 1000100)]
    assert max(abs(b) for b in narrow) <= 0.5 + 1e-9


def test_without_a_goal_info_and_episode_end_are_the_papers(env):
    assert EnvConfig().goal is None
    _, info = env.reset(seed=1000000)
    assert set(info) == PAPER_INFO_KEYS
    with pytest.raises(ValueError, match="needs the goal task"):
        env.reset(options={"goal": (5.0, 0.0)})


def test_info_reports_the_goals_distance_and_bearing_from_the_pose(goal_env):
    _, info = goal_env.reset(options={"obstacles": [], "start": (1.0, 2.0, 0.0), "goal": (11.0, 12.0)})
    assert info["goal_distance_m"] == pytest.approx(math.hypot(10.0, 10.0))
    assert info["goal_bearing_rad"] == pytest.approx(math.pi / 4)  # ahead and to the left: > 0
    assert info["goal"] == (11.0, 12.0) and info["reached"] is False
    _, info = goal_env.reset(options={"obstacles": [], "start": (0.0, 0.0, math.pi / 2), "goal": (30.0, 0.0)})
    assert info["goal_bearing_rad"] == pytest.approx(-math.pi / 2)  # to the right
    for a in [8] * 10 + [4] * 10:
        _, _, _, _, info = goal_env.step(a)
        x, y, yaw = info["pose"]
        d, b = goal_relative(x, y, yaw, 30.0, 0.0)
        assert info["goal_distance_m"] == pytest.approx(d) and info["goal_bearing_rad"] == pytest.approx(b)
        assert -math.pi <= info["goal_bearing_rad"] < math.pi


def test_arrival_within_the_radius_terminates_the_episode(goal_env):
    goal_env.reset(options={"obstacles": [], "start": (0.0, 0.0, 0.0), "goal": (10.0, 0.0)})
    for step in range(1, 200):
        _, r, terminated, truncated, info = goal_env.step(STRAIGHT)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["reached"] and not info["crashed"]
    assert info["goal_distance_m"] <= 2.0 and step == pytest.approx(80, abs=2)  # 8 m at 1 m/s
    assert r == 0.25  # the paper's reward: arriving adds nothing
    with pytest.raises(RuntimeError, match="reset"):
        goal_env.step(STRAIGHT)


def test_a_crash_is_not_an_arrival_even_within_the_radius(goal_env):
    # the goal circle begins where the crash distance does (x = 4.75 m): the crash wins
    goal_env.reset(options={"obstacles": [(6.0, 0.0, 0.5)], "start": (0.0, 0.0, 0.0), "goal": (6.75, 0.0)})
    while True:
        _, r, terminated, truncated, info = goal_env.step(STRAIGHT)
        if terminated or truncated:
            break
    assert info["crashed"] and not info["reached"] and r == -10.0


def test_missions_time_out_at_the_time_factor_times_the_straight_flight():
    env = ForestEnv(EnvConfig(goal=GoalConfig(distance_m=5.0, time_factor=1.5)))
    try:
        env.reset(options={"obstacles": [], "start": (0.0, 0.0, 0.0), "goal": (0.0, 5.0)})
        steps = 0
        while True:
            _, _, terminated, truncated, info = env.step(8)  # circles by the start, never arrives
            steps += 1
            if terminated or truncated:
                break
        assert truncated and not terminated and not info["reached"] and steps == 75  # 1.5 x 5 s
    finally:
        env.close()


def test_straight_to_goal_reaches_a_goal_in_an_empty_forest_in_the_straight_flights_time():
    env = ForestEnv(_empty_forest(30.0))
    try:
        for seed in (1000000, 1000003):
            obs, info = env.reset(seed=seed)
            turn_s = abs(info["goal_bearing_rad"]) / 0.8  # at most the full yaw rate
            steps = 0
            while True:
                obs, _, terminated, truncated, info = env.step(toward_goal_action(info["goal_bearing_rad"]))
                steps += 1
                if terminated or truncated:
                    break
            assert info["reached"] and not truncated
            assert 28.0 - 0.2 <= info["t_s"] <= 28.0 + turn_s + 1.5  # 30 m less the 2 m radius at 1 m/s
            assert info["distance_m"] <= 28.0 + turn_s * 1.0 + 1.5
    finally:
        env.close()


def test_progress_reward_is_opt_in_and_pays_per_metre_toward_the_goal():
    env = ForestEnv(EnvConfig(goal=GoalConfig(progress_reward=1.0)))
    try:
        _, info = env.reset(options={"obstacles": [], "start": (0.0, 0.0, 0.0), "goal": (50.0, 0.0)})
        before = info["goal_distance_m"]
        _, r, _, _, info = env.step(STRAIGHT)
        assert r == pytest.approx(0.25 + (before - info["goal_distance_m"]))
        assert r > 0.25 + 0.09
    finally:
        env.close()


@pytest.mark.parametrize("kw, match", [
    ({"distance_m": -100.0}, "distance_m=-100.0 is out of range"),
    ({"distance_m": 0.0}, "distance_m=0.0 is out of range"),
    ({"arrival_radius_m": 0.0}, "arrival_radius_m"),
    ({"distance_m": 1.5}, "arrival_radius_m=2.0 is out of range: must be below distance_m"),
    ({"bearing_spread_rad": 4.0}, "bearing_spread_rad"),
    ({"time_factor": 0.5}, "time_factor"),
    ({"progress_reward": -1.0}, "progress_reward"),
    ({"distance_m": float("nan")}, "must be finite"),
])
def test_bad_goal_settings_are_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        GoalConfig(**kw)


def test_a_goal_beyond_the_forest_or_at_the_start_is_refused(goal_env):
    with pytest.raises(ValueError, match="goal.distance_m=120.0 is out of range: the forest reaches 135 m"):
        EnvConfig(goal=GoalConfig(distance_m=120.0))
    with pytest.raises(ValueError, match="goal=.* must be a GoalConfig or a distance"):
        ForestEnv(goal="far")
    with pytest.raises(ValueError, match="within the arrival radius"):
        goal_env.reset(options={"start": (0.0, 0.0, 0.0), "goal": (1.0, 1.0)})
    with pytest.raises(ValueError, match="must be a pair"):
        goal_env.reset(options={"goal": (1.0, 2.0, 3.0)})
