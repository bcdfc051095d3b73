"""Full-stack missions (issue 28 part 4): `sitl-eval --mission` uploads the env's goal as a
mission with a real client, the runner flies it, and in lockstep every mission is the env's
(`eval --goal`) exactly; `demo --mission` flies three waypoints and draws them.

Outcomes are asserted in lockstep only (time stands at each frame until the runner's answer is
in, so they are the simulation's); the real-time run asserts what real time promises.
"""
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from deepflight.ground.drawing import WAYPOINT
from deepflight.ground.planfile import plan_waypoints, read_plan, write_plan
from deepflight.harness.ground_station import forest_mission, goal_mission
from deepflight.link.mav import M
from deepflight.link.mission import Home
from deepflight.sim.config import EnvConfig, GoalConfig
from runner_helpers import ROOT, read_jsonl

HOME = Home(47.397742, 8.545594, 488.0, 0.0, 0.0, 0.0)
# Missions of 25 m: seed 1 000 001 is reached after 255 steps, 1 000 002 collides after 47
# (the env's, `deepflight eval --goal 25 models/dqn.ts`).
SEEDS = (1000001, 2)


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "deepflight.cli"] + [str(a) for a in args], capture_output=True,
                          text=True, timeout=timeout, cwd=str(ROOT))


def test_a_goal_mission_is_a_waypoint_at_the_goal_within_the_arrival_radius_then_land():
    mission = goal_mission((12.3, -20.1), EnvConfig(goal=GoalConfig(distance_m=25.0)))
    px4, ardupilot = mission.items(HOME), mission.items(HOME, item0_is_home=True)
    assert [it.command for it in px4] == [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LAND]
    wp = px4[0]
    assert (wp.frame, wp.param2, wp.z) == (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2.0, 2.0)
    x, y = HOME.to_local(wp.x / 1e7, wp.y / 1e7)
    assert math.hypot(x - 12.3, y + 20.1) < 0.01  # 1e-7 degrees: within a centimetre
    # ArduPilot: item 0 is home, the waypoint item 1
    assert [it.seq for it in ardupilot] == [0, 1, 2] and (ardupilot[0].x, ardupilot[0].y) == (473977420, 85455940)
    assert (mission.land_seq(False), mission.land_seq(True)) == (1, 2)


def test_a_plan_file_keeps_the_waypoints(tmp_path):
    mission = forest_mission((0.0, 0.0, math.pi / 2), (20.0, 20.0, 20.0), (0.0, 0.5, -1.0))
    write_plan(tmp_path / "m.plan", mission.items(HOME), HOME)
    plan = json.loads((tmp_path / "m.plan").read_text())
    assert plan["fileType"] == "Plan" and len(plan["mission"]["items"]) == 4
    got = plan_waypoints(read_plan(tmp_path / "m.plan"), HOME)
    assert [seq for seq, *_ in got] == [0, 1, 2]
    for (_, x, y, r), (wx, wy) in zip(got, mission.waypoints):
        assert math.hypot(x - wx, y - wy) < 0.01 and r == 2.0
    assert math.hypot(*mission.waypoints[0]) == pytest.approx(20.0)
    (tmp_path / "bad.plan").write_text("{}")
    with pytest.raises(ValueError, match="not a QGroundControl plan file"):
        read_plan(tmp_path / "bad.plan")


def test_the_live_view_draws_the_plans_waypoints_where_home_places_them(tmp_path):
    from deepflight.ground.view import LiveState, LiveView

    mission = forest_mission((0.0, 0.0, 0.0), (10.0, 10.0, 10.0), (0.0, 1.2, 1.2))
    write_plan(tmp_path / "m.plan", mission.items(HOME), HOME)
    state = LiveState()
    state.telemetry = {"yaw_enu_rad": 0.0, "mission_current": 1, "home": tuple(HOME), "item0_is_home": False}
    state.path, state.version = [(0.0, 0.0), (5.0, 0.0)], 1
    view = LiveView(state, None, 40.0, {}, read_plan(tmp_path / "m.plan"))
    img = cv2.imdecode(np.frombuffer(view.map_png(), np.uint8), cv2.IMREAD_COLOR)
    assert "home" not in json.loads(view.state_json())
    for x, y in mission.waypoints:
        u, v = view.map._uv(5.0, 0.0, x, y)
        patch = img[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3]
        assert np.all(patch == WAYPOINT, axis=2).sum() >= 9, (x, y)


def test_mission_options_are_checked():
    for args, text in ((("--goal-weight", "3"), "--goal-weight applies to missions: add --mission"),
                       (("--mission", "0"), "--mission 0: the goal's distance must be > 0 m"),
                       (("--mission", "150"), "--mission 150"),
                       (("--mission", "25", "--goal-weight", "-1"), "--goal-weight")):
        res = _cli("sitl-eval", *args, timeout=60)
        assert res.returncode == 2 and text in res.stderr, (args, res.stderr)
    res = _cli("demo", "--goal-weight", "3", timeout=60)
    assert res.returncode == 2 and "add --mission" in res.stderr


