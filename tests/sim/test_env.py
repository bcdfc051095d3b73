import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import deepflight.sim  # noqa: F401  (registers the env)
from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv


def test_registered_and_passes_check_env():
    env = gym.make("deepflight/Forest-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space == gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    assert env.action_space == gym.spaces.Discrete(9)
    env.close()


def test_first_observation_repeats_the_first_frame_and_stack_shifts_oldest_first(env):
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.uint8 and obs.shape == (4, 84, 84)
    assert all(np.array_equal(obs[0], obs[i]) for i in range(4))
    assert obs.std() > 5  # a real image, not a blank
    nxt, *_ = env.step(4)
    assert np.array_equal(nxt[:3], obs[1:]) and not np.array_equal(nxt[3], obs[3])


def test_same_seed_same_episode(env):
    def roll(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(15):
            obs, r, term, trunc, info = env.step(int(rng.integers(9)))
            out.append((obs, r, info["pose"], info["d_obs_m"]))
            if term or trunc:
                break
        return out
    a, b, c = roll(11), roll(11), roll(12)
    assert np.array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]
    assert not np.array_equal(a[0], c[0])


def test_starts_in_steady_flight_at_spec_altitude_with_uniform_yaw(env):
    yaws = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        x, y, yaw = info["pose"]
        assert (x, y) == (0.0, 0.0)
        yaws.append(yaw % (2 * np.pi))
        assert info["d_obs_m"] >= 3.0 - 1e-9
    s = env.world.state()
    assert s.z == pytest.approx(2.0) and s.forward_speed_m_s == pytest.approx(1.0)
    assert min(yaws) < 1.0 and max(yaws) > 5.3  # covers [0, 2π)


def test_scripted_crash_terminates_with_the_crash_reward(env):
    obs, info = env.reset(options={"obstacles": [(8.0, 0.0, 0.5)], "start": (0.0, 0.0, 0.0)})
    assert info["d_obs_m"] == pytest.approx(7.5)
    rewards, steps = [], 0
    while True:
        obs, r, term, trunc, info = env.step(4)
        rewards.append(r)
        steps += 1
        if term or trunc:
            break
    assert term and not trunc and info["crashed"]
    assert rewards[-1] == -10.0
    assert info["d_obs_m"] < 0.75
    # surface 7.5 m ahead, crash below 0.75 m: about 6.75 m flown at 1 m/s
    assert info["distance_m"] == pytest.approx(6.8, abs=0.15)
    assert info["obstacles_encountered"] == 1
    assert any(-5.0 <= r < 0 for r in rewards) and rewards[0] == 0.25
    with pytest.raises(RuntimeError, match="reset"):
        env.step(4)


def test_turning_away_avoids_the_obstacle(env):
    env.reset(options={"obstacles": [(8.0, 0.0, 0.5)], "start": (0.0, 0.0, 0.0)})
    for _ in range(100):
        obs, r, term, trunc, info = env.step(8)  # full left turn: circles away, 1.25 m radius
        assert not term
    x, y, yaw = info["pose"]
    assert info["obstacles_encountered"] == 0 and np.hypot(x, y) < 3.0


def test_truncated_after_max_steps():
    env = ForestEnv(EnvConfig(max_steps=5))
    env.reset(options={"obstacles": []})
    for i in range(5):
        *_, term, trunc, info = env.step(4)
    assert trunc and not term and info["step"] == 5 and info["distance_m"] == pytest.approx(0.5, abs=0.01)
    env.close()


@pytest.mark.parametrize("action", [9, -1, 4.0, "4", None, True, np.array([4])])
def test_bad_actions_are_rejected(env, action):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    env.step(np.int64(4))  # numpy integers are fine, and the episode goes on


@pytest.mark.parametrize("options, match", [
    ({"obstacles": [(1, 2)]}, r"obstacles\[0\]"),
    ({"start": (0, 0)}, "start"),
    ({"start": (0, 0, float("inf"))}, "non-finite"),
    ({"wind": 3}, "unknown reset option"),
])
def test_bad_reset_options_are_rejected(env, options, match):
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_render_rgb_array_and_bad_render_mode():
    env = ForestEnv(render_mode="rgb_array")
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (84, 84, 3) and img.dtype == np.uint8
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        ForestEnv(render_mode="human")


def test_runs_inside_async_vector_env():
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("deepflight/Forest-v0")] * 2)
    try:
        obs, infos = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 4, 84, 84)
        for _ in range(5):
            obs, r, term, trunc, infos = envs.step(np.array([4, 0]))
        assert obs.shape == (2, 4, 84, 84) and r.shape == (2,)
        assert "d_obs_m" in infos
    finally:
        envs.close()


def test_action_8_turns_counter_clockwise_1_6_rad_in_2_s(env):
    _, info = env.reset(options={"obstacles": [], "start": (0.0, 0.0, 0.0)})
    total, prev = 0.0, info["pose"][2]
    for _ in range(20):  # 2 s at +0.8 rad/s
        *_, info = env.step(8)
        yaw = info["pose"][2]
        total += (yaw - prev + np.pi) % (2 * np.pi) - np.pi
        prev = yaw
    assert total == pytest.approx(1.6, abs=0.05)
    _, info = env.reset(options={"obstacles": [], "start": (0.0, 0.0, 0.0)})
    for _ in range(20):
        *_, info = env.step(0)
    assert info["pose"][2] == pytest.approx(-1.6, abs=0.05)  # action 0: clockwise


def test_the_simulator_keeps_pybullets_banner_off_the_terminal():
    import subprocess
    import sys

    code = "from deepflight.sim.env import ForestEnv; e = ForestEnv(); e.reset(seed=1); e.close(); print('ok')"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout == "ok\n", res.stderr
    assert "pybullet build time" not in res.stderr


def test_forest_is_chosen_by_name_at_make_and_recorded_in_the_config():
    paper, dense = gym.make("deepflight/Forest-v0"), gym.make("deepflight/Forest-v0", forest="dense")
    try:
        assert paper.unwrapped.config.forest.name == "paper" and dense.unwrapped.config.forest.name == "dense"
        paper.reset(seed=4)
        dense.reset(seed=4)
        # half the density: in the 100 m square around the start the grid has about half the trees
        near = [int(np.sum((np.abs(e.unwrapped.forest.x) < 50) & (np.abs(e.unwrapped.forest.y) < 50)))
                for e in (paper, dense)]
        assert 300 < near[0] < 360 and 600 < near[1] < 720
    finally:
        paper.close(), dense.close()
    with pytest.raises(ValueError, match="choose one of paper, dense"):
        gym.make("deepflight/Forest-v0", forest="jungle")


def test_env_config_refuses_an_action_map_or_stack_the_runner_would_not_fly():
    with pytest.raises(ValueError, match=r"n_actions=\(5, 0\.2\) is out of range: the action map is 9 actions 0\.2"):
        EnvConfig(n_actions=5)
    with pytest.raises(ValueError, match="n_actions=.*out of range"):
        EnvConfig(yaw_rate_step_rad_s=0.1)
    with pytest.raises(ValueError, match=r"stack=3 is out of range: observations stack 4 frames"):
        EnvConfig(stack=3)
