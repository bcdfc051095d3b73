"""`deepflight replay`: a flight video from the logs of a real `sitl` + `fly` pair.

The pair flies in lockstep (`sitl --lockstep --in-flight`), so the flight, its logs and its
recorded frames are the same on every machine and under any load: the counts below are exact.
"""
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from deepflight.ground.drawing import HUD_PX, PANEL_PX
from deepflight.ground.flightlog import LogError, load_flight, runner_to_vehicle_time
from deepflight.harness.sitl_eval import fly_episode, scene_for_seed
from deepflight.onboard.frame_record import read_frames
from deepflight.sim.config import FORESTS, EnvConfig
from runner_helpers import ROOT, read_jsonl

SEED = 1000000  # the evaluation's first forest: 20.2 s to its crash, so 3 s fly clear
FLIGHT_S = 3.0


@pytest.fixture(scope="module")
def flight(shipped_model, tmp_path_factory):
    from deepflight.sim.env import ForestEnv

    env = ForestEnv(EnvConfig(forest=FORESTS["paper"]))
    forest, start = scene_for_seed(env, SEED)
    env.close()
    work = tmp_path_factory.mktemp("replay")
    run = fly_episode(str(shipped_model), forest, start, str(work / "logs"), max_s=FLIGHT_S, lockstep=(SEED, "paper"),
                      record_frames=str(work / "logs" / "frames"))
    assert run.ended == "time limit", (run.ended, (work / "logs" / "vehicle.err").read_text())
    return run, work


def _replay(*args):
    return subprocess.run([sys.executable, "-m", "deepflight.cli", "replay"] + [str(a) for a in args],
                          capture_output=True, text=True, timeout=300, cwd=str(ROOT))


