import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from deepflight.cli import main
from deepflight.policy.checkpoint import ModelFileError
from deepflight.policy.model_policy import QPolicy, detect_format, load_model
from deepflight.policy.network import QNetwork
from modelfiles import write_checkpoint


@pytest.fixture(scope="module")
def files(exported):
    out, _, net, ckpt = exported
    return {"checkpoint": ckpt, "torchscript": str(out / "dqn.ts"), "int8": str(out / "dqn_int8.ts"),
            "onnx": str(out / "dqn.onnx")}, net


def test_format_is_read_from_the_content_not_the_name(files, tmp_path):
    paths, _ = files
    assert detect_format(paths["checkpoint"]) == "checkpoint"
    assert detect_format(paths["torchscript"]) == detect_format(paths["int8"]) == "torchscript"
    assert detect_format(paths["onnx"]) == "onnx"
    shutil.copy(paths["torchscript"], tmp_path / "model.onnx")
    shutil.copy(paths["onnx"], tmp_path / "model.pt")
    assert QPolicy(str(tmp_path / "model.onnx")).format == "torchscript"
    assert QPolicy(str(tmp_path / "model.pt")).format == "onnx"


def test_each_format_acts_as_the_argmax_of_the_network(files, heldout_frames):
    paths, net = files
    with torch.no_grad():
        expected = net(torch.from_numpy(heldout_frames[:40])).argmax(1).tolist()
    for kind in ("checkpoint", "torchscript", "onnx"):
        policy = QPolicy(paths[kind])
        policy.reset(0)
        assert [policy.act(obs) for obs in heldout_frames[:40]] == expected, kind
    q8 = QPolicy(paths["int8"])
    actions = [q8.act(obs) for obs in heldout_frames[:40]]
    assert np.mean(np.array(actions) == expected) >= 0.8
    with pytest.raises(ValueError, match="uint8"):
        q8.act(heldout_frames[0].astype(np.float32))


