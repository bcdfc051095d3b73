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
    (dict(seen_frames=-1), "seen_frames"),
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


def test_seen_cylinders_are_those_in_the_cameras_field_of_view():
    planner = PrivilegedPlanner(seen_frames=4)
    # ahead (0 deg), 25 deg left, beside (90 deg), behind, and ahead but beyond the 30 m range
    forest = scripted_forest([(5.0, 0.0, 0.5), (5 * math.cos(0.436), 5 * math.sin(0.436), 0.5), (0.0, 5.0, 0.5),
                              (-5.0, 0.0, 0.5), (35.0, 0.0, 0.5)], 6.0)
    assert planner.seen(forest, [(0.0, 0.0, 0.0)]).tolist() == [0, 1]
    # turning left by 90 degrees over the frames brings the one beside into view
    assert planner.seen(forest, [(0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2)]).tolist() == [0, 1, 2]


def test_a_cylinder_the_camera_never_saw_does_not_steer_the_fov_limited_planner(env):
    # One cylinder just right of the path, beside the UAV (out of view): the full planner
    # turns left, away from it; the field-of-view planner does not know it is there.
    scene = [(0.5, -1.4, 0.5)]
    env.reset(options={"obstacles": scene, "start": (0.0, 0.0, 0.0)})
    assert PrivilegedPlanner().act_in(env) > STRAIGHT
    assert PrivilegedPlanner(seen_frames=4).act_in(env) == STRAIGHT
