"""Lockstep episodes back to back (issue 31): one vehicle (``sitl --episodes-from-stdin``) and
one runner per worker for all its episodes, each still the env's episode tick for tick."""
import json
import subprocess
import sys

import pytest

from deepflight.autopilot_bridge.sitl import LineReader
from deepflight.cli.sitl import episode_log, parse_request
from deepflight.harness.sitl_eval import EpisodePair, episode_result, fly_back_to_back, seed_forest
from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.sim.config import EnvConfig

SHORT_S = 30.0
# 1000031: the shipped model's crash after 21.7 s; 1000015: a crash after 44 steps; the others fly 30 s
SEEDS = (1000031, 1000032, 1000015, 1000033)


def _fields(r):
    return (r.seed, r.steps, r.crashed, r.obstacles_encountered, r.distance_m, r.episode_return)


def _in_process(model, seeds, max_s=SHORT_S):
    config = EnvConfig(max_steps=int(round(max_s * 10)))
    by_seed = {}
    for seed in seeds:
        by_seed[seed] = evaluate(lambda: make_policy(str(model)), 1, seed, config, progress=False)[0]
    return config, by_seed


@pytest.mark.slow
def test_two_workers_fly_their_episodes_back_to_back_as_the_env_does(shipped_model, tmp_path):
    config, env_results = _in_process(shipped_model, SEEDS)
    outcomes = list(fly_back_to_back(list(enumerate(SEEDS)), str(shipped_model), config, str(tmp_path), workers=2,
                                     max_s=SHORT_S))
    assert sorted(o.index for o in outcomes) == [0, 1, 2, 3]
    for o in outcomes:
        assert o.error is None, o.error
        assert _fields(o.result) == _fields(env_results[o.seed]), o.seed  # to the last bit
        assert o.ended == ("collision" if env_results[o.seed].crashed else "time limit")
    per_worker = {}
    for o in outcomes:
        per_worker.setdefault(o.workdir, []).append(o.seed)
    assert len(per_worker) == 2  # both pairs flew
    for workdir, seeds in per_worker.items():
        runner = [json.loads(line) for line in open(f"{workdir}/runner.jsonl")]
        # one runner for all of the worker's episodes, one takeover; each new forest a camera restart
        assert sum(r["type"] == "start" for r in runner) == 1
        assert sum(r.get("text", "").startswith("in control") for r in runner) == 1
        restarts = [r for r in runner if r.get("text", "").startswith("camera: a new stream")]
        assert len(restarts) == len(seeds) - 1
        end = [r for r in runner if r["type"] == "end"][-1]  # stopped by the harness when its episodes ran out
        assert end["camera_restarts"] == len(seeds) - 1
        assert end["decision_rate_camera_hz"] == pytest.approx(10.0, rel=0.01)  # camera time, each stream's own
        for seed in seeds:
            scene = json.loads(open(f"{workdir}/vehicle-{seed}.jsonl").readline())
            assert (scene["type"], scene["seed"]) == ("scene", seed)


@pytest.mark.slow
def test_a_bad_request_is_refused_and_the_next_episode_still_flies(shipped_model, tmp_path):
    config, env_results = _in_process(shipped_model, (1000015, 1000031))
    pair = EpisodePair(str(shipped_model), config, str(tmp_path), max_s=SHORT_S)
    try:
        first = pair.fly(1000015)  # ends in a crash: the vehicle disarmed, the runner flies on
        assert first.ended == "collision"
        pair.vehicle.stdin.write(b"next forest\n")
        pair.vehicle.stdin.flush()
        refused = pair._next_event(__import__("time").monotonic() + 30)
        assert refused["event"] == "refused" and "expected `next SEED`" in refused["error"]
        second = pair.fly(1000031)
        result = episode_result(1000031, second, seed_forest(config, 1000031), config, max_s=SHORT_S)
        assert _fields(result) == _fields(env_results[1000031])
    finally:
        pair.close()


def test_request_lines_and_log_names():
    assert parse_request("next 1000031") == 1000031 and parse_request("  next 0 ") == 0
    for bad in ("next", "next -1", "next 1.5", "go 5", "next 5 6", "next " + "9" * 30):
        with pytest.raises(ValueError, match="expected `next SEED`"):
            parse_request(bad)
    assert episode_log("logs/vehicle-{seed}.jsonl", 7) == "logs/vehicle-7.jsonl" and episode_log(None, 7) is None


def test_request_lines_are_read_whole_and_bounded():
    import os

    r, w = os.pipe()
    reader = LineReader(r)
    try:
        os.write(w, b"next 1\nnext ")
        reader.read()
        assert reader.line() == "next 1" and reader.line() is None
        os.write(w, b"2\n" + b"x" * 10_000 + b"\nnext 3\n")
        while len(reader._lines) < 3:
            reader.read()
        assert reader.line() == "next 2"
        assert len(reader.line()) == LineReader.MAX_LINE  # cut, and refused by its parser
        assert reader.line() == "next 3"
        os.close(w)
        reader.read()
        assert reader.ended
    finally:
        os.close(r)


@pytest.mark.parametrize("extra, message", [
    ([], "needs --in-flight"),
    (["--lockstep", "--in-flight", "--log", "vehicle.jsonl"], "put {seed} in it"),
    (["--lockstep", "--in-flight", "--obstacles", "x.json"], "neither --obstacles nor --start"),
])
def test_episodes_from_stdin_needs_what_it_flies(extra, message):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "sitl", "--episodes-from-stdin"] + extra,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and message in res.stderr, res.stderr


def test_the_next_forest_keeps_the_companions_stream_live_from_its_first_tick():
    # In real time the next run's first ticks come before the runner's next setpoint: without
    # the stream carried over, PX4's offboard loss failsafe held the vehicle at once (the soak
    # benchmark's third episode: "Failsafe: no offboard setpoints, holding").
    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.autopilot_bridge.topics import Setpoint
    from deepflight.harness.sitl_eval import free_udp_port
    from deepflight.link.modes import Mode

    sitl = Sitl(SitlConfig(in_flight=True, seed=1000001, listen_host="127.0.0.1", listen_port=0,
                           targets=(("127.0.0.1", free_udp_port()),), camera_targets=(("127.0.0.1", free_udp_port()),)))
    try:
        ap = sitl.autopilot
        ap.commander.mode = Mode.OFFBOARD
        assert ap.on_setpoint(Setpoint(sitl.clock.now_s(), "heading", velocity=(1.0, 0.0), climb_m_s=0.0,
                                       yaw_rate_rad_s=0.4))
        for _ in range(240):  # a second of the run, then the next forest
            sitl.step()
        sitl.next_episode(1000002, None)
        ap = sitl.autopilot
        assert sitl.clock.now_s() == 0.0 and ap.mode is Mode.OFFBOARD and ap.armed
        assert ap.setpoint.yaw_rate_rad_s == pytest.approx(0.4) and ap.setpoint.t_s == 0.0
        for _ in range(24):
            sitl.step()
        assert ap.mode is Mode.OFFBOARD and ap.commander.offboard_live()
    finally:
        sitl.close()
