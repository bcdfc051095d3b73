"""Lockstep full-stack flights (``sitl --lockstep --in-flight`` + ``fly``, two processes over
real MAVLink and the frame stream): the env's episode tick for tick, whatever the load.

The vehicle holds simulated time at each frame until the runner's setpoint stamped with that
frame's capture time is in, and its frames, collision rule and log fall on the env's ticks;
so the same frames reach the same network and each setpoint acts on the physics tick the
env's action does. These tests assert equality, not statistics.
"""
import json
import math
import signal
import subprocess
import sys
import time

import pytest

from deepflight.harness.sitl_eval import episode_result, fly_episode, scene_for_seed
from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.sim.config import FORESTS, EnvConfig
from sitl_helpers import Client, free_udp_port

SHORT_S = 30.0  # episodes cut at 30 s (300 env steps) keep the suite short
# evaluation forests 1000031 (the shipped model's crash after 21.7 s) and 1000032 (96.9 s without one)
SEEDS = (1000031, 1000032)


def _env_and_stack(model, seeds, forest, workdir, max_s=SHORT_S):
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=FORESTS[forest], max_steps=int(round(max_s * 10)))
    in_process = evaluate(lambda: make_policy(str(model)), len(seeds), seeds[0], config, progress=False)
    env = ForestEnv(config)
    stack = []
    for seed in seeds:
        scene_forest, start = scene_for_seed(env, seed)
        run = fly_episode(str(model), scene_forest, start, str(workdir / str(seed)), max_s=max_s,
                          lockstep=(seed, forest))
        assert run.ended in ("collision", "time limit"), (run.ended, (workdir / str(seed) / "vehicle.err").read_text())
        stack.append((run, episode_result(seed, run, scene_forest, config, max_s=max_s)))
    env.close()
    return in_process, stack


def _fields(r):
    return (r.seed, r.steps, r.crashed, r.obstacles_encountered, r.distance_m, r.episode_return)


@pytest.mark.slow
def test_lockstep_full_stack_flights_are_the_env_episodes_exactly(shipped_model, tmp_path):
    in_process, stack = _env_and_stack(shipped_model, list(SEEDS), "paper", tmp_path)
    assert [r.seed for r in in_process] == list(SEEDS)
    for env_r, (run, sitl_r) in zip(in_process, stack):
        # the same crash, encounters, steps, and distance and return to the last bit
        assert _fields(sitl_r) == _fields(env_r)
    assert in_process[0].crashed and not in_process[1].crashed  # both endings are covered
    for run, _ in stack:  # the vehicle, lingering after the episode, acknowledged the runner's hold on its way out
        events = [r["text"] for r in map(json.loads, open(run.runner_log)) if r["type"] == "event"]
        assert "commanded hold (AUTO.LOITER): accepted" in events, events
    # and the vehicle's pose at every step is the env's
    from deepflight.sim.env import ForestEnv

    env = ForestEnv(EnvConfig(forest=FORESTS["paper"]))
    policy = make_policy(str(shipped_model))
    obs, _ = env.reset(seed=SEEDS[0])
    policy.reset(SEEDS[0])
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        done = term or trunc
    env.close()
    states = [json.loads(line) for line in open(stack[0][0].vehicle_log)]
    states = [r for r in states if r["type"] == "state"]
    poses = [(r["pose"]["x"], r["pose"]["y"], r["pose"]["yaw"]) for r in states]
    assert poses[:len(env.trajectory)] == env.trajectory


def _without_wall_clock(path):
    out = []
    for line in open(path):
        r = json.loads(line)
        r.pop("wall_s", None)
        out.append(r)
    return out


def _decisions(path):
    return [(r["frame_t_s"], r["action"]) for r in map(json.loads, open(path)) if r["type"] == "decision"]


