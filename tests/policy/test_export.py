import copy
import json
import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch

from deepflight.cli import main
from deepflight.policy import export as ex
from deepflight.policy.checkpoint import ModelFileError
from deepflight.policy.network import QNetwork
from modelfiles import COLUMN_NET_MIN_AGREEMENT, column_network, write_checkpoint

MODEL_FILES = ["dqn.ts", "dqn_int8.ts", "dqn.onnx", "export.json"]
ADAROUND = 20  # AdaRound steps per layer in exports that test other things (the export uses 1000)


def _run_q(module, frames):
    with torch.no_grad():
        return module(torch.from_numpy(frames)).numpy()


def test_export_writes_verified_files_and_report(exported):
    out, report, _, _ = exported
    assert sorted(os.listdir(out)) == sorted(MODEL_FILES)  # no temporary folder left over
    on_disk = json.loads((out / "export.json").read_text())
    assert on_disk == json.loads(json.dumps(report))
    for name in ("dqn.ts", "dqn_int8.ts"):
        v = ex.torchscript_file_version(str(out / name))
        assert report[name]["file_version"] == v and 1 <= v <= 6
    assert report["dqn.onnx"]["opset"] == 13
    assert report["dqn.onnx"]["max_abs_diff_vs_torchscript"] <= 1e-4
    assert report["dqn_int8.ts"]["argmax_agreement"] >= COLUMN_NET_MIN_AGREEMENT
    assert report["dqn_int8.ts"]["weight_rounding"] == "adaround, 100 steps per layer"  # the fixture's
    assert report["torch"] == torch.__version__


def test_torchscript_files_load_with_plain_torch_without_deepflight(exported, heldout_frames, tmp_path):
    out, _, net, _ = exported
    frames = heldout_frames[:5]
    torch.save(torch.from_numpy(frames), tmp_path / "frames.pt")
    script = f"""
import sys, torch
torch.backends.quantized.engine = "qnnpack"
x = torch.load({str(tmp_path / 'frames.pt')!r})
for name in ("dqn.ts", "dqn_int8.ts"):
    m = torch.jit.load({str(out)!r} + "/" + name)
    with torch.no_grad():
        y = m(x)
    assert y.dtype == torch.float32 and tuple(y.shape) == (5, 9), (y.dtype, y.shape)
    torch.save(y, {str(tmp_path)!r} + "/" + name + ".out")
assert not any(k.split(".")[0] == "deepflight" for k in sys.modules), "deepflight was imported"
"""
    res = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    expected = _run_q(net, frames)
    assert np.abs(torch.load(tmp_path / "dqn.ts.out").numpy() - expected).max() <= 1e-5
    q8 = torch.load(tmp_path / "dqn_int8.ts.out").numpy()
    assert np.abs(q8 - expected).max() < 1.0  # int8: close, not equal; the raw uint8 frames went in


def test_int8_argmax_agrees_with_float_on_heldout_frames(exported, heldout_frames):
    out, report, net, _ = exported
    float_actions = _run_q(net, heldout_frames).argmax(1)
    assert len(np.unique(float_actions)) >= 4  # the agreement is not that of a constant policy
    for engine in ("qnnpack", "fbgemm"):
        with ex.quantized_engine(engine):
            q8 = torch.jit.load(str(out / "dqn_int8.ts"))
            agreement = float(np.mean(_run_q(q8, heldout_frames).argmax(1) == float_actions))
        assert agreement == report["dqn_int8.ts"][f"argmax_agreement_{engine}"]
        assert agreement >= COLUMN_NET_MIN_AGREEMENT
    print(f"int8 argmax agreement on {len(heldout_frames)} held-out frames: {report['dqn_int8.ts']}")


def test_onnx_matches_torchscript_at_several_batch_sizes(exported, heldout_frames):
    import onnxruntime as ort

    out = exported[0]
    ts = torch.jit.load(str(out / "dqn.ts"))
    sess = ort.InferenceSession(str(out / "dqn.onnx"), providers=["CPUExecutionProvider"])
    (inp,) = sess.get_inputs()
    assert inp.type == "tensor(uint8)" and inp.shape[1:] == [4, 84, 84] and isinstance(inp.shape[0], str)
    for batch in (1, 5, 32):
        x = heldout_frames[:batch]
        y = sess.run(None, {inp.name: x})[0]
        assert y.shape == (batch, 9) and y.dtype == np.float32
        assert np.abs(y - _run_q(ts, x)).max() <= 1e-4


