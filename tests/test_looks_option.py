"""``--looks plain|randomized|unseen`` on every command that builds a world (SPEC §1, issue 26)."""
import json
import subprocess
import sys

import pytest

from deepflight.cli import main

COMMANDS = ["eval", "train", "sitl", "sitl-eval", "demo", "crashes"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_world_building_command_takes_looks_and_refuses_an_unknown_one(command, tmp_path):
    extra = ["--out", str(tmp_path / "run")] if command == "train" else []
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", command, *extra, "--looks", "glossy"],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert res.returncode == 2 and "invalid choice: 'glossy'" in res.stderr
    assert not (tmp_path / "run").exists()


def test_training_refuses_the_held_out_looks(tmp_path):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "train", "--out", str(tmp_path / "run"),
                          "--looks", "unseen"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "argument --looks: invalid choice: 'unseen'" in res.stderr
    assert not (tmp_path / "run").exists()


def test_eval_json_records_the_looks_and_each_episodes_drawn_look(tmp_path):
    out = {}
    for looks in (None, "unseen"):
        path = tmp_path / f"{looks}.json"
        argv = ["eval", "--episodes", "2", "--json", str(path), "--no-progress"] + (["--looks", looks] if looks else [])
        assert main(argv) == 0
        out[looks] = json.loads(path.read_text())
    assert out[None]["looks"] == "plain" and all(e["look"] is None for e in out[None]["episodes_detail"])
    unseen = out["unseen"]["episodes_detail"]
    assert out["unseen"]["looks"] == "unseen" and [e["look"]["seed"] for e in unseen] == [1000000, 1000001]
    assert all(e["look"]["name"] == "unseen" and e["look"]["camera"]["auto_exposure"] for e in unseen)


def test_train_checkpoint_records_the_looks(tmp_path):
    import torch

    run = tmp_path / "run"
    assert main(["train", "--out", str(run), "--steps", "40", "--looks", "randomized", "--set", "plain_share=0.5",
                 "--set", "learning_starts=20", "--set", "buffer_size=500", "--set", "eval_episodes=1",
                 "--set", "eval_every=40", "--set", "checkpoint_every=40", "--set", "episode_steps=20",
                 "--no-progress"]) == 0
    cfg = torch.load(run / "checkpoint.pt", weights_only=False)["config"]
    assert (cfg["looks"], cfg["plain_share"]) == ("randomized", 0.5)
