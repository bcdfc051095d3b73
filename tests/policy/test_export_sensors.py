"""Export of a depth or a laser checkpoint (issue 29, part 3): every exported file gives the
checkpoint's Q-values on the env's observations of that sensor, and its record names the sensor."""
import json

import numpy as np
import pytest

from deepflight.common.modelfile import ModelFileError, read_record, record_sensor
from deepflight.common.sensors import observation_shape
from deepflight.policy.checkpoint import load_qnetwork
from deepflight.policy.model_policy import load_model
from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv


def _env_observations(sensor, seed=1000031, steps=12):
    env = ForestEnv(EnvConfig(sensor=sensor, looks="randomized"))
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for k in range(steps):
        obs, *_ = env.step(k % 9)
        out.append(obs)
    env.close()
    return np.stack(out)


@pytest.mark.parametrize("sensor", ["depth", "laser"])
def test_an_exported_sensor_model_is_its_checkpoint_on_that_sensors_observations(sensor_models, sensor):
    import torch

    ckpt, folder = sensor_models[sensor]
    obs = _env_observations(sensor)
    assert obs.shape[1:] == observation_shape(sensor)
    with torch.no_grad():
        want = load_qnetwork(ckpt)(torch.from_numpy(obs)).numpy()
    for name, tol in (("dqn.ts", 1e-5), ("dqn.onnx", 1e-4)):
        path = str(folder / name)
        assert record_sensor(read_record(path)) == sensor
        got = load_model(path, sensor=sensor)(obs)
        assert np.abs(got - want).max() <= tol, name
        assert (got.argmax(1) == want.argmax(1)).all()
    int8 = str(folder / "dqn_int8.ts")
    assert record_sensor(read_record(int8)) == sensor
    assert load_model(int8, sensor=sensor)(obs).shape == (len(obs), 9)
    report = json.loads((folder / "export.json").read_text())
    assert report["sensor"] == sensor
    with pytest.raises(ModelFileError, match=f"reads the {sensor} sensor"):  # fed the camera: refused
        load_model(str(folder / "dqn.ts"), sensor="rgb")


@pytest.mark.parametrize("sensor", ["depth", "laser"])
def test_a_depth_or_laser_int8_that_misses_the_gate_is_left_out_and_the_float_files_written(sensor, sensor_models,
                                                                                            tmp_path, monkeypatch):
    """Issue 29: int8 where it keeps the argmax; a depth or scan network exports float only otherwise."""
    from deepflight.policy import export as ex

    ckpt = sensor_models[sensor][0]
    out = tmp_path / "models"
    out.mkdir()
    (out / "dqn_int8.ts").write_bytes(b"an earlier export's")  # must not fly beside the new float files
    quantize = ex.quantize_int8
    monkeypatch.setattr(ex, "quantize_int8", lambda net, frames, **kw: quantize(net, np.zeros_like(frames), **kw))
    lines = []
    report = ex.export(ckpt, str(out), calibration_frames=16, heldout_frames=12, adaround_iterations=0,
                       min_int8_agreement=1.01, log=lines.append)
    assert sorted(p.name for p in out.iterdir()) == ["dqn.onnx", "dqn.ts", "export.json"]
    assert report["dqn_int8.ts"]["written"] is False and "need 101.0 %" in report["dqn_int8.ts"]["reason"]
    assert any("dqn_int8.ts not written" in line for line in lines)
