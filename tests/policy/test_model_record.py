"""Every file export writes carries the checkpoint's model record, the record round-trips in
each format, and the evaluator (``load_model``, ``deepflight eval``) and the exporter refuse
a model built for another action table or observation, or an export with no record, naming
the file, what differs and what to do. Adding a record to a file leaves its outputs as they
were."""
import shutil

import numpy as np
import pytest
import torch

from deepflight.cli import main
from deepflight.common import modelfile
from deepflight.common.actions import yaw_rate_of
from deepflight.common.modelfile import CHECKPOINT_RECORD_KEY, RECORD_FILE, RECORD_KEY, ModelFileError, model_record
from deepflight.policy.checkpoint import load_checkpoint
from deepflight.policy.model_policy import load_model
from deepflight.policy.network import QNetwork
from modelfiles import write_checkpoint

SEVEN = model_record([yaw_rate_of(a, n_actions=7) for a in range(7)])
WIDE = model_record([yaw_rate_of(a, step_rad_s=0.3) for a in range(9)])  # nine actions, 0.3 rad/s apart
THREE_FRAMES = model_record(stack=3)


def _onnx(net, path, record=None):
    import warnings

    import onnx

    dummy = torch.zeros((1, net.features[0].in_channels, 84, 84), dtype=torch.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net.eval(), (dummy,), str(path), dynamo=False, opset_version=13, input_names=["frames"],
                          output_names=["q_values"], dynamic_axes={"frames": {0: "batch"}, "q_values": {0: "batch"}})
    if record is not None:
        model = onnx.load(str(path))
        modelfile.set_onnx_record(model, record)
        onnx.save(model, str(path))
    return str(path)


def _files(folder, net, record):
    """The network as a checkpoint, TorchScript and ONNX, each with ``record``."""
    folder.mkdir()
    ts = str(folder / "m.ts")
    modelfile.save_torchscript(torch.jit.script(net.eval()), ts, record)
    return {"checkpoint": write_checkpoint(folder / "m.pt", net, record=record), "ts": ts,
            "onnx": _onnx(net, folder / "m.onnx", record)}


def test_every_exported_file_carries_the_checkpoints_record(exported):
    import onnxruntime as ort

    out = exported[0]
    for fmt in modelfile.EXPORTED:
        path = str(out / modelfile.FILE_NAMES[fmt])
        assert modelfile.read_record(path) == model_record(), fmt
    for name in ("dqn.ts", "dqn_int8.ts"):  # plain torch reads it back, no deepflight needed
        extra = {RECORD_FILE: ""}
        torch.jit.load(str(out / name), _extra_files=extra)
        assert modelfile._parse(name, extra[RECORD_FILE]) == model_record()
    meta = ort.InferenceSession(str(out / "dqn.onnx"), providers=["CPUExecutionProvider"]).get_modelmeta()
    assert modelfile._parse("dqn.onnx", meta.custom_metadata_map[RECORD_KEY]) == model_record()


def test_the_record_round_trips_in_each_format(tmp_path, monkeypatch):
    files = _files(tmp_path / "seven", QNetwork(n_actions=7), SEVEN)
    for fmt, path in files.items():
        assert modelfile.read_record(path) == SEVEN, fmt
    # an aircraft with onnxruntime but without the onnx package reads it through the session
    monkeypatch.setitem(__import__("sys").modules, "onnx", None)
    assert modelfile.read_record(files["onnx"]) == SEVEN
    monkeypatch.undo()
    # written again: replaced, not added beside the old one
    for path in files.values():
        modelfile.write_record(path, WIDE)
        assert modelfile.read_record(path) == WIDE
    import onnx

    assert [p.key for p in onnx.load(files["onnx"]).metadata_props].count(RECORD_KEY) == 1
    assert load_checkpoint(files["checkpoint"])[CHECKPOINT_RECORD_KEY] == WIDE


