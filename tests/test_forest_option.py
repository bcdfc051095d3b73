"""``--forest paper|dense`` on every command that builds a world (SPEC §1)."""
import json
import subprocess
import sys

import pytest

from deepflight.cli import main

COMMANDS = ["eval", "train", "sitl", "sitl-eval", "demo", "crashes"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_world_building_command_takes_forest_and_refuses_an_unknown_name(command, tmp_path):
    extra = ["--out", str(tmp_path / "run")] if command == "train" else []
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", command, *extra, "--forest", "jungle"],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert res.returncode == 2
    assert "unknown forest 'jungle': choose one of paper, dense" in res.stderr
    assert not (tmp_path / "run").exists()
    helped = subprocess.run([sys.executable, "-m", "deepflight.cli", command, "--help"], capture_output=True,
                            text=True, timeout=60)
    assert "--forest" in helped.stdout


def test_eval_json_records_the_forest_and_defaults_to_paper(tmp_path):
    out = {}
    for name in (None, "dense"):
        path = tmp_path / f"{name}.json"
        argv = ["eval", "--episodes", "2", "--json", str(path), "--no-progress"] + (["--forest", name] if name else [])
        assert main(argv) == 0
        out[name] = json.loads(path.read_text())
    assert out[None]["forest"] == "paper" and out[None]["layout"] == "grid"
    assert out["dense"]["forest"] == "dense" and out["dense"]["density_per_m2"] == 0.066
    assert out[None]["episodes_detail"] != out["dense"]["episodes_detail"]


def test_train_checkpoint_and_log_record_the_forests(tmp_path):
    import torch

    run = tmp_path / "run"
    assert main(["train", "--out", str(run), "--steps", "60", "--envs", "2", "--forest", "paper", "dense",
                 "--set", "learning_starts=30", "--set", "buffer_size=500", "--set", "eval_episodes=1",
                 "--set", "eval_every=60", "--set", "checkpoint_every=60", "--no-progress"]) == 0
    st = torch.load(run / "checkpoint.pt", weights_only=False)
    assert st["config"]["forests"] == "paper,dense"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert sorted(r["forest"] for r in rows if r["kind"] == "validation") == ["dense", "paper"]
    assert (run / "snapshots" / "step_60.pt").exists()
