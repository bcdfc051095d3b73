"""eval and sitl-eval on a real local Ray (one per module: the ``ray_local`` fixture), each
against its local counterpart, and the faults: a worker killed mid-episode.

Kept small for a 2-core machine shared with other work: a handful of episodes, cut short
through ``EnvConfig(max_steps=...)`` where the call allows it; lockstep full-stack episodes
(deterministic) for exact comparisons, real-time ones asserted only on what real time promises.
"""
import functools
import json
import os
import signal
import threading
import time

import pytest

from deepflight.cli import main
from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.sim.config import EnvConfig

pytestmark = pytest.mark.usefixtures("ray_local")

SHORT_PAIR = 1000090  # evaluation forests 1 000 090 and 1 000 091: the shipped model crashes after 106 and 55 steps


def _fields(r):
    return (r.seed, r.steps, r.distance_m, r.crashed, r.obstacles_encountered, r.episode_return)


def test_eval_on_ray_gives_the_in_process_episodes_whatever_the_workers(tmp_path, capsys):
    argv = ["eval", "--policy", "straight", "random", "--episodes", "4", "--seed", "5"]
    assert main(argv + ["--json", str(tmp_path / "local.json"), "--no-progress"]) == 0
    local_out = capsys.readouterr().out
    outs = {}
    for workers in ("1", "2"):
        path = tmp_path / f"ray{workers}.json"
        assert main(argv + ["--json", str(path), "--ray", "--workers", workers]) == 0  # with the progress bar
        captured = capsys.readouterr()
        outs[workers] = captured.out
        assert "4/4 [" in captured.err and "ep/s" in captured.err  # the bar counted the episodes
        local, on_ray = json.loads((tmp_path / "local.json").read_text()), json.loads(path.read_text())
        for a, b in zip(local, on_ray):
            assert a["episodes_detail"] == b["episodes_detail"] and a["policy"] == b["policy"]
    # the same table, and nothing of Ray's in it
    for workers, out in outs.items():
        assert out.replace(f"ray{workers}.json", "local.json") == local_out


def test_a_model_file_travels_to_the_workers(models, tmp_path):
    from deepflight.scale.eval import ShippedPolicy, evaluate as on_ray

    config = EnvConfig(max_steps=40)
    model = str(models / "dqn.ts")
    here = evaluate(functools.partial(make_policy, model), 3, 1000000, config, progress=False, keep_paths=1)
    there = on_ray(ShippedPolicy(model), 3, 1000000, config, workers=2, progress=False, keep_paths=1)
    assert [_fields(r) for r in there] == [_fields(r) for r in here]
    assert there[0].path == here[0].path and there[0].cylinders == here[0].cylinders and not there[1].path


def _ours(pid):
    """Whether process ``pid`` descends from this test process (our Ray's worker, no one else's)."""
    while pid > 1:
        if pid == os.getpid():
            return True
        try:
            with open(f"/proc/{pid}/stat") as f:
                pid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            return False
    return False


def _running(title):
    """PIDs of our Ray workers now executing a task of that name (Ray titles them ``ray::NAME``)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if f.read().split(b"\0")[0] == b"ray::" + title.encode() and _ours(int(entry)):
                        out.append(int(entry))
            except OSError:
                pass
    return out


def test_a_worker_killed_mid_episode_is_retried_and_the_results_stay_complete_and_identical():
    from deepflight.scale.eval import ShippedPolicy, evaluate as on_ray

    config = EnvConfig(max_steps=300)  # the planner flies them all to the end: about 1 s each
    here = evaluate(functools.partial(make_policy, "expert"), 4, 1000000, config, progress=False)
    killed = []

    def kill_one():
        deadline = time.monotonic() + 60
        seen = {}
        while not killed and time.monotonic() < deadline:
            now = time.monotonic()
            for pid in _running("_episode"):
                if now - seen.setdefault(pid, now) > 0.3:  # well into an episode
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    break
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one)
    killer.start()
    there = on_ray(ShippedPolicy("expert"), 4, 1000000, config, workers=2, progress=False)
    killer.join()
    assert killed, "no episode was running long enough to be killed"
    assert not os.path.exists(f"/proc/{killed[0]}")
    assert [_fields(r) for r in there] == [_fields(r) for r in here]


def test_sitl_eval_on_ray_flies_lockstep_pairs_in_parallel_with_the_local_results(shipped_model, tmp_path, capsys):
    argv = ["sitl-eval", "--model", str(shipped_model), "--episodes", "2", "--seed", str(SHORT_PAIR), "--lockstep"]
    assert main(argv + ["--json", str(tmp_path / "local.json"), "--workdir", str(tmp_path / "local")]) == 0
    local_out = capsys.readouterr().out
    t0 = time.monotonic()
    assert main(argv + ["--json", str(tmp_path / "ray.json"), "--workdir", str(tmp_path / "ray"),
                        "--ray", "--parallel", "2"]) == 0
    elapsed = time.monotonic() - t0
    captured = capsys.readouterr()
    local, on_ray = json.loads((tmp_path / "local.json").read_text()), json.loads((tmp_path / "ray.json").read_text())
    assert on_ray["episodes_detail"] == local["episodes_detail"] and len(local["episodes_detail"]) == 2
    assert captured.out.replace("ray.json", "local.json") == local_out  # the same table
    assert on_ray["full_stack"]["parallel"] == 2 and on_ray["full_stack"]["ray"] == "local"
    # both pairs flew at once: the command took less than the two episodes' wall times added up
    assert elapsed < on_ray["full_stack"]["wall_s"], (elapsed, on_ray["full_stack"]["wall_s"])
    for i in range(2):
        assert (tmp_path / "ray" / f"ep{i:04d}" / "vehicle.jsonl").stat().st_size > 0


def test_real_time_pairs_on_ray_each_fly_on_their_own_ports(shipped_model, tmp_path):
    # Real time is not repeatable: asserted is that both episodes flew to their end, each its own pair.
    from deepflight.scale.sitl import fly_on_ray

    outcomes = list(fly_on_ray(2, 1000000, str(tmp_path), str(shipped_model), parallel=2, env_config=EnvConfig(),
                               speed=3.0, max_s=6.0))
    assert sorted(o.index for o in outcomes) == [0, 1]
    ports = []
    for o in outcomes:
        assert o.error is None and o.ended in ("time limit", "collision"), (o.ended, o.error)
        assert o.result.seed == 1000000 + o.index and o.result.steps >= 1
        start = json.loads(open(os.path.join(o.workdir, "runner.jsonl")).readline())
        ports += [start["link"], start["camera"]]
    assert len(set(ports)) == 4  # a MAVLink port and a frame port of its own for each runner