@pytest.mark.parametrize("net, record, words", [
    (QNetwork(n_actions=7), SEVEN, "the model flies 7 actions [-0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6] rad/s, this "
                                   "evaluator flies 9 [-0.8, -0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6, 0.8] rad/s"),
    (QNetwork(), WIDE, "the model flies 9 actions [-1.2, -0.9, -0.6, -0.3, 0, 0.3, 0.6, 0.9, 1.2] rad/s"),
    (QNetwork(in_channels=3), THREE_FRAMES, "the model takes uint8 (3, 84, 84) observations (3 frames of 84x84), "
                                            "this evaluator gives uint8 (4, 84, 84)"),
], ids=["seven_actions", "other_rates", "three_frames"])
def test_eval_refuses_a_model_for_another_action_table_or_observation(tmp_path, capsys, net, record, words):
    for fmt, path in _files(tmp_path / "m", net, record).items():
        with pytest.raises(ModelFileError) as e:
            load_model(path)
        assert str(e.value).startswith(path + ": ") and words in str(e.value), (fmt, str(e.value))
        assert "fly a model trained and exported for this action table" in str(e.value)
        assert main(["eval", "--policy", path, "--episodes", "1", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("deepflight eval: error: ") and words in err, (fmt, err)


def test_an_export_without_a_record_is_refused_with_how_to_export_it_again(tmp_path):
    torch.manual_seed(0)
    net = QNetwork().eval()
    old = {"ts": tmp_path / "old.ts", "onnx": _onnx(net, tmp_path / "old.onnx")}
    torch.jit.script(net).save(str(old["ts"]))  # as deepflight export wrote it before records
    for fmt, path in old.items():
        assert modelfile.read_record(str(path)) is None
        with pytest.raises(ModelFileError, match="carries no record of the action set and observation") as e:
            load_model(str(path))
        assert "export it again with `deepflight export CHECKPOINT`" in str(e.value), fmt
    # a checkpoint from before records is read by its shape: today's checkpoints still load
    legacy = write_checkpoint(tmp_path / "legacy.pt", net)
    assert modelfile.read_record(legacy) == model_record()
    assert load_model(legacy)(np.zeros((1, 4, 84, 84), np.uint8)).shape == (1, 9)


def test_export_refuses_a_checkpoint_for_another_action_table_before_writing(tmp_path):
    from deepflight.policy.export import export

    ckpt = write_checkpoint(tmp_path / "wide.pt", QNetwork(), record=WIDE)
    with pytest.raises(ModelFileError, match=r"the model flies 9 actions \[-1.2, .*this deepflight flies 9"):
        export(ckpt, str(tmp_path / "out"), calibration_frames=16, heldout_frames=16, log=lambda *_: None)
    assert not (tmp_path / "out").exists()


def test_adding_a_record_leaves_every_formats_outputs_as_they_were(exported, heldout_frames, tmp_path, monkeypatch):
    import onnx

    out, _, net, ckpt = exported
    frames = heldout_frames[:64]
    old = tmp_path / "old"
    old.mkdir()
    for name in ("dqn.ts", "dqn_int8.ts", "dqn.onnx"):
        shutil.copy(out / name, old / name)
    monkeypatch.setattr(torch.backends.quantized, "engine", modelfile.quantized_engine())
    for name in ("dqn.ts", "dqn_int8.ts"):  # saved again without the record: an export from before records
        torch.jit.load(str(old / name)).save(str(old / name))
    model = onnx.load(str(old / "dqn.onnx"))
    del model.metadata_props[:]
    onnx.save(model, str(old / "dqn.onnx"))
    shutil.copy(write_checkpoint(tmp_path / "legacy.pt", net), old / "checkpoint.pt")
    loaders = {"dqn.ts": modelfile.load_torchscript, "dqn_int8.ts": modelfile.load_torchscript,
               "dqn.onnx": modelfile.load_onnx, "checkpoint.pt": load_model}
    from deepflight.policy.export import torchscript_file_version

    versions = {n: torchscript_file_version(str(old / n)) for n in ("dqn.ts", "dqn_int8.ts")}
    before = {}
    for name, load in loaders.items():
        run = load(str(old / name))
        before[name] = (run(frames), np.concatenate([run(f[None]) for f in frames[:8]]))
        assert modelfile.read_record(str(old / name)) in (None, model_record())
    for name in loaders:
        modelfile.write_record(str(old / name), model_record())
        assert modelfile.read_record(str(old / name)) == model_record()
        run = load_model(str(old / name))  # the evaluator's loader: the record is checked
        after = (run(frames), np.concatenate([run(f[None]) for f in frames[:8]]))
        for b, a in zip(before[name], after):
            np.testing.assert_array_equal(a, b, err_msg=name)  # bit for bit
    assert {n: torchscript_file_version(str(old / n)) for n in versions} == versions  # torch 1.10 still reads them
