"""The runner's loader refuses, before anything flies, a model whose record is another action
table or observation than this runner's, and an export with no record; the message names the
file, what differs and what to do. A TensorRT engine's record is that of the dqn.onnx beside
it. (What the record holds and how it is compared: tests/common/test_record_check.py.)"""
import warnings

import pytest

from deepflight.common import modelfile
from deepflight.common.actions import yaw_rate_of
from deepflight.common.modelfile import TRT, model_record
from deepflight.onboard import inference
from deepflight.onboard.inference import ModelRefused, Policy

torch = pytest.importorskip("torch")
from deepflight.policy.network import QNetwork  # noqa: E402  (the trainer's network; the runner never imports it)


def _ts(path, net, record):
    if record is None:
        torch.jit.script(net.eval()).save(str(path))
    else:
        modelfile.save_torchscript(torch.jit.script(net.eval()), str(path), record)
    return _listed(path)


def _listed(path):
    """The file in the export.json beside it, as `deepflight export` leaves a file: the record
    check behind the sha256 check is what these tests reach."""
    import json
    import os

    manifest = os.path.join(os.path.dirname(str(path)), modelfile.MANIFEST_FILE)
    report = json.load(open(manifest)) if os.path.exists(manifest) else {}
    modelfile.stamp_manifest(os.path.dirname(str(path)), [os.path.basename(str(path))], report)
    return path


def _onnx(path, net, record):
    import onnx

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net.eval(), (torch.zeros((1, net.features[0].in_channels, 84, 84), dtype=torch.uint8),),
                          str(path), dynamo=False, opset_version=13, input_names=["frames"])
    if record is not None:
        model = onnx.load(str(path))
        modelfile.set_onnx_record(model, record)
        onnx.save(model, str(path))
    return _listed(path)


def _refused(path, backend="auto"):
    with pytest.raises(ModelRefused) as e:
        Policy(str(path), backend, warmup=1)
    text = str(e.value)
    assert text.startswith(str(path) + ": ") and "\n" not in text, text
    return text


@pytest.mark.parametrize("n_actions, in_channels, record, words", [
    (7, 4, model_record([yaw_rate_of(a, n_actions=7) for a in range(7)]),
     "the model flies 7 actions [-0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6] rad/s, this runner flies 9 "
     "[-0.8, -0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6, 0.8] rad/s"),
    (9, 4, model_record([yaw_rate_of(a, step_rad_s=0.1) for a in range(9)]),  # the I/O check passes this one
     "the model flies 9 actions [-0.4, -0.3, -0.2, -0.1, 0, 0.1, 0.2, 0.3, 0.4] rad/s, this runner flies 9"),
    (9, 4, model_record(forward_m_s=2.0), "the model was trained at 2 m/s forward, this runner flies 1 m/s"),
    (9, 3, model_record(stack=3), "the model takes uint8 (3, 84, 84) observations (3 frames of 84x84), this runner "
                                  "gives uint8 (4, 84, 84)"),
], ids=["seven_actions", "other_rates", "other_speed", "three_frames"])
def test_the_runner_refuses_a_model_for_another_action_table_or_observation(tmp_path, n_actions, in_channels,
                                                                           record, words):
    net = QNetwork(n_actions=n_actions, in_channels=in_channels)
    for path in (_ts(tmp_path / "m.ts", net, record), _onnx(tmp_path / "m.onnx", net, record)):
        text = _refused(path)
        assert words in text and "fly a model trained and exported for this action table" in text, text


def test_the_runner_refuses_an_export_without_a_record(tmp_path):
    net = QNetwork()
    for path in (_ts(tmp_path / "old.ts", net, None), _onnx(tmp_path / "old.onnx", net, None)):
        text = _refused(path)
        assert "carries no record of the action set and observation it was built for" in text
        assert "export it again with `deepflight export CHECKPOINT`" in text


def test_the_runner_flies_an_export_with_this_builds_record_in_every_format(models):
    for fmt in modelfile.EXPORTED:
        policy = Policy(str(models / modelfile.FILE_NAMES[fmt]), fmt, warmup=1)
        assert policy.format == fmt and policy.record == model_record()


def test_an_engines_record_is_the_onnx_it_was_built_from(tmp_path):
    engine = tmp_path / modelfile.FILE_NAMES[TRT]
    engine.write_bytes(b"not read: TensorRT engines have no portable signature")
    with pytest.raises(ModelRefused, match="a TensorRT engine carries no record .* which is not beside it"):
        inference.record_of(str(engine), TRT)
    seven = model_record([yaw_rate_of(a, n_actions=7) for a in range(7)])
    _onnx(tmp_path / modelfile.FILE_NAMES[modelfile.ONNX], QNetwork(n_actions=7), seven)
    assert inference.record_of(str(engine), TRT) == seven