def _bad_files(tmp_path, paths):
    ts = open(paths["torchscript"], "rb").read()
    onnx_bytes = open(paths["onnx"], "rb").read()
    (tmp_path / "truncated.ts").write_bytes(ts[: len(ts) // 3])
    (tmp_path / "truncated.onnx").write_bytes(onnx_bytes[: len(onnx_bytes) // 3])
    (tmp_path / "random.onnx").write_bytes(np.random.default_rng(1).bytes(10_000))
    (tmp_path / "empty.ts").write_bytes(b"")
    write_checkpoint(tmp_path / "five.pt", QNetwork(n_actions=5))
    torch.jit.script(QNetwork(n_actions=5)).save(str(tmp_path / "five.ts"))


@pytest.mark.parametrize("name, match", [
    ("missing.ts", "no such model file"),
    ("truncated.ts", "truncated or damaged archive"),
    ("truncated.onnx", "not a checkpoint, TorchScript or ONNX"),
    ("random.onnx", "not a checkpoint, TorchScript or ONNX"),
    ("empty.ts", "empty file"),
    ("five.pt", "the model flies 5 actions"),  # its record (read from n_actions) says so before its output does
    ("five.ts", "expected float32 (1, 9)"),
])
def test_bad_model_files_raise_model_file_error(files, tmp_path, name, match):
    _bad_files(tmp_path, files[0])
    with pytest.raises(ModelFileError, match=match.replace("(", r"\(").replace(")", r"\)")) as e:
        load_model(str(tmp_path / name))
    assert str(tmp_path / name) in str(e.value)


def test_eval_runs_every_format_end_to_end_and_labels_by_file_name(files, tmp_path, capsys):
    paths, _ = files
    out, fig8 = tmp_path / "e.json", tmp_path / "fig8.png"
    policies = [paths[k] for k in ("checkpoint", "torchscript", "int8", "onnx")] + ["straight"]
    assert main(["eval", "--policy", *policies, "--episodes", "2", "--seed", "1000000",
                 "--json", str(out), "--plot", str(fig8), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "dqn_int8.ts" in text and "486 / 21 / 96 %" in text and "93 / 49 / 47 %" in text
    data = json.loads(out.read_text())
    assert [d["policy"] for d in data] == ["column.pt", "dqn.ts", "dqn_int8.ts", "dqn.onnx", "straight"]
    ck, ts, q8, ox, straight = data
    # the same float arithmetic flies the same paths
    assert ck["episodes_detail"] == ts["episodes_detail"] == ox["episodes_detail"]
    assert ts["episodes_detail"] != straight["episodes_detail"]
    assert ts["paper"]["avoidance_rate"] == 0.96 and ts["model_path"] == paths["torchscript"]
    assert q8["episodes"] == 2 and fig8.stat().st_size > 10_000


def test_eval_of_a_model_with_two_workers_matches_one(files, tmp_path):
    paths, _ = files
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path, workers in ((a, "1"), (b, "2")):
        assert main(["eval", "--policy", paths["torchscript"], "--episodes", "2", "--seed", "1000002",
                     "--workers", workers, "--json", str(path), "--no-progress"]) == 0
    assert json.loads(a.read_text())["episodes_detail"] == json.loads(b.read_text())["episodes_detail"]


def test_eval_with_a_bad_model_file_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "junk.onnx").write_bytes(b"not a model at all")
    for path, match in ((tmp_path / "none" / "dqn.ts", "no such model file"),
                        (tmp_path / "junk.onnx", "not a checkpoint, TorchScript or ONNX")):
        assert main(["eval", "--policy", str(path), "--episodes", "1", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("deepflight eval: error: ") and match in err


def _infer_benchmark(*args):
    """benchmarks/infer.py's output lines and its timed rows (split), after a short run."""
    import pathlib
    import subprocess
    import sys

    script = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "infer.py"
    res = subprocess.run([sys.executable, str(script), *map(str, args), "--iters", "20", "--warmup", "2"],
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    rows = [line.split() for line in res.stdout.splitlines()]
    return res.stdout.splitlines(), [r for r in rows if len(r) >= 3 and r[-3].endswith((".ts", ".onnx"))]


def test_infer_benchmark_prints_a_row_per_exported_file(exported):
    _, rows = _infer_benchmark(exported[0])
    assert [r[-3] for r in rows] == ["dqn.ts", "dqn_int8.ts", "dqn_int8.ts", "dqn.onnx"]
    assert all(r[0] == "rgb" for r in rows)
    assert all(0 < float(r[-2]) <= float(r[-1]) for r in rows)  # p50 <= p99, in ms


def test_infer_benchmark_feeds_each_folder_the_sensor_its_files_record(sensor_models, tmp_path):
    from deepflight.cli.demo import SENSOR_MODELS

    no_int8 = tmp_path / "laser"  # a laser export whose int8 missed its gate: no dqn_int8.ts
    no_int8.mkdir()
    for name in ("dqn.ts", "dqn.onnx", "export.json"):
        shutil.copy(sensor_models["laser"][1] / name, no_int8 / name)
    lines, rows = _infer_benchmark(sensor_models["depth"][1], no_int8, "--sensors", "laser", "depth")
    # the shipped depth model's int8 missed its gate (docs/sensors.md): its folder has none
    root = Path(__file__).resolve().parents[2]
    depth_int8 = "depth" not in SENSOR_MODELS or (root / SENSOR_MODELS["depth"]).with_name("dqn_int8.ts").exists()
    assert [(r[0], r[1], r[-3]) for r in rows] == (
        [("depth", "given", f) for f in ("dqn.ts", "dqn_int8.ts", "dqn_int8.ts", "dqn.onnx")]
        + [("laser", "given", "dqn.ts"), ("laser", "given", "dqn.onnx")]
        + [("laser", "shipped", f) for f in ("dqn.ts", "dqn_int8.ts", "dqn_int8.ts", "dqn.onnx")]
        + [("depth", "shipped" if "depth" in SENSOR_MODELS else "untrained", f)
           for f in (("dqn.ts", "dqn_int8.ts", "dqn_int8.ts", "dqn.onnx") if depth_int8 else ("dqn.ts", "dqn.onnx"))])
    # each folder without an int8 file says so once per engine
    assert sum("dqn_int8.ts" in line and "no such file here" in line for line in lines) == (2 if depth_int8 else 4)
    assert all(0 < float(r[-2]) <= float(r[-1]) for r in rows)
    if "depth" not in SENSOR_MODELS:
        assert any(line.startswith("depth: none shipped; a seeded untrained depth network") for line in lines)