@pytest.mark.slow
def test_a_lockstep_episode_repeats_exactly_beside_a_cpu_hungry_process(shipped_model, tmp_path):
    seed = SEEDS[0]
    config = EnvConfig(forest=FORESTS["paper"])
    from deepflight.sim.env import ForestEnv

    env = ForestEnv(config)
    forest, start = scene_for_seed(env, seed)
    env.close()
    quiet = fly_episode(str(shipped_model), forest, start, str(tmp_path / "quiet"), max_s=SHORT_S,
                        lockstep=(seed, "paper"))
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = fly_episode(str(shipped_model), forest, start, str(tmp_path / "loaded"), max_s=SHORT_S,
                             lockstep=(seed, "paper"))
    finally:
        hog.kill()
        hog.wait()
    assert quiet.ended == loaded.ended == "collision"
    a, b = _without_wall_clock(quiet.vehicle_log), _without_wall_clock(loaded.vehicle_log)
    assert len(a) > 190 and a == b  # every record: scene, commands, states, setpoints, the collision
    assert _decisions(quiet.runner_log) == _decisions(loaded.runner_log)
    decisions = _decisions(quiet.runner_log)
    # one per env step on frames 0.0 ... 21.6 s, and one on the crash's frame (21.7 s) that no tick used
    assert len(decisions) == 218 and decisions[-1][0] == pytest.approx(21.7)


def test_time_stands_until_the_runner_answers_and_silence_is_a_clear_error(tmp_path):
    port, gcs = free_udp_port(), free_udp_port()
    log = tmp_path / "vehicle.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "sitl", "--seed", "5", "--lockstep", "--in-flight",
                             "--lockstep-timeout", "3", "--listen", "127.0.0.1:%d" % port,
                             "--target", "127.0.0.1:%d" % gcs, "--camera-target", "127.0.0.1:%d" % free_udp_port(),
                             "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)  # a ground station that comes up late, after the first heartbeat went out
        client = Client(gcs, port)
        hb = client.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert hb is not None and hb.base_mode & 128  # repeated while time stands; armed, in flight
        stamps = set()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            m = client.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None:
                stamps.add(m.time_boot_ms)
                assert m.vx ** 2 + m.vy ** 2 == pytest.approx(1.0, abs=1e-6)  # spawned at 1.0 m/s
        assert stamps == {0}  # no runner has answered frame 0: simulated time has not moved
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert "lockstep: no setpoint stamped with the frame of t = 0.000 s within 3 s" in err
    records = [json.loads(line) for line in open(log)]
    timeout = [r for r in records if r["type"] == "lockstep_timeout"]
    assert len(timeout) == 1 and timeout[0]["t_s"] == 0.0 and timeout[0]["waited_wall_s"] > 3.0
    assert not [r for r in records if r["type"] == "state"]  # it never flew a tick


def test_lockstep_needs_one_frame_per_policy_decision():
    from deepflight.autopilot_bridge.sitl import SitlConfig

    with pytest.raises(ValueError, match="camera rate must be the policy rate, 10 Hz"):
        SitlConfig(lockstep=True, camera_rate_hz=30.0)
    assert SitlConfig(lockstep=True, camera_rate_hz=10.0).lockstep


def test_episode_identity_counts_equal_episodes_and_finds_the_first_differing_step():
    from deepflight.harness.sitl_eval import episode_identity, format_identity
    from deepflight.policy.evaluate import EpisodeResult

    def ep(seed, path, crashed=False, enc=1):
        r = EpisodeResult(seed, len(path) - 1, float(sum(math.dist(p, q) for p, q in zip(path, path[1:]))), crashed,
                          enc, 0.0)
        r.path = path
        return r

    line = [(0.0, 0.1 * k) for k in range(11)]
    bent = line[:6] + [(0.004, 0.1 * k) for k in range(6, 11)]  # 4 mm aside from step 6: within 1 cm
    off = line[:3] + [(0.5, 0.1 * k) for k in range(3, 11)]
    rec = episode_identity([ep(1, line), ep(2, bent), ep(3, off), ep(4, line, crashed=True)],
                           [ep(1, line), ep(2, line), ep(3, line), ep(4, line)])
    assert (rec["episodes"], rec["identical"], rec["bit_exact_paths"]) == (4, 2, 2)
    assert [(d["seed"], d["first_differing_step"]) for d in rec["differing"]] == [(3, 3), (4, 11)]
    assert rec["differing"][0]["gap_m_there"] == pytest.approx(0.5)
    text = format_identity(rec)
    assert "2 of 4 episodes identical" in text and "seed 3 differs first at step 3 (0.5 m apart)" in text


