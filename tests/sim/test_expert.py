import math

import numpy as np
import pytest

from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv
from deepflight.sim.expert import PrivilegedPlanner
from deepflight.sim.forest import scripted_forest

STRAIGHT = 4


@pytest.fixture(scope="module")
def env():
    e = ForestEnv()
    yield e
    e.close()


def test_open_ground_flies_straight():
    planner = PrivilegedPlanner()
    empty = scripted_forest([], 6.0)
    assert planner.act(0.0, 0.0, 0.3, empty) == STRAIGHT
    assert planner.act(5.0, 1.0, 0.3, empty, origin=(0.0, 0.0)) == STRAIGHT


def test_turns_away_from_a_cylinder_dead_ahead():
    planner = PrivilegedPlanner()
    ahead = scripted_forest([(2.5, 0.0, 0.5)], 6.0)
    assert planner.act(0.0, 0.0, 0.0, ahead) != STRAIGHT
    # A cylinder ahead and to the left: it turns right (clockwise: actions below 4).
    left = scripted_forest([(2.5, 0.4, 0.5)], 6.0)
    assert planner.act(0.0, 0.0, 0.0, left) < STRAIGHT


def test_flies_past_a_wall_with_a_gap(env):
    # Cylinders across the path at x = 6 m with one gap at y = 3 m: the straight line crashes.
    wall = [(6.0, y, 0.5) for y in np.arange(-12.0, 12.5, 1.5) if abs(y - 3.0) > 2.0]
    planner = PrivilegedPlanner()
    env.reset(options={"obstacles": wall, "start": (0.0, 0.0, 0.0)})
    for _ in range(200):
        _, _, crashed, truncated, info = env.step(planner.act_in(env))
        assert not crashed
        x, y, _ = info["pose"]
        if x > 8.0:
            break
    assert x > 8.0 and abs(y - 3.0) < 2.0


def test_keeps_going_away_from_the_start_instead_of_circling(env):
    planner = PrivilegedPlanner()
    env.reset(seed=1000001)
    for _ in range(300):
        _, _, crashed, truncated, info = env.step(planner.act_in(env))
        if crashed:
            break
    assert info["displacement_m"] > 0.6 * info["distance_m"]


@pytest.mark.parametrize("kw, match", [
    (dict(hold_steps=0), "hold_steps"),
    (dict(hold_steps=40, horizon_steps=30), "hold_steps"),
    (dict(margin_m=0.5), "crash distance"),
])
def test_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        PrivilegedPlanner(EnvConfig(), **kw)


def test_expert_baseline_in_eval_beats_the_straight_line(tmp_path, capsys):
    import json

    from deepflight.cli import main

    out = tmp_path / "e.json"
    assert main(["eval", "--policy", "straight", "expert", "--episodes", "4", "--seed", "1000000",
                 "--json", str(out), "--no-progress"]) == 0
    straight, expert = json.loads(out.read_text())
    assert expert["policy"] == "expert"
    assert expert["crashes"] < straight["crashes"] and expert["mean_distance_m"] > 2 * straight["mean_distance_m"]
    assert math.isfinite(expert["avoidance_rate"])
