"""A policy that flies a trained Q-network from a file: checkpoint, TorchScript or ONNX.

The format is read from the content, not the name: a zip archive holding ``code/`` is
TorchScript, any other ``torch.save`` file a checkpoint, and a protobuf with an ONNX graph an
ONNX model. Every model is checked once on load with a dummy ``uint8 (1, 4, 84, 84)``
forward pass that must give ``float32 (1, 9)``; any failure is a ``ModelFileError`` naming
the file. Inference runs on one CPU thread, as onboard.
"""
from __future__ import annotations

import os
import zipfile

import numpy as np

from deepflight.policy.checkpoint import ModelFileError
from deepflight.policy.network import FRAME_SIZE, IN_CHANNELS, N_ACTIONS

FORMATS = ("checkpoint", "torchscript", "onnx")
INPUT_SHAPE = (IN_CHANNELS, FRAME_SIZE, FRAME_SIZE)


def detect_format(path: str) -> str:
    """One of FORMATS, from the file's content."""
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: no such model file")
    with open(path, "rb") as f:
        head = f.read(4)
    if not head:
        raise ModelFileError(f"{path}: empty file")
    if head == b"PK\x03\x04":
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError) as e:
            raise ModelFileError(f"{path}: truncated or damaged archive ({e})") from None
        if any("/code/" in n for n in names):
            return "torchscript"
        if any(n.endswith("/data.pkl") for n in names):
            return "checkpoint"
        raise ModelFileError(f"{path}: a zip archive, but neither TorchScript nor a torch checkpoint")
    if head[:1] == b"\x80":  # a pickle: torch.save's legacy format
        return "checkpoint"
    try:
        import onnx

        model = onnx.load(path)
    except Exception:
        model = None
    if model is not None and len(model.graph.input) and len(model.graph.node):
        return "onnx"
    raise ModelFileError(f"{path}: not a checkpoint, TorchScript or ONNX model file")


def default_engine() -> str:
    """qnnpack where available: the engine the int8 file is calibrated for (ARM), which also runs on x86."""
    import torch

    engines = torch.backends.quantized.supported_engines
    return "qnnpack" if "qnnpack" in engines else engines[-1]


def load_model(path: str, engine: str | None = None):
    """A function ``uint8 (N, 4, 84, 84) -> float32 (N, 9)`` (numpy) for the model in ``path``.

    ``engine`` is the quantized engine a TorchScript int8 model is loaded for (default: see
    ``default_engine``); float models ignore it.
    """
    kind = detect_format(path)
    try:
        if kind == "onnx":
            run = _load_onnx(path)
        else:
            run = _load_torch(path, kind, engine)
    except ModelFileError:
        raise
    except Exception as e:
        raise ModelFileError(f"{path}: cannot load as {kind} ({type(e).__name__}: {_first_line(e)})") from None
    _check_io(path, run)
    return run


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else ""


def _load_torch(path: str, kind: str, engine: str | None):
    import torch

    torch.set_num_threads(1)
    if kind == "checkpoint":
        from deepflight.policy.checkpoint import load_qnetwork

        module = load_qnetwork(path)
    else:
        engine = engine or default_engine()
        if engine not in torch.backends.quantized.supported_engines:
            raise ModelFileError(f"quantized engine {engine!r} is not available here "
                                 f"(have: {', '.join(torch.backends.quantized.supported_engines)})")
        # Quantized weights are packed for the engine active at load time, and run with it.
        torch.backends.quantized.engine = engine
        module = torch.jit.load(path, map_location="cpu").eval()

    def run(frames: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.from_numpy(np.ascontiguousarray(frames))).numpy()

    return run


def _load_onnx(path: str):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].type != "tensor(uint8)":
        found = ", ".join(f"{i.name}: {i.type} {i.shape}" for i in inputs)
        raise ModelFileError(f"{path}: ONNX model must take one uint8 tensor (N, 4, 84, 84); it takes {found}")
    name = inputs[0].name

    def run(frames: np.ndarray) -> np.ndarray:
        return session.run(None, {name: np.ascontiguousarray(frames)})[0]

    return run


def _check_io(path: str, run) -> None:
    try:
        out = run(np.zeros((1, *INPUT_SHAPE), np.uint8))
    except Exception as e:
        raise ModelFileError(f"{path}: model does not take uint8 (1, {IN_CHANNELS}, {FRAME_SIZE}, {FRAME_SIZE}) "
                             f"frames ({type(e).__name__}: {_first_line(e)})") from None
    out = np.asarray(out)
    if out.shape != (1, N_ACTIONS) or out.dtype != np.float32:
        raise ModelFileError(f"{path}: model gives {out.dtype} {out.shape} for one observation; "
                             f"expected float32 (1, {N_ACTIONS}) Q-values")
    if not np.all(np.isfinite(out)):
        raise ModelFileError(f"{path}: model gives non-finite Q-values")


class QPolicy:
    """Greedy policy over the Q-values of a model file: ``act(obs)`` is the argmax."""

    def __init__(self, path: str, engine: str | None = None):
        self.path = path
        self.name = os.path.basename(path)
        self.format = detect_format(path)
        self._run = load_model(path, engine)

    def reset(self, seed: int | None = None) -> None:
        pass  # greedy and stateless: the env supplies the frame stack

    def act(self, obs: np.ndarray) -> int:
        obs = np.asarray(obs)
        if obs.shape != INPUT_SHAPE or obs.dtype != np.uint8:
            raise ValueError(f"observation must be uint8 {INPUT_SHAPE}, got {obs.dtype} {obs.shape}")
        return int(np.argmax(self._run(obs[None])[0]))