def _fake_archive(path, records):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("m/data.pkl", b"")
        z.writestr("m/code/__torch__.py", b"")
        for name, text in records.items():
            z.writestr(name, text)


@pytest.mark.parametrize("records, version", [
    ({"m/version": "7\n"}, 7),
    ({"m/.data/version": "7\n", "m/version": "3\n"}, 7),  # the .data record wins
    ({"m/version": "6\n"}, 6),
])
def test_version_record_is_read_and_newer_than_6_refused(tmp_path, records, version):
    path = str(tmp_path / "fake.ts")
    _fake_archive(path, records)
    assert ex.torchscript_file_version(path) == version
    if version > 6:
        with pytest.raises(ex.ExportError, match=f"version {version} is newer than 6"):
            ex.check_torchscript_version(path)
    else:
        assert ex.check_torchscript_version(path) == version


def test_archive_without_version_record_is_refused(tmp_path):
    path = str(tmp_path / "fake.ts")
    _fake_archive(path, {})
    with pytest.raises(ModelFileError, match="no version record"):
        ex.torchscript_file_version(path)


def test_export_fails_and_writes_nothing_when_the_archive_is_too_new(tmp_path, monkeypatch):
    ckpt = write_checkpoint(tmp_path / "c.pt")
    monkeypatch.setattr(ex, "torchscript_file_version", lambda path: 7)
    out = tmp_path / "models"
    with pytest.raises(ex.ExportError, match="version 7"):
        ex.export(ckpt, str(out), calibration_frames=16, heldout_frames=16, adaround_iterations=ADAROUND, log=lambda *_: None)
    assert not out.exists()


def test_export_refuses_an_int8_model_that_disagrees(tmp_path, monkeypatch):
    """Calibrated on black frames, every activation range collapses: the check must catch it."""
    ckpt = write_checkpoint(tmp_path / "c.pt", column_network())
    quantize = ex.quantize_int8
    monkeypatch.setattr(ex, "quantize_int8", lambda net, frames, **kw: quantize(net, np.zeros_like(frames), **kw))
    out = tmp_path / "models"
    out.mkdir()
    with pytest.raises(ex.ExportError, match=r"argmax agrees with float32 on only"):
        ex.export(ckpt, str(out), calibration_frames=16, heldout_frames=64, adaround_iterations=ADAROUND,
                  min_int8_agreement=COLUMN_NET_MIN_AGREEMENT, log=lambda *_: None)
    assert os.listdir(out) == []


def test_int8_agreement_is_required_in_every_look(tmp_path, monkeypatch):
    """An int8 file that agrees overall but not on the frames of one look is refused."""
    import deepflight.policy.model_policy as mp

    groups = {}
    real_heldout = ex.heldout_frames

    def heldout(net, count, sensor="rgb"):
        groups.update(real_heldout(net, count, sensor))
        return groups

    real = mp.load_model

    def load_model(path, engine=None, sensor=None):
        run = real(path, engine, sensor)
        if engine != "qnnpack":
            return run

        def in_unseen_looks_one_action_off(frames):
            q = run(frames)
            if len(frames) == sum(len(f) for f in groups.values()):
                start = 0
                for name, f in groups.items():
                    if name.endswith("/unseen"):
                        q[start:start + len(f)] = np.roll(q[start:start + len(f)], 1, axis=1)
                    start += len(f)
            return q
        return in_unseen_looks_one_action_off

    monkeypatch.setattr(ex, "heldout_frames", heldout)
    monkeypatch.setattr(mp, "load_model", load_model)
    ckpt = write_checkpoint(tmp_path / "c.pt", column_network())
    with pytest.raises(ex.ExportError, match=r"of the held-out frames in unseen looks \(need 50.0 % in every look\)"):
        ex.export(ckpt, str(tmp_path / "models"), calibration_frames=16, heldout_frames=96,
                  adaround_iterations=ADAROUND, min_int8_agreement=COLUMN_NET_MIN_AGREEMENT, log=lambda *_: None)
    assert sorted(groups) == ["dense/plain", "dense/randomized", "dense/unseen", "paper/plain", "paper/randomized",
                              "paper/unseen"]


