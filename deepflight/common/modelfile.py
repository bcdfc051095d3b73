"""Model files, for the exporter, the evaluator and the onboard runner alike: the one home of
the model formats (their names, the file names ``deepflight export`` writes, the runtimes),
which format a file holds (read from its content, not its name), loading TorchScript and
ONNX on one CPU thread, and the check every loaded model must pass (``uint8 (1, 4, 84, 84)``
in, finite ``float32 (1, 9)`` Q-values out).

Python 3.6 compatible; imports torch or onnxruntime only when a file needs it.
"""
import os
import zipfile

import numpy as np

from deepflight.common.actions import N_ACTIONS  # noqa: F401  (the Q-values a model must give)
from deepflight.common.observation import SHAPE as INPUT_SHAPE  # noqa: F401 (the input a model must take)

# The formats: told apart by content (FORMATS), plus TensorRT engines, which only the runner
# flies and only a name marks (ENGINE_SUFFIXES).
CHECKPOINT = "checkpoint"  # a training checkpoint (torch.save dict; policy/checkpoint.py)
TS = "ts"  # float32 TorchScript
INT8 = "int8"  # int8 TorchScript (quantized, qnnpack)
ONNX = "onnx"
TRT = "trt"  # a TensorRT engine, built on the aircraft from the ONNX file
TORCHSCRIPT = "torchscript"  # TS or INT8, where the two load alike (the evaluator's name)
FORMATS = (CHECKPOINT, TS, INT8, ONNX)
RUNNER_FORMATS = (TS, INT8, ONNX, TRT)  # what the onboard runner flies
EVAL_FORMATS = (CHECKPOINT, TORCHSCRIPT, ONNX)  # what the evaluator tells apart (policy/model_policy.py)
FILE_NAMES = {TS: "dqn.ts", INT8: "dqn_int8.ts", ONNX: "dqn.onnx",  # what `deepflight export` writes
              TRT: "dqn_fp16.engine"}  # what deployment/jetson/build_trt_engine.sh writes
EXPORTED = (TS, INT8, ONNX)  # the formats `deepflight export` writes, in its order
RUNTIMES = {TS: "torch", INT8: "torch", ONNX: "onnxruntime", TRT: "tensorrt"}  # the module each needs
ENGINE_SUFFIXES = (".engine", ".plan")
SUFFIXES = (".pt", ".pth", ".ts", ".onnx")  # what model files' names end in (their content decides the format)


class ModelFileError(ValueError):
    """A model or checkpoint file that is missing, truncated, or of the wrong kind or shape."""


def file_format(path):
    """One of FORMATS: a training checkpoint, float32 or int8 TorchScript, or ONNX."""
    if not os.path.isfile(path):
        raise ModelFileError("%s: no such model file" % path)
    with open(path, "rb") as f:
        head = f.read(4)
    if not head:
        raise ModelFileError("%s: empty file" % path)
    if head == b"PK\x03\x04":
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
                code = [n for n in names if "/code/" in n and n.endswith(".py")]
                if code:
                    return INT8 if any(b"quantized" in z.read(n) for n in code) else TS
        except (zipfile.BadZipFile, OSError) as e:
            raise ModelFileError("%s: truncated or damaged archive (%s)" % (path, e))
        if any(n.endswith("/data.pkl") for n in names):
            return CHECKPOINT
        raise ModelFileError("%s: a zip archive, but neither TorchScript nor a torch checkpoint" % path)
    if head[:1] == b"\x80":  # a pickle: torch.save's legacy format
        return CHECKPOINT
    if head[:1] == b"\x08" and _is_onnx(path):  # a ModelProto starts with field 1 (ir_version)
        return ONNX
    raise ModelFileError("%s: not a checkpoint, TorchScript or ONNX model file" % path)


def _is_onnx(path):
    try:
        import onnx
    except ImportError:  # onboard images may carry onnxruntime without onnx: trust the header
        return True
    try:
        model = onnx.load(path)
    except Exception:
        return False
    return bool(len(model.graph.input) and len(model.graph.node))


def quantized_engine():
    """qnnpack where torch has it (the engine int8 files are calibrated for, ARM's; it also
    runs on x86), else the last engine torch offers."""
    import torch

    engines = torch.backends.quantized.supported_engines
    return "qnnpack" if "qnnpack" in engines else [e for e in engines if e != "none"][-1]


def load_torchscript(path, engine=None):
    """``uint8 (N, 4, 84, 84) -> float32 (N, 9)`` (numpy) for a TorchScript file. Quantized
    weights are packed for the engine active at load time, so ``engine`` (default
    :func:`quantized_engine`) is set first."""
    import torch

    torch.set_num_threads(1)
    engine = engine or quantized_engine()
    if engine not in torch.backends.quantized.supported_engines:
        raise ModelFileError("quantized engine %r is not available here (have: %s)"
                             % (engine, ", ".join(torch.backends.quantized.supported_engines)))
    torch.backends.quantized.engine = engine
    module = torch.jit.load(path, map_location="cpu").eval()
    return torch_runner(module)


def torch_runner(module):
    """numpy in, numpy out, without autograd, for a torch module."""
    import torch

    def run(frames):
        with torch.no_grad():
            return module(torch.from_numpy(np.ascontiguousarray(frames))).numpy()

    return run


def load_onnx(path):
    """``uint8 (N, 4, 84, 84) -> float32 (N, 9)`` (numpy) for an ONNX file, on ONNX Runtime's CPU."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].type != "tensor(uint8)":
        raise ModelFileError("%s: the ONNX model must take one uint8 tensor (N, 4, 84, 84); it takes %s"
                             % (path, ", ".join("%s %s %s" % (i.name, i.type, i.shape) for i in inputs)))
    name = inputs[0].name

    def run(frames):
        return session.run(None, {name: np.ascontiguousarray(frames)})[0]

    return run


def first_line(e):
    text = str(e).strip()
    return "%s: %s" % (type(e).__name__, text.splitlines()[0] if text else "")


def check_io(path, run, fills=(0, 255)):
    """Raise ModelFileError unless ``run`` maps one all-``fill`` observation to finite float32 (1, 9)."""
    for fill in fills:
        try:
            out = np.asarray(run(np.full((1,) + INPUT_SHAPE, fill, np.uint8)))
        except Exception as e:
            raise ModelFileError("%s: the model does not take uint8 (1, %d, %d, %d) frames (%s)"
                                 % ((path,) + INPUT_SHAPE + (first_line(e),)))
        if out.shape != (1, N_ACTIONS) or out.dtype != np.float32:
            raise ModelFileError("%s: the model gives %s %s for one observation; expected float32 (1, %d) Q-values"
                                 % (path, out.dtype, out.shape, N_ACTIONS))
        if not np.all(np.isfinite(out)):
            raise ModelFileError("%s: the model gives non-finite Q-values" % path)