def _video_frames(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


@pytest.mark.slow
def test_a_replay_draws_every_tenth_of_a_second_with_the_policy_frames(flight):
    run, work = flight
    out = work / "flight.mp4"
    res = _replay(run.vehicle_log, run.runner_log, "-o", out)
    assert res.returncode == 0, res.stderr
    states = [r for r in read_jsonl(run.vehicle_log) if r["type"] == "state"]
    assert [round(r["t_s"], 6) for r in states] == [round(0.1 * k, 6) for k in range(31)]  # 0.0 ... 3.0 s
    assert "wrote %s (31 frames, 3.0 s of vehicle time; policy frames)" % out in res.stdout
    assert "31/31" in res.stderr  # the progress bar
    video = _video_frames(out)
    assert len(video) == 31  # one a state record: 10 Hz of vehicle time
    assert all(v.shape == (PANEL_PX + HUD_PX, 2 * PANEL_PX, 3) for v in video)
    assert all(np.abs(a.astype(int) - b).mean() > 0.5 for a, b in zip(video, video[1:]))  # every frame moves on
    # The left panel is the frame the policy decided on, enlarged 5x: the frame recorded for the
    # newest decision at that time (above the caption's row and the arrow's band).
    decisions = [r for r in read_jsonl(run.runner_log) if r["type"] == "decision"]
    recorded = read_frames(str(work / "logs" / "frames"))
    assert len(recorded) == len(decisions) and [d["frame_index"] for d in decisions] == list(range(len(decisions)))
    for k in (5, 17, 30):
        d = [d for d in decisions if d["frame_t_s"] <= 0.1 * k + 1e-6][-1]
        left = cv2.cvtColor(video[k][:PANEL_PX, :PANEL_PX], cv2.COLOR_BGR2GRAY)
        shown = left.reshape(84, 5, 84, 5).mean(axis=(1, 3))
        truth = recorded[d["frame_index"]].astype(float)
        rows = slice(8, 70)  # between the caption and the yaw-rate scale
        assert np.abs(shown[rows] - truth[rows]).mean() < 4.0, k
        other = recorded[(d["frame_index"] + 15) % len(recorded)].astype(float)
        assert np.abs(shown[rows] - other[rows]).mean() > np.abs(shown[rows] - truth[rows]).mean()


@pytest.mark.slow
def test_a_still_and_the_scene_of_a_scripted_flight(flight, tmp_path):
    run, work = flight
    res = _replay(run.runner_log, run.vehicle_log, "-o", tmp_path / "still.png", "--at", "1.5")
    assert res.returncode == 0 and "the frame at 1.5 s" in res.stdout, res.stderr
    still = cv2.imread(str(tmp_path / "still.png"))
    assert still.shape == (PANEL_PX + HUD_PX, 2 * PANEL_PX, 3)
    # The same flight as a scripted scene: the cylinders come from the log's own scene record.
    scene = json.loads((work / "logs" / "scene.json").read_text())
    log = [json.loads(line) for line in open(run.vehicle_log)]
    log[0] = {"type": "scene", "forest": "scripted", "seed": None, "cylinders": len(scene["obstacles"]),
              "start": log[0]["start"], "in_flight": True, "lockstep": True, "obstacles": scene["obstacles"]}
    scripted = tmp_path / "scripted.jsonl"
    scripted.write_text("".join(json.dumps(r) + "\n" for r in log))
    res = _replay(scripted, run.runner_log, "-o", tmp_path / "scripted.png", "--at", "1.5")
    assert res.returncode == 0, res.stderr
    assert np.array_equal(cv2.imread(str(tmp_path / "scripted.png")), still)  # the same forest, drawn the same
    del log[0]["obstacles"]
    scripted.write_text("".join(json.dumps(r) + "\n" for r in log))
    res = _replay(scripted, "-o", tmp_path / "x.png")
    assert res.returncode == 2 and "give the scene file" in res.stderr
    res = _replay(scripted, "-o", tmp_path / "x.png", "--obstacles", work / "logs" / "scene.json")
    assert res.returncode == 0, res.stderr


def _one_line_error(res, *words):
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("deepflight replay: error:") and "Traceback" not in res.stderr, lines
    for w in words:
        assert w in lines[0], lines[0]


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    _one_line_error(_replay(tmp_path / "missing.jsonl"), "missing.jsonl: cannot read it")
    png = tmp_path / "picture.png"
    cv2.imwrite(str(png), np.zeros((8, 8, 3), np.uint8))
    _one_line_error(_replay(png), "line 1 is not JSON")
    (tmp_path / "other.jsonl").write_text('{"type": "lag", "t_s": 1.0}\n')
    _one_line_error(_replay(tmp_path / "other.jsonl"), "neither a vehicle run log")
    runner = tmp_path / "runner.jsonl"
    runner.write_text('{"type": "start", "t_s": 0.0, "model": "m"}\n')
    _one_line_error(_replay(runner), "needs the vehicle's run log")
    vehicle = tmp_path / "vehicle.jsonl"
    vehicle.write_text('{"type": "scene", "forest": "paper", "seed": 3, "start": [0, 0, 1.0]}\n')
    _one_line_error(_replay(vehicle), "no state records")
    _one_line_error(_replay(vehicle, vehicle), "a second vehicle log")
    _one_line_error(_replay(vehicle, "-o", tmp_path / "out.avi"), "the video is .mp4")
    _one_line_error(_replay(vehicle, "-o", tmp_path / "no" / "out.mp4"), "no folder")


def _state(t, x, y):
    return {"type": "state", "t_s": t, "pose": {"x": x, "y": y, "z": 2.0, "yaw": math.pi / 2},
            "velocity": {"vx": 0.0, "vy": 1.0, "vz": 0.0}, "mode": "OFFBOARD", "armed": True, "d_obs_m": 5.0}


def test_verdicts_are_marked_where_the_vehicle_was_on_its_own_clock(tmp_path):
    # The vehicle at 2x real time: its clock runs twice as fast as the runner's.
    vehicle = [{"type": "scene", "forest": "scripted", "seed": None, "obstacles": [[3.0, 5.0, 0.5]], "start": [0, 0, 0]}]
    vehicle += [_state(0.1 * k, 0.0, 0.1 * k) for k in range(101)]
    vehicle.append({"type": "collision", "t_s": 9.95, "pose": {"x": 0.0, "y": 9.95, "z": 2.0, "yaw": 0.0},
                    "d_obs_m": 0.7})
    runner = [{"type": "start", "t_s": 0.0, "model": "m"}]
    runner += [{"type": "decision", "t_s": 100.0 + 0.05 * k, "frame_t_s": 0.1 * k, "seq": k, "action": 4,
                "yaw_rate_rad_s": 0.0, "latency_ms": 2.0} for k in range(60)]
    runner.append({"type": "safety", "t_s": 100.0 + 0.05 * 30.5, "action": "hover", "reason": "stale frames"})
    runner.append({"type": "safety", "t_s": 104.0, "action": "hand_back", "reason": "geofence"})  # past the decisions
    runner.append({"type": "safety", "t_s": 101.0, "action": "fly", "reason": ""})  # not marked
    for name, recs in (("v.jsonl", vehicle), ("r.jsonl", runner)):
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"type": "sta')  # torn last line
    f = load_flight([str(tmp_path / "r.jsonl"), str(tmp_path / "v.jsonl")])
    assert [(m.kind, round(m.t_s, 6)) for m in f.marks] == [("hover", 3.05), ("hand_back", 8.0), ("collision", 9.95)]
    assert [(m.x, round(m.y, 6)) for m in f.marks] == [(0.0, 3.0), (0.0, 8.0), (0.0, 9.95)]
    assert f.frames is None and "without --record-frames" in f.frames_note
    assert list(f.forest.x) == [3.0] and len(f.states) == 101
    to_vehicle = runner_to_vehicle_time(runner)
    assert to_vehicle(99.0) == pytest.approx(-2.0) and to_vehicle(100.525) == pytest.approx(1.05)
    with pytest.raises(LogError, match="--frames needs the runner's log"):
        load_flight([str(tmp_path / "v.jsonl")], frames_dir=str(tmp_path))