def test_fbgemm_agreement_is_reported_and_only_qnnpack_gates(tmp_path, monkeypatch):
    """The file is made for qnnpack; a poor figure under fbgemm is recorded, not refused."""
    import deepflight.policy.model_policy as mp

    if "fbgemm" not in torch.backends.quantized.supported_engines:
        pytest.skip("this torch has no fbgemm engine")
    real = mp.load_model

    def load_model(path, engine=None, sensor=None):
        run = real(path, engine, sensor)
        if engine != "fbgemm":
            return run
        return lambda frames: np.roll(run(frames), 1, axis=1)  # every argmax moves by one action

    monkeypatch.setattr(mp, "load_model", load_model)
    ckpt = write_checkpoint(tmp_path / "c.pt", column_network())
    lines = []
    report = ex.export(ckpt, str(tmp_path / "models"), calibration_frames=16, heldout_frames=64,
                       adaround_iterations=ADAROUND,
                       min_int8_agreement=COLUMN_NET_MIN_AGREEMENT, log=lines.append)
    int8 = report["dqn_int8.ts"]
    assert int8["argmax_agreement_fbgemm"] < 0.2
    assert int8["argmax_agreement"] == int8["argmax_agreement_qnnpack"] >= COLUMN_NET_MIN_AGREEMENT
    assert int8["qconfig"] == "qnnpack"
    assert any("(fbgemm)" in line and "reported; the file is made for qnnpack" in line for line in lines)


def _export_column_network(ckpt, out, *options):
    return main(["export", ckpt, "--out", str(out), "--calibration-frames", "64", "--heldout-frames", "64",
                 "--int8-adaround-iterations", str(ADAROUND),
                 "--int8-min-agreement", str(COLUMN_NET_MIN_AGREEMENT), *options])


def _int8_layout(out):
    """The int8 file's report in ``out``/export.json, the file, and its modules' class names."""
    report = json.loads((out / "export.json").read_text())["dqn_int8.ts"]
    model = torch.jit.load(str(out / "dqn_int8.ts"))
    return report, model, {n: m.original_name for n, m in model.named_modules()}


def test_int8_float_hidden_keeps_only_the_convolutions_int8(tmp_path, capsys):
    ckpt = write_checkpoint(tmp_path / "c.pt", column_network())
    out = tmp_path / "models"
    assert _export_column_network(ckpt, out, "--int8-float-hidden") == 0
    capsys.readouterr()
    report, _, mods = _int8_layout(out)
    assert report["float_layers"] == ["hidden", "out"]
    assert mods["features.0"] == mods["features.2"] == mods["features.4"] == "ConvReLU2d"  # int8, fused
    assert mods["hidden"] == "Identity" and mods["float_hidden.0"] == "Linear"  # a plain Linear(3136, 512)
    assert "float_hidden.0._packed_params" not in mods
    full = tmp_path / "full"
    assert _export_column_network(ckpt, full) == 0
    report, _, mods = _int8_layout(full)
    assert report["float_layers"] == ["out"]
    assert mods["hidden.0"] == "LinearReLU" and "hidden.0._packed_params" in mods
    assert (out / "dqn_int8.ts").stat().st_size > 3 * (full / "dqn_int8.ts").stat().st_size


def test_int8_float_conv3_keeps_only_the_first_two_convolutions_int8(tmp_path, capsys):
    ckpt = write_checkpoint(tmp_path / "c.pt", column_network())
    out = tmp_path / "models"
    assert _export_column_network(ckpt, out, "--int8-float-conv3") == 0
    capsys.readouterr()
    report, model, mods = _int8_layout(out)
    assert report["float_layers"] == ["conv3", "hidden", "out"]
    assert mods["features.0"] == mods["features.2"] == "ConvReLU2d" and "features.4" not in mods  # int8, fused
    assert mods["float_features.4"] == "Conv2d" and mods["float_features.5"] == "ReLU"  # a plain float conv3
    assert mods["hidden"] == "Identity" and mods["float_hidden.0"] == "Linear"
    # conv3 keeps float weights: AdaRound did not put them on an int8 grid
    held = dict(model.named_modules())["float_features.4"].weight.detach()
    steps = held.abs().amax(dim=(1, 2, 3), keepdim=True) / 127.5
    assert ((held / steps) - (held / steps).round()).abs().max() > 1e-2  # not on an int8 grid