@pytest.mark.slow
def test_sitl_eval_lockstep_compare_counts_identical_episodes(shipped_model, tmp_path):
    from runner_helpers import ROOT

    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "sitl-eval", "--model", str(shipped_model),
                          "--lockstep", "--compare", "--episodes", "1", "--seed", "1000015",  # a crash after 44 steps
                          "--json", str(tmp_path / "out.json"), "--workdir", str(tmp_path / "logs")],
                         capture_output=True, text=True, timeout=300, cwd=str(ROOT))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "lockstep: 1 of 1 episodes identical to the in-process evaluation" in res.stdout
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["lockstep"]["identical"] == 1 and out["full_stack"]["lockstep"] is True
    bad = subprocess.run([sys.executable, "-m", "deepflight.cli", "sitl-eval", "--lockstep", "--speed", "2"],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert bad.returncode == 2 and "--speed has no meaning with --lockstep" in bad.stderr


def test_the_first_setpoint_stamped_with_the_held_frame_is_its_answer():
    # A runner starved of CPU may decide on frame k and, before the vehicle has read that, go
    # to hover (its frame went stale on the wall clock) and stream the hover with frame k's
    # stamp. The decision is the answer: it flies step k; the hover waits for the next frame.
    from pymavlink import mavutil

    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.link.offboard import VELOCITY_YAW_RATE_MASK

    sitl = Sitl(SitlConfig(autopilot="ardupilot", lockstep=True, in_flight=True, camera_rate_hz=10.0, seed=5,
                           listen_host="127.0.0.1", listen_port=0, targets=(("127.0.0.1", free_udp_port()),),
                           camera_targets=(("127.0.0.1", free_udp_port()),)))
    try:
        yaw0 = sitl.state.yaw
        out = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % sitl.port, source_system=255, source_component=190)
        for forward, rate_frd in ((1.0, -0.4), (0.0, 0.0)):  # the decision (0.4 rad/s left), then a hover
            out.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_BODY_NED,
                                                       VELOCITY_YAW_RATE_MASK, 0, 0, 0, forward, 0, 0, 0, 0, 0, 0,
                                                       rate_frd)
        time.sleep(0.2)  # both wait in the vehicle's socket before it reads either
        sitl.run(duration_s=0.1)  # frame 0 answered, then its step: 24 ticks
        s = sitl.state
        assert s.t_s == pytest.approx(0.1)
        assert s.forward_speed_m_s == pytest.approx(1.0, abs=0.01) and s.yaw - yaw0 > 0.02  # the decision flew
        out.close()
    finally:
        sitl.close()


def test_a_setpoint_stamped_earlier_than_one_taken_is_dropped_and_counted():
    # A duplicated or overtaken setpoint (issue 30) must never fly a stale command: the vehicle
    # takes a sender's setpoints in stamp order; the same stamp (the stream's repeat) is taken,
    # a stamp far behind is a new clock (a restarted runner) and is taken too.
    from pymavlink import mavutil

    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.link.offboard import VELOCITY_YAW_RATE_MASK

    sitl = Sitl(SitlConfig(autopilot="ardupilot", in_flight=True, camera_rate_hz=0.0, seed=5, speed=0,
                           listen_host="127.0.0.1", listen_port=0, targets=(("127.0.0.1", free_udp_port()),)))
    out = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % sitl.port, source_system=1, source_component=191)
    try:
        def send(stamp_ms, forward):
            out.mav.set_position_target_local_ned_send(stamp_ms, 1, 1, mavutil.mavlink.MAV_FRAME_BODY_NED,
                                                       VELOCITY_YAW_RATE_MASK, 0, 0, 0, forward, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)
            sitl.poll(0.05)
            return sitl.autopilot.setpoint.velocity[0]

        assert send(10_000, 0.7) == pytest.approx(0.7)
        assert send(9_900, 0.2) == pytest.approx(0.7)  # overtaken: dropped
        assert sitl.protocol.counters.stale_setpoints == 1
        assert send(10_000, 0.7) == pytest.approx(0.7) and sitl.protocol.counters.stale_setpoints == 1  # a repeat
        assert send(10_100, 0.5) == pytest.approx(0.5)
        assert send(3_000, 0.3) == pytest.approx(0.3)  # 7 s behind: a new clock, taken
        assert send(0xFFFFFFFF - 100, 0.4) == pytest.approx(0.4)  # far behind modulo 2**32: new clock
        assert send(50, 0.6) == pytest.approx(0.6)  # the stamp wrapped: newer, taken
        assert send(0xFFFFFFFF - 50, 0.1) == pytest.approx(0.6) and sitl.protocol.counters.stale_setpoints == 2
        for i in range(8):  # a sender whose clock moved back by less than the window: the 10th stale in a row is taken
            assert send(0xFFFFFFFF - 300, 0.2) == pytest.approx(0.6)
        assert send(0xFFFFFFFF - 300, 0.2) == pytest.approx(0.2) and sitl.protocol.counters.stale_setpoints == 10
    finally:
        out.close()
        sitl.close()


