"""Full-stack episodes: metrics read from the vehicle's log, the demo, and the shipped model's flight."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from deepflight.harness.sitl_eval import (EpisodeRun, episode_result, fly_episode, runner_summary, scene_for_seed,
                                          write_scene)
from deepflight.sim.config import FORESTS, EnvConfig
from deepflight.sim.forest import scripted_forest
from runner_helpers import ROOT

# A real-time full-stack flight is not bit-for-bit repeatable (frames and setpoints cross real
# sockets in real time, and a loaded machine changes when each frame is decided), so the
# real-time test below asserts only what real time promises: the policy's rate, the setpoint
# stream, latency bounds and a vehicle that kept up at 1x. Outcomes are asserted exactly by
# the lockstep flights (test_lockstep.py) and the in-process record (tests/policy).
SHIPPED_FOREST_SEED = 1000004


def _log(tmp_path, states, collision=None):
    path = tmp_path / "vehicle.jsonl"
    with open(path, "w") as f:
        for r in states:
            f.write(json.dumps(r) + "\n")
        if collision:
            f.write(json.dumps(collision) + "\n")
    return EpisodeRun(str(path), str(tmp_path / "none.jsonl"), "test", 0.0)


def _state(t, x, y, mode="OFFBOARD", d_obs=10.0):
    return {"type": "state", "t_s": t, "pose": {"x": x, "y": y, "z": 2.0, "yaw": math.pi / 2}, "mode": mode,
            "d_obs_m": d_obs}


def test_episode_metrics_come_from_the_vehicle_log_as_the_env_counts_them(tmp_path):
    forest = scripted_forest([(1.5, 10.0, 0.5), (30.0, 30.0, 0.5)], 6.0)
    # Takeoff in hold (not counted), then north along x = 0 at 1 m/s past the cylinder at (1.5, 10).
    states = [_state(t / 10, 0.0, 0.0, mode="AUTO.LOITER") for t in range(5)]
    states += [_state(0.5 + k / 10, 0.0, k / 10) for k in range(200)]
    r = episode_result(7, _log(tmp_path, states), forest, EnvConfig(), max_s=100.0)
    assert (r.seed, r.crashed, r.obstacles_encountered) == (7, False, 1)  # passed within 1 m of its surface
    assert r.distance_m == pytest.approx(19.9, abs=1e-6) and r.steps == 199
    # A collision ends the episode there and costs the env's -10.
    crash = {"type": "collision", "t_s": 10.5, "pose": {"x": 0.0, "y": 10.0, "z": 2.0, "yaw": 0.0}, "d_obs_m": 0.7}
    r2 = episode_result(7, _log(tmp_path, states, crash), forest, EnvConfig(), max_s=100.0)
    assert r2.crashed and r2.distance_m == pytest.approx(10.0, abs=1e-6) and r2.steps == 100
    # steps 1-99 earn +0.25 each; the crash step (t = 10.5, whose state record the collision
    # stands for) earns the env's -10 once
    assert r2.episode_return == pytest.approx(r.episode_return / 199 * 99 - 10.0, abs=1e-6)
    # Only 100 s under the policy count (the env's 1000 steps).
    r3 = episode_result(7, _log(tmp_path, states), forest, EnvConfig(), max_s=5.0)
    assert r3.distance_m == pytest.approx(5.0, abs=1e-6)


def test_scene_is_the_in_process_episode(tmp_path):
    from deepflight.sim.env import ForestEnv

    env = ForestEnv()
    forest, (x, y, yaw) = scene_for_seed(env, 1000003)
    obs, info = env.reset(seed=1000003)
    assert np.array_equal(forest.x, env.forest.x) and env.trajectory[0] == (x, y, yaw)
    env.close()
    write_scene(tmp_path / "scene.json", forest, (x, y, yaw))
    scene = json.loads((tmp_path / "scene.json").read_text())
    assert len(scene["obstacles"]) == len(forest.x)
    assert scene["start"][2] == pytest.approx((90 - math.degrees(yaw)) % 360)  # compass heading for --start


@pytest.mark.slow
def test_demo_flies_and_reports(models, tmp_path):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "demo", "--model", str(models / "dqn.ts"),
                          "--duration", "3", "--speed", "3", "--plot", str(tmp_path / "demo.png"),
                          "--workdir", str(tmp_path / "logs")],
                         capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert res.returncode == 0, res.stdout + res.stderr
    for line in ("flown:", "obstacles passed:", "collisions:", "setpoint rate:", "latency:"):
        assert line in res.stdout
    assert "flies paper forest 1000000" in res.stdout  # the default forest (SPEC §1)
    assert (tmp_path / "demo.png").stat().st_size > 10000
    import cv2

    # beside the plot, the flight's video as `deepflight replay` draws it: takeoff and 3 s at 10 Hz
    video = cv2.VideoCapture(str(tmp_path / "demo.mp4"))
    assert "wrote %s" % (tmp_path / "demo.mp4") in res.stdout and video.get(cv2.CAP_PROP_FRAME_COUNT) >= 30
    assert video.get(cv2.CAP_PROP_FRAME_WIDTH) == 840
    flown = float(res.stdout.split("flown:")[1].split("s of vehicle time")[0])
    assert 2.5 <= flown <= 3.1 or "collisions:        1" in res.stdout


@pytest.mark.slow
def test_a_real_time_flight_keeps_the_policy_rate_the_setpoint_stream_and_latency(shipped_model, tmp_path):
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=FORESTS["paper"])
    env = ForestEnv(config)
    forest, start = scene_for_seed(env, SHIPPED_FOREST_SEED)
    env.close()
    run = fly_episode(str(shipped_model), forest, start, str(tmp_path), speed=1.0, max_s=10.0)
    assert run.ended in ("time limit", "collision"), run.ended
    r = episode_result(SHIPPED_FOREST_SEED, run, forest, config, max_s=10.0)
    assert r.crashed == (run.ended == "collision")  # a collision is the vehicle's verdict, logged
    log = [json.loads(line) for line in open(run.vehicle_log)]
    assert not [x for x in log if x["type"] == "lag"]  # the vehicle held 1x
    s = runner_summary(run)
    # decisions at 10 Hz of camera time, each a setpoint; the stream between them at 20 Hz
    assert abs(s["decision_rate_camera_hz"] - 10.0) < 0.5 and s["setpoints"] >= s["decisions"] >= 0.8 * r.steps
    assert s["setpoint_rate_hz"] >= 18.0
    assert s["latency_ms_p50"] < 20.0 and s["latency_ms_p99"] < 100.0  # frame in hand to setpoint sent
    verdicts = [x for x in map(json.loads, open(run.runner_log)) if x["type"] == "safety"]
    assert verdicts and verdicts[0]["action"] == "fly"


def test_a_collision_in_the_margin_after_the_time_limit_is_not_the_episodes():
    from deepflight.harness.sitl_eval import _control_window

    def log(collision_t):
        states = [{"type": "state", "t_s": t, "mode": "POSCTL" if t < 1.0 else "OFFBOARD"} for t in (0.5, 1.0, 5.0)]
        return states + [{"type": "collision", "t_s": collision_t}]

    # In control from 1.0 s: a 10 s episode ends at 11.0 s; real time flies on 0.5 s after it.
    assert _control_window(log(10.9), 10.0)[1:] == (1, [{"type": "collision", "t_s": 10.9}])
    assert _control_window(log(11.3), 10.0)[1:] == (1, [])
    assert _control_window(log(0.7), 10.0)[1:] == (1, [])  # before the runner took over
    assert _control_window([{"type": "state", "t_s": 0.5, "mode": "POSCTL"}], 10.0)[1] is None


def test_two_proportion_test_of_avoidance_rates():
    from deepflight.harness.sitl_eval import two_proportion_test

    assert two_proportion_test(21, 486, 21, 486) == (0.0, True)
    z, same = two_proportion_test(10, 100, 30, 100)
    assert z == pytest.approx(-0.2 / math.sqrt(0.2 * 0.8 * 0.02)) and not same
    z, same = two_proportion_test(20, 100, 26, 110)
    assert abs(z) < 1.96 and same
    with pytest.raises(ValueError):
        two_proportion_test(0, 0, 1, 10)


def test_demo_picks_the_shipped_model_of_its_sensor_and_refuses_another_sensors(tmp_path):
    from deepflight.cli.demo import SENSOR_MODELS
    from deepflight.common.modelfile import file_sensor
    from deepflight.common.sensors import SENSORS

    assert sorted(SENSOR_MODELS) == sorted(SENSORS)  # a shipped model for every sensor, reading that sensor
    for sensor, path in SENSOR_MODELS.items():
        assert file_sensor(str(ROOT / path)) == sensor
    # the laser's model is the shipped one; a camera model fed the scan is refused by name
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "demo", "--sensor", "laser", "--model",
                          "models/dqn.ts", "--plot", str(tmp_path / "d.png")], capture_output=True, text=True,
                         timeout=120, cwd=str(ROOT))
    assert res.returncode == 2 and "reads the rgb sensor" in res.stderr, res.stderr