def test_cli_export_with_default_threshold_and_failed_export_keeps_old_files(tmp_path, capsys):
    ckpt = write_checkpoint(tmp_path / "c.pt")
    out = tmp_path / "models"
    assert main(["export", ckpt, "--out", str(out), "--calibration-frames", "64", "--heldout-frames", "64",
                 "--int8-adaround-iterations", str(ADAROUND)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert sorted(os.listdir(out)) == sorted(MODEL_FILES)
    assert json.loads((out / "export.json").read_text())["dqn_int8.ts"]["min_agreement"] == 0.99
    before = {n: (out / n).read_bytes() for n in MODEL_FILES}
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 100)
    assert main(["export", str(bad), "--out", str(out)]) == 2
    assert {n: (out / n).read_bytes() for n in MODEL_FILES} == before


def _checkpoints(tmp_path):
    good = write_checkpoint(tmp_path / "good.pt")
    data = open(good, "rb").read()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).bytes(4096))
    write_checkpoint(tmp_path / "five_actions.pt", QNetwork(n_actions=5))
    write_checkpoint(tmp_path / "three_frames.pt", QNetwork(in_channels=3))
    wide = QNetwork()
    wide.head[0] = torch.nn.Linear(64 * 7 * 7, 256)
    wide.head[2] = torch.nn.Linear(256, 9)
    write_checkpoint(tmp_path / "hidden256.pt", wide)
    torch.save({"weights": 1}, tmp_path / "not_ours.pt")