@pytest.mark.slow
def test_lockstep_missions_full_stack_are_the_envs_missions(shipped_model, tmp_path):
    res = _cli("sitl-eval", "--model", shipped_model, "--mission", "25", "--lockstep", "--episodes", SEEDS[1],
               "--seed", SEEDS[0], "--json", tmp_path / "out.json", "--workdir", tmp_path / "logs")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "missions: goal 25 m, arrival within 2 m, time limit 50 s" in res.stdout
    assert "lockstep: 2 of 2 missions identical to the in-process evaluation (same outcome" in res.stdout
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["lockstep"]["identical"] == 2 and out["lockstep"]["bit_exact_paths"] == 2
    full, env = out["episodes_detail"], out["in_process"]["episodes_detail"]
    assert [(d["mission"]["reached"], d["crashed"], d["steps"]) for d in full] == [(True, False, 255), (False, True, 47)]
    assert [(d["mission"]["reached"], d["crashed"], d["steps"]) for d in env] == [(True, False, 255), (False, True, 47)]
    assert full[0]["runner_decisions"] == 255  # the runner decided every step, and not one more
    assert full[0]["mission"]["path_over_straight"] == pytest.approx(env[0]["mission"]["path_over_straight"], abs=1e-6)
    assert out["mission"]["reached"] == out["in_process"]["mission"]["reached"] == 1
    # the vehicle's log tells the mission: the upload placed in the sim's frame, the hand-back
    log = read_jsonl(tmp_path / "logs" / "ep0000" / "vehicle.jsonl")
    uploaded = [r for r in log if r["type"] == "mission" and r["event"] == "uploaded"]
    assert len(uploaded) == 1 and [it["command"] for it in uploaded[0]["items"]] == [M.MAV_CMD_NAV_WAYPOINT,
                                                                                      M.MAV_CMD_NAV_LAND]
    wp = uploaded[0]["items"][0]
    assert math.hypot(wp["x"] - full[0]["mission"]["goal"][0], wp["y"] - full[0]["mission"]["goal"][1]) < 0.01
    assert [r["seq"] for r in log if r["type"] == "mission" and r["event"] == "current"][-1] == 1
    assert (tmp_path / "logs" / "ep0000" / "mission.plan").is_file()


@pytest.mark.slow
def test_a_real_time_mission_run_completes_with_the_mission_table(shipped_model, tmp_path):
    res = _cli("sitl-eval", "--model", shipped_model, "--mission", "25", "--episodes", "1", "--seed", "1000003",
               "--speed", "2", "--json", tmp_path / "out.json", "--workdir", tmp_path / "logs")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "missions: goal 25 m" in res.stdout and "dqn-sitl w=2" in res.stdout and "lockstep:" not in res.stdout
    out = json.loads((tmp_path / "out.json").read_text())
    m = out["mission"]
    assert m["episodes"] == 1 and m["reached"] + m["collided"] + m["timed_out"] == 1


@pytest.mark.slow
def test_demo_flies_a_three_waypoint_mission_and_draws_it(shipped_model, tmp_path):
    res = _cli("demo", "--model", shipped_model, "--mission", "--lockstep", "--seed", "1000001", "--duration", "12",
               "--plot", tmp_path / "demo.png", "--workdir", tmp_path / "logs")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "mission:" in res.stdout and "of 3 waypoints reached" in res.stdout
    assert (tmp_path / "demo.mp4").stat().st_size > 0 and (tmp_path / "logs" / "mission.plan").is_file()
    png = cv2.imread(str(tmp_path / "demo.png"))
    assert np.all(png == WAYPOINT, axis=2).sum() > 50  # the waypoints' markers, in their colour
    log = read_jsonl(tmp_path / "logs" / "vehicle.jsonl")
    assert any(r["type"] == "mission" and r["event"] == "uploaded" and len(r["items"]) == 4 for r in log)
    # the video's map draws the waypoint where it lies (the vehicle flies toward the first)
    from deepflight.ground.flightlog import load_flight
    from deepflight.ground.replay import FlightRenderer

    flight = load_flight([tmp_path / "logs" / "vehicle.jsonl", tmp_path / "logs" / "runner.jsonl"])
    assert len(flight.waypoints) == 3
    renderer = FlightRenderer(flight)
    t = renderer.times()[-1]
    frame = renderer.frame(float(t))
    st = flight.states[flight.state_at(t)]
    w = flight.waypoints[0]
    u, v = renderer.map._uv(st.x, st.y, w.x, w.y)
    panel = frame[:, frame.shape[1] // 2:]
    patch = panel[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3]
    assert np.all(patch == WAYPOINT, axis=2).sum() >= 9
