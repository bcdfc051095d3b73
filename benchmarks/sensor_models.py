"""The model folder each sensor's benchmark times (``infer.py --sensors``, ``runner_latency.py
--sensors``): the shipped one where there is one (``deepflight demo``'s ``SENSOR_MODELS``: rgb
``models/``, laser ``models/laser/``), else an export of a seeded, untrained network of that
sensor (``make_qnetwork``) into a temporary folder, as the tests' ``sensor_models`` fixture
makes one. No depth model is shipped yet, so depth is timed on such an export: the time of a
forward pass does not depend on the weights. The export keeps the shipped models' int8
layout (``--int8-float-conv3``: the first two convolutions int8), so its int8 row times the
layers a shipped int8 file would have.
"""
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
UNTRAINED_SEED = 0
SHIPPED, UNTRAINED = "shipped", "untrained"  # where a sensor's folder comes from (model_dir)


def shipped_dir(sensor):
    """The shipped model folder of ``sensor`` (absolute), or None where none is shipped."""
    from deepflight.cli.demo import SENSOR_MODELS

    path = SENSOR_MODELS.get(sensor)
    return os.path.join(ROOT, os.path.dirname(path)) if path else None


def export_untrained(sensor, out_dir):
    """Export a seeded, untrained ``sensor`` network into ``out_dir`` (dqn.ts, dqn_int8.ts,
    dqn.onnx, export.json); the fewest frames the export takes, no int8 agreement gate."""
    import torch

    from deepflight.common.actions import N_ACTIONS
    from deepflight.common.modelfile import CHECKPOINT_RECORD_KEY, model_record
    from deepflight.common.observation import STACK
    from deepflight.policy.checkpoint import save_checkpoint
    from deepflight.policy.export import export
    from deepflight.policy.network import make_qnetwork

    torch.manual_seed(UNTRAINED_SEED)
    net = make_qnetwork(sensor)
    ckpt = os.path.join(out_dir, "untrained_%s.pt" % sensor)
    save_checkpoint(ckpt, {"model": net.state_dict(), "n_actions": N_ACTIONS, "in_channels": STACK,
                           "sensor": sensor, CHECKPOINT_RECORD_KEY: model_record(sensor=sensor)})
    folder = os.path.join(out_dir, sensor)
    export(ckpt, folder, calibration_frames=16, heldout_frames=8, min_int8_agreement=0.0, adaround_iterations=0,
           int8_float_conv3=True, log=lambda *_: None)
    return folder


def model_dir(sensor, tmp):
    """(folder, SHIPPED or UNTRAINED, a line saying which) for ``sensor``: its shipped folder, or
    an untrained network exported under ``tmp``."""
    folder = shipped_dir(sensor)
    if folder is not None:
        return folder, SHIPPED, "%s: %s/ (shipped)" % (sensor, os.path.relpath(folder, ROOT))
    folder = export_untrained(sensor, tmp)
    return (folder, UNTRAINED, "%s: none shipped; a seeded untrained %s network exported into %s (latency does "
                               "not depend on the weights)" % (sensor, sensor, folder))