@pytest.mark.parametrize("name, match", [
    ("missing.pt", "no such checkpoint file"),
    ("truncated.pt", "not a readable checkpoint"),
    ("random.pt", "not a readable checkpoint"),
    ("not_ours.pt", "not a deepflight DQN checkpoint"),
    ("five_actions.pt", "5 actions"),
    ("three_frames.pt", "3 input frames"),
    ("hidden256.pt", "does not fit the DQN architecture"),
])
def test_bad_checkpoints_give_a_clear_error_and_no_files(tmp_path, capsys, name, match):
    _checkpoints(tmp_path)
    out = tmp_path / "models"
    assert main(["export", str(tmp_path / name), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("deepflight export: error: ") and match in err, err
    assert not out.exists()


def test_unwritable_output_is_a_clear_error(tmp_path, capsys):
    ckpt = write_checkpoint(tmp_path / "c.pt")
    (tmp_path / "afile").write_text("x")
    assert main(["export", ckpt, "--out", str(tmp_path / "afile")]) == 2
    assert "it is a file, not a folder" in capsys.readouterr().err
    assert main(["export", ckpt, "--out", str(tmp_path / "afile" / "models")]) == 2
    assert "cannot create output folder" in capsys.readouterr().err
    assert (tmp_path / "afile").read_text() == "x"


def _peaks(net, frames):
    """Per-channel largest ReLU outputs of the three equalized layers on ``frames``."""
    with torch.no_grad():
        x = torch.from_numpy(frames).float() / 255
        c1 = torch.relu(net.features[0](x))
        c2 = torch.relu(net.features[2](c1))
        hidden = torch.relu(net.head[0](net.features(x)))
    return [c1.amax(dim=(0, 2, 3)), c2.amax(dim=(0, 2, 3)), hidden.amax(dim=0)]


def test_equalization_keeps_the_q_values_and_evens_the_activation_ranges(heldout_frames):
    net = ex.load_exportable("models/checkpoint.pt")
    frames = heldout_frames[:64]
    eq = ex.equalize_activations(net, frames)
    assert np.abs(_run_q(eq, frames) - _run_q(net, frames)).max() < 1e-3  # the same function
    assert eq is not net and all(torch.equal(a, b) for a, b in zip(
        net.state_dict().values(), ex.load_exportable("models/checkpoint.pt").state_dict().values()))  # untouched
    for before, after in zip(_peaks(net, frames), _peaks(eq, frames)):
        live = before > 1e-3 * before.max()
        spread_before = float(before.max() / before[live].min())
        spread_after = float(after.max() / after[live].min())
        assert spread_before > 2
        # alpha 0.5: the spread of the calibration frames' peaks falls to its square root
        assert spread_after == pytest.approx(max(spread_before ** 0.5, spread_before / ex.EQUALIZE_MAX_SCALE), rel=1e-3)
        scale = after[live] / before[live]
        assert float(scale.min()) >= 1 - 1e-5 and float(scale.max()) <= ex.EQUALIZE_MAX_SCALE * (1 + 1e-5)


def test_int8_input_holds_every_frame_value_exactly(exported):
    out = exported[0]
    model = torch.jit.load(str(out / "dqn_int8.ts"))
    assert float(model.quant.scale) == pytest.approx(1 / 255, rel=1e-6) and int(model.quant.zero_point) == 0
    ramp = torch.arange(256, dtype=torch.float32) / 255
    q = torch.quantize_per_tensor(ramp, float(model.quant.scale), int(model.quant.zero_point), torch.quint8)
    assert torch.equal(q.int_repr().long(), torch.arange(256))


def _nearest(weight):
    step = ex._int8_step(weight)
    return torch.clamp(torch.round(weight / step), -128, 127) * step


def test_adaround_keeps_each_weight_on_its_int8_grid_and_lowers_each_layers_error(heldout_frames, monkeypatch):
    frames = heldout_frames[:64]
    seen = []  # the int8 export's own AdaRound call: what it was given and what it chose

    def spy(net, *args, **kwargs):
        seen.append((copy.deepcopy(net), ex_adaround(net, *args, **kwargs)))
        return seen[-1][1]

    ex_adaround = ex.adaround_weights
    monkeypatch.setattr(ex, "adaround_weights", spy)
    with ex.quantized_engine(ex.INT8_ENGINE):
        model = ex.quantize_int8(ex.load_exportable("models/checkpoint.pt"), frames, float_hidden=True,
                                 adaround_iterations=300)
    (even, rounded), = seen
    expected = ex.equalize_activations(ex.load_exportable("models/checkpoint.pt"), frames)
    for a, b in zip(even.parameters(), expected.parameters()):
        assert torch.equal(a, b)  # AdaRound rounds the equalized network
    x = torch.from_numpy(frames).float() / 255
    moved = 0
    for i in (0, 2, 4):
        w, r = even.features[i].weight.detach(), rounded.features[i].weight.detach()
        step = ex._int8_step(w)
        assert torch.equal(ex._int8_step(r), step)  # the observer finds the same grid
        assert ((r - w).abs() < step).all()  # down or up, never further
        units = (r / step).flatten(1)
        peak = w.flatten(1).abs().argmax(1)
        off_grid = (units - units.round()).abs() > 1e-3
        off_grid[torch.arange(len(peak)), peak] = False  # each channel's largest weight keeps its value
        assert not off_grid.any()
        moved += int((r != _nearest(w)).sum())
        with torch.no_grad():
            inputs = even.features[:i](x)
            exact = even.features[i](inputs)
            err = {name: float(((torch.nn.functional.conv2d(inputs, v, even.features[i].bias, even.features[i].stride)
                                 - exact) ** 2).mean()) for name, v in (("nearest", _nearest(w)), ("adaround", r))}
        assert err["adaround"] < 0.8 * err["nearest"], (i, err)
    assert moved > 0
    assert torch.equal(rounded.head[0].weight, even.head[0].weight)  # float_hidden: the hidden layer stays float
    # the int8 file holds exactly those weights
    for i in (0, 2, 4):
        held, chosen = model.features[i].weight().dequantize().flatten(1), rounded.features[i].weight.detach().flatten(1)
        peak = chosen.abs().argmax(1)
        held[torch.arange(len(peak)), peak] = chosen[torch.arange(len(peak)), peak]  # quantized to +127 / -128 steps
        assert torch.allclose(held, chosen, rtol=0, atol=1e-6 * float(chosen.abs().max()))


def test_adaround_never_rounds_a_weight_past_its_channels_peak():
    """A weight 127.45 steps below zero floors to -128 steps, beyond the peak's 127.5: rounded
    there, it would change the step the observer derives for its channel. Here the layer's
    output would be exact with it at -128 (its input doubled feeds a weight 0.725 steps up)."""
    layer = torch.nn.Linear(3, 1)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([[127.5, -127.45, 10.725]]) / 127.5)  # steps of 1/127.5
    step = ex._int8_step(layer.weight.detach())
    t = torch.linspace(-1, 1, 16)
    inputs = torch.stack([torch.zeros_like(t), t, 2 * t], dim=1)
    rounded = ex._adaround_layer(layer, inputs, iterations=500, seed=0)
    assert torch.equal(ex._int8_step(rounded), step)
    assert float(rounded[0, 1] / step[0, 0]) == pytest.approx(-127, abs=1e-4)


def test_adaround_iterations_out_of_range_are_refused(tmp_path, capsys):
    ckpt = write_checkpoint(tmp_path / "column.pt", column_network())
    out = tmp_path / "models"
    assert main(["export", ckpt, "--out", str(out), "--int8-adaround-iterations", "-1"]) == 2
    assert "AdaRound iterations -1" in capsys.readouterr().err and not out.exists()
