"""deepflight sweep on Ray Tune, on a real local Ray: the shipped example sweep, early stopping,
an interrupted sweep resumed exactly, and bad sweep files."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from deepflight.cli import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "sweeps" / "example.yaml"

TINY = """preset: fast
forest: [paper]
steps: 200
episode_steps: 60
set: {learning_starts: 100, buffer_size: 2000, eval_every: 100, eval_episodes: 2, checkpoint_every: 100,
      batch_size: 8, log_every: 50}
seeds: [0, 1]
concurrent: 2
"""


def _trials(out):
    return json.loads((out / "sweep.json").read_text())["trials"]


def test_the_example_sweep_runs_ranks_its_trials_and_stops_some_early(ray_local, tmp_path, capsys):
    out = tmp_path / "example"
    t0 = time.monotonic()
    assert main(["sweep", str(EXAMPLE), "--out", str(out)]) == 0
    took = time.monotonic() - t0
    text = capsys.readouterr().out
    trials = _trials(out)
    assert len(trials) == 4  # two learning rates x two seeds
    points = {(t["point"]["learning_rate"], t["point"]["seed"]) for t in trials}
    assert points == {(2.5e-4, 0), (2.5e-4, 1), (1e-3, 0), (1e-3, 1)}
    best = [(t["best"]["avoidance"], t["best"]["distance_m"]) for t in trials]
    assert best == sorted(best, reverse=True) and [t["rank"] for t in trials] == [1, 2, 3, 4]
    for t in trials:
        run = Path(t["run_dir"])
        assert (run / "checkpoint.pt").is_file() and (run / "best.pt").is_file() and (run / "replay.npz").is_file()
        steps = [v["step"] for v in t["validations"]]
        assert steps == list(range(200, t["steps"] + 1, 200))  # validated every 200 steps, as far as it went
        assert t["ended"] == ("done" if t["steps"] == 400 else "stopped early")
    # stdout is the ranking and nothing else (Tune's banner went to OUT/tune.log)
    lines = text.strip().splitlines()
    assert lines[0].split()[:3] == ["rank", "trial", "settings"] and len(lines) == 2 + 4 + 1
    assert "Configuration for experiment" in (out / "tune.log").read_text()
    assert took < 600  # the example's promise on a 2-core machine


def test_trials_stop_early_on_validation_avoidance(ray_local, tmp_path, capsys):
    spec = tmp_path / "stop.yaml"
    # any avoidance reaches 0: the rule stops the trial at its first validation from grace_steps on
    spec.write_text(TINY.replace("seeds: [0, 1]", "seeds: [0]")
                    + "early_stop: {scheduler: none, grace_steps: 100, target_avoidance: 0.0}\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "s")]) == 0
    (t,) = _trials(tmp_path / "s")
    assert t["ended"] == "stopped early" and t["steps"] == 100 and [v["step"] for v in t["validations"]] == [100]
    assert json.loads((tmp_path / "s" / "sweep.json").read_text())["finished"]
    assert "stopped early" in capsys.readouterr().out


def test_an_interrupted_sweep_resumes_exactly_where_its_trials_stopped(ray_local, tmp_path, capsys):
    from deepflight.policy.train import Trainer
    from deepflight.scale.sweep import load_spec

    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY + "early_stop: {scheduler: none}\n")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "sweep", str(spec), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(tmp_path))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # interrupt it once a trial has validated at 100 steps
            metrics = list(out.glob("trials/*/metrics.jsonl"))
            if metrics and any('"kind": "validation"' in m.read_text() for m in metrics):
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "resumes" in err and "Traceback" not in err
    first = json.loads((out / "sweep.json").read_text())
    # a trial may reach its 200 steps ("done") while the interrupt is on its way on a loaded
    # machine; the interrupted ones stopped short of them and are resumed below
    interrupted = {t["trial_id"] for t in first["trials"] if t["ended"] == "interrupted"}
    assert not first["finished"] and interrupted
    assert main(["sweep", str(spec), "--out", str(out)]) == 0  # the same command resumes it
    resumed = json.loads((out / "sweep.json").read_text())
    assert resumed["finished"] and len(resumed["trials"]) == 2
    assert all(t["ended"] == "done" and t["steps"] == 200 for t in resumed["trials"])
    # an interrupted trial went on from its checkpoint: every validation, and the run an
    # uninterrupted `train` makes with the same settings, to the last weight
    assert all([v["step"] for v in t["validations"]] == [100, 200] for t in resumed["trials"])
    t = next(t for t in resumed["trials"] if t["trial_id"] in interrupted)
    sweep = load_spec(str(spec))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the trials ran (two threads are ten times slower on a shared 2-core box)
    plain = Trainer(sweep.train_config(t["point"]), str(tmp_path / "plain"), env_config=sweep.env_config(),
                    progress=False)
    try:
        plain.train()
    finally:
        plain.close()
        torch.set_num_threads(threads)
    swept = torch.load(Path(t["run_dir"]) / "checkpoint.pt", weights_only=False)
    assert swept["step"] == plain.step == 200 and swept["updates"] == plain.updates
    assert all(torch.equal(swept["model"][k], v) for k, v in plain.q.state_dict().items())
    with np.load(Path(t["run_dir"]) / "replay.npz") as z:
        assert np.array_equal(z["frames"], plain.memory.frames)


@pytest.mark.parametrize("text, match", [
    ("preset: fast\n", "needs steps"),
    ("steps: 100\nspace: {warp: [1, 2]}\n", "warp: not a training setting"),
    ("steps: 100\nspace: {learning_rate: {loguniform: [1e-4, 1e-3]}}\n", "needs search: random"),
    ("steps: 100\nset: {eval_every: 100, eval_episodes: 0}\n", "eval_episodes >= 1"),
    ("steps: 100\nset: {seed: 3}\n", "use seeds"),
    ("steps: 100\nspace: {n_step: [1, 99]}\nset: {eval_every: 100}\n", "n_step=99"),
    ("steps: 100\nbogus: 1\n", "unknown setting 'bogus'"),
    ("[1, 2\n", "not YAML"),
])
def test_bad_sweep_files_are_one_clear_error(text, match, tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match in err and err.startswith(f"deepflight sweep: error: {spec}") and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()  # refused before Ray started or anything was written