@pytest.mark.slow
def test_duplication_and_reordering_on_the_link_change_nothing_in_lockstep(shipped_model, tmp_path):
    from deepflight.harness.relay import Impairment
    from deepflight.sim.env import ForestEnv

    seed, max_s = SEEDS[1], 6.0
    env = ForestEnv(EnvConfig(forest=FORESTS["paper"]))
    forest, start = scene_for_seed(env, seed)
    env.close()
    both = Impairment(duplicate=0.3, reorder=0.3, reorder_s=0.03, delay_s=0.005, jitter_s=0.005)
    runs = [fly_episode(str(shipped_model), forest, start, str(tmp_path / name), max_s=max_s,
                        lockstep=(seed, "paper"), link_relay=relay)
            for name, relay in (("clean", None), ("relayed", dict(forward=both, back=both, seed=30)))]
    assert [r.ended for r in runs] == ["time limit"] * 2, (tmp_path / "relayed" / "vehicle.err").read_text()
    clean, relayed = (_without_wall_clock(r.vehicle_log) for r in runs)
    stale = [r for r in relayed if r["type"] == "stale_setpoint"]
    assert stale  # overtaken setpoints reached the vehicle, and it dropped them
    keep = ("scene", "state", "collision", "command")
    assert [r for r in relayed if r["type"] in keep] == [r for r in clean if r["type"] in keep]
    # the runner's decisions on the episode's frames; the frame at max_s ends it, and whether the
    # runner answers it before it is stopped is the wall clock's business, not the episode's
    steps = [[d for d in _decisions(r.runner_log) if d[0] < max_s - 1e-6] for r in runs]
    assert steps[0] == steps[1] and len(steps[0]) == int(round(max_s * 10))


def test_with_nobody_in_control_a_lockstep_vehicle_runs_in_real_time():
    # On the ground (no --in-flight) there is no runner to wait for: time runs as for a pilot
    # about to arm, not unpaced (which would flood a client with 50 Hz streams at 1000x).
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "sitl", "--lockstep", "--duration", "2",
                          "--listen", "127.0.0.1:%d" % free_udp_port(), "--target", "127.0.0.1:%d" % free_udp_port(),
                          "--camera-target", "127.0.0.1:%d" % free_udp_port()],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "2.0 s simulated in" in res.stderr
    held = float(res.stderr.split("2.0 s simulated in")[1].split("s")[0])
    assert 1.8 <= held <= 3.0 and time.monotonic() - t0 >= 1.8


@pytest.mark.slow
def test_an_episode_whose_port_is_taken_starts_again_on_other_ports(shipped_model, tmp_path, monkeypatch):
    """A port picked free can be bound by another socket before the vehicle binds it; the
    vehicle then cannot start, and the episode starts again on fresh ports."""
    import socket

    from deepflight.harness import sitl_eval
    from deepflight.sim.env import ForestEnv

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    real, calls = sitl_eval.free_udp_ports, []

    def ports(n):  # the first episode start gets the taken port as the vehicle's listen port
        calls.append(n)
        fresh = real(n)
        return [taken.getsockname()[1]] + [p for p in fresh if p != taken.getsockname()[1]][:n - 1] \
            if len(calls) == 1 else fresh

    monkeypatch.setattr(sitl_eval, "free_udp_ports", ports)
    seed, config = SEEDS[1], EnvConfig(forest=FORESTS["paper"], max_steps=30)
    env = ForestEnv(config)
    forest, start = scene_for_seed(env, seed)
    env.close()
    said = []
    try:
        run = fly_episode(str(shipped_model), forest, start, str(tmp_path / "ep"), max_s=3.0,
                          lockstep=(seed, "paper"), say=said.append)
    finally:
        taken.close()
    assert len(calls) == 2 and run.ended == "time limit", (calls, run.ended)
    assert any("starting again on other ports" in m for m in said)
    assert episode_result(seed, run, forest, config, max_s=3.0).steps == 30


