import json
import subprocess
import sys

import pytest

from deepflight.cli import main


def test_eval_end_to_end_writes_table_json_and_plots(tmp_path, capsys):
    out, fig8, fig9 = tmp_path / "e.json", tmp_path / "fig8.png", tmp_path / "fig9.png"
    rc = main(["eval", "--policy", "straight", "random", "--episodes", "3", "--seed", "1000000",
               "--json", str(out), "--plot", str(fig8), "--trajectories", str(fig9),
               "--trajectory-count", "2", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "straight" in text and "random" in text and "93 / 49 / 47 %" in text
    data = json.loads(out.read_text())
    assert [d["policy"] for d in data] == ["straight", "random"]
    s = data[0]
    for key in ("policy", "episodes", "obstacles_encountered", "crashes", "avoidance_rate",
                "mean_distance_m", "collision_free"):
        assert key in s
    assert s["episodes"] == 3 and len(s["episodes_detail"]) == 3
    assert list(s["collision_free"]) == [str(d) for d in range(1, 101)]
    curve = list(s["collision_free"].values())
    assert all(a >= b for a, b in zip(curve, curve[1:])) and curve[0] <= 1.0
    assert s["crashes"] == sum(e["crashed"] for e in s["episodes_detail"])
    assert 0 <= s["avoidance_rate"] <= 1
    assert fig8.stat().st_size > 10_000 and fig9.stat().st_size > 10_000
    assert fig8.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_evaluation(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path in (a, b):
        assert main(["eval", "--episodes", "2", "--seed", "77", "--json", str(path), "--no-progress"]) == 0
    assert json.loads(a.read_text())["episodes_detail"] == json.loads(b.read_text())["episodes_detail"]


@pytest.mark.parametrize("argv, match", [
    (["--policy", "dqn-from-nowhere"], "unknown policy"),
    (["--episodes", "0"], "--episodes"),
    (["--workers", "0"], "--workers"),
    (["--envs-per-worker", "0"], "--envs-per-worker"),
    (["--forest", "dense", "--density", "-1"], "density_per_m2"),
    (["--density", "0.05"], "--forest dense"),
    (["--forest", "jungle"], "choose one of paper, dense"),
])
def test_bad_arguments_give_a_clear_error_and_exit_2(argv, match, tmp_path):
    out = tmp_path / "never.json"
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "eval", *argv, "--json", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert match in res.stderr
    assert not out.exists()


def test_parallel_workers_give_the_same_result_as_one(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["eval", "--episodes", "4", "--seed", "5", "--json", str(a), "--no-progress"]) == 0
    assert main(["eval", "--episodes", "4", "--seed", "5", "--workers", "2", "--json", str(b), "--no-progress"]) == 0
    assert json.loads(a.read_text())["episodes_detail"] == json.loads(b.read_text())["episodes_detail"]


def test_envs_per_worker_gives_the_same_result_as_one(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    model = ["--policy", "models/dqn.ts", "--goal", "12", "--episodes", "3", "--seed", "5", "--no-progress"]
    assert main(["eval", *model, "--json", str(a)]) == 0
    assert main(["eval", *model, "--envs-per-worker", "2", "--json", str(b)]) == 0
    assert json.loads(a.read_text())["episodes_detail"] == json.loads(b.read_text())["episodes_detail"]


def test_calibration_record_matches_the_default_density():
    from importlib.resources import files

    from deepflight.sim.config import DEFAULT_DENSITY_PER_M2

    rec = json.loads(files("deepflight.sim").joinpath("density_calibration.json").read_text())
    assert rec["density_per_m2"] == DEFAULT_DENSITY_PER_M2
    assert rec["episodes"] >= 500 and abs(rec["straight"]["S_12m"] - 0.20) <= 0.05


def test_a_circling_policy_scores_perfect_avoidance_and_its_net_over_path_gives_it_away():
    from deepflight.policy.evaluate import evaluate, format_table, summarize

    class HardLeft:
        name = "circle"

        def reset(self, seed=None):
            pass

        def act(self, obs):
            return 8  # +0.8 rad/s: a 1.25 m circle around the cleared start

    results = evaluate(HardLeft, 2, 1_000_001, progress=False)
    s = summarize("circle", results, 1_000_001)
    assert s["crashes"] == 0 and s["mean_distance_m"] > 99.0
    assert s["net_over_path"] < 0.05
    assert "net/path" in format_table([s])


def _laser_checkpoint(path):
    """A (random) laser network in a checkpoint, as `deepflight train --sensor laser` writes one."""
    import torch

    from deepflight.common.modelfile import model_record
    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.network import make_qnetwork

    torch.manual_seed(0)
    net = make_qnetwork("laser")
    save_checkpoint(str(path), {"model": net.state_dict(), "n_actions": 9, "in_channels": 4, "sensor": "laser",
                                "record": model_record(sensor="laser")})
    return path


def test_eval_feeds_a_model_the_sensor_its_record_names(tmp_path, capsys):
    ckpt, out = _laser_checkpoint(tmp_path / "laser.pt"), tmp_path / "e.json"
    assert main(["eval", "--policy", str(ckpt), "--episodes", "1", "--seed", "1000000", "--json", str(out),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    assert data["sensor"] == "laser" and data["episodes"] == 1
    # one evaluation feeds one sensor: a camera model beside it is refused before any episode
    rc = main(["eval", "--policy", str(ckpt), "models/dqn.ts", "--episodes", "1", "--no-progress"])
    assert rc == 2 and "read different sensors" in capsys.readouterr().err