def test_a_run_that_ended_answers_the_link_until_stopped_and_logs_nothing_more(tmp_path):
    # --linger: the run ends by itself (here --duration), its log is closed, and the vehicle goes
    # on answering with time stopped, so a runner's hold on its way out is acknowledged at once.
    from pymavlink.dialects.v20 import common as M

    port, gcs = free_udp_port(), free_udp_port()
    log = tmp_path / "vehicle.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "sitl", "--seed", "5", "--speed", "0",
                             "--camera-rate", "0", "--duration", "0.5", "--linger", "30",
                             "--listen", "127.0.0.1:%d" % port, "--target", "127.0.0.1:%d" % gcs, "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = Client(gcs, port)
        ended = client.recv("STATUSTEXT", 20.0, cond=lambda m: m.text.startswith("run ended"))
        assert ended is not None and ended.text == "run ended: 0.5 s flown"
        records = log.read_text().splitlines()
        assert json.loads(records[-1])["type"] == "state" and json.loads(records[-1])["t_s"] <= 0.5 + 1e-9
        ack = client.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)  # PX4 AUTO.LOITER, as the runner's hold asks
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        beat = client.recv("HEARTBEAT", 2.0)
        assert beat is not None  # heartbeats go on
        assert proc.poll() is None  # lingering, well inside its 30 s
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert log.read_text().splitlines() == records  # nothing logged after the run's end: not the command


@pytest.mark.slow
def test_a_lockstep_flight_in_unseen_looks_sees_the_envs_frames_and_flies_its_episode(shipped_model, tmp_path):
    """The vehicle draws the look of the seed as the env does (textures, light, shadows and the
    camera's noise, blur, JPEG, tilt, latency and drops): the runner's recorded frames are the
    env's observations pixel for pixel, and the episode is the env's."""
    import numpy as np

    from deepflight.onboard.frame_record import read_frames
    from deepflight.sim.env import ForestEnv

    seed, max_s = 1000003, 12.0
    config = EnvConfig(forest=FORESTS["paper"], max_steps=int(round(max_s * 10)), looks="unseen")
    policy = make_policy(str(shipped_model))
    env = ForestEnv(config)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    frames = [obs[-1]]
    while True:
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        frames.append(obs[-1])
        if term or trunc:
            break
    env_r = evaluate(lambda: make_policy(str(shipped_model)), 1, seed, config, progress=False)[0]
    scene_forest, start = scene_for_seed(env, seed)
    look = env.look
    env.close()
    assert look.name == "unseen" and look.camera.noise_sigma > 0 and look.camera.jpeg_quality > 0
    run = fly_episode(str(shipped_model), scene_forest, start, str(tmp_path / "ep"), max_s=max_s,
                      lockstep=(seed, "paper"), looks=("unseen", seed), record_frames=str(tmp_path / "frames"))
    assert run.ended in ("collision", "time limit"), (run.ended, (tmp_path / "ep" / "vehicle.err").read_text())
    sitl_r = episode_result(seed, run, scene_forest, config, max_s=max_s)
    assert _fields(sitl_r) == _fields(env_r)
    assert sitl_r.look == env_r.look == look.to_json()  # recorded from the run log's scene record
    seen = read_frames(str(tmp_path / "frames"))
    assert len(seen) >= env_r.steps
    # the decision at step k saw the env's frame k (the last frame of its stack)
    for k in range(env_r.steps):
        assert np.array_equal(seen[k], frames[k]), k
