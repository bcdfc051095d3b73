"""The exported Q-network behind one call, on whichever runtime the aircraft has.

Backends (``--backend``):

- ``ts``: float32 TorchScript (``dqn.ts``);
- ``int8``: int8 TorchScript (``dqn_int8.ts``), run with the qnnpack engine where torch has
  it (the engine the file was calibrated for, ARM's), else the one torch has;
- ``onnx``: ONNX Runtime (``dqn.onnx``);
- ``trt``: a TensorRT engine (``dqn_fp16.engine``, built on the device from ``dqn.onnx`` by
  ``deployment/jetson/build_trt_engine.sh``), run on the GPU through torch's CUDA buffers,
  where the ``tensorrt`` module and CUDA are present. Engines have no portable file
  signature: a ``.engine`` or ``.plan`` name marks one. ``auto`` never picks ``trt`` unless
  ``--model`` is the engine itself;
- ``auto``: the format the model file holds, or, when this machine lacks that runtime,
  the sibling file of another format that it can run.

A backend names a format: asked for ``int8`` with ``models/dqn.ts``, the runner flies
``models/dqn_int8.ts`` (and says so). Every model is checked before anything is armed
(:func:`deepflight.common.modelfile.check_model`), or :class:`ModelRefused` is raised: its
record must hold this runner's action table and observation (a TensorRT engine's is the
record of the ``dqn.onnx`` it was built from, beside it), and a dummy ``uint8 (1, 4, 84,
84)`` pass must give ``float32 (1, 9)`` finite Q-values. Then a few passes warm the runtime
up. One thread. The formats, their file names and runtimes have their home in
:mod:`deepflight.common.modelfile`.

Python 3.6 compatible; imports torch or onnxruntime only when a backend needs it, never
the trainer.
"""
import os
import time

import numpy as np

from deepflight.common import modelfile
from deepflight.common.actions import N_ACTIONS  # noqa: F401  (check_cli reads it from here)
from deepflight.common.modelfile import (CHECKPOINT, ENGINE_SUFFIXES, FILE_NAMES, INT8, ONNX, RUNNER_FORMATS,
                                         RUNTIMES, TRT, TS, ModelFileError, first_line, quantized_engine)
from deepflight.common.observation import SHAPE
from deepflight.common.sensors import DEFAULT_SENSOR, check_sensor, observation_shape

ONE_SAMPLE = (1,) + SHAPE  # a batch of one observation
AUTO = "auto"
BACKENDS = (AUTO,) + RUNNER_FORMATS
BY = "this runner"  # who flies, in the record check's messages
__all__ = ["BACKENDS", "ModelRefused", "Policy", "available", "file_format", "quantized_engine", "resolve"]


class ModelRefused(ModelFileError):
    """The model file cannot fly: it does not load or has the wrong input/output shape."""


def file_format(path):
    """``ts``, ``int8``, ``onnx`` or ``trt`` (an engine, by its name); ModelRefused otherwise."""
    if path.endswith(ENGINE_SUFFIXES) and os.path.isfile(path):
        return TRT
    try:
        fmt = modelfile.file_format(path)
    except ModelFileError as e:
        raise ModelRefused(str(e))
    if fmt == CHECKPOINT:
        raise ModelRefused("%s: a training checkpoint, not a model the runner flies: run `deepflight export` "
                           "first" % path)
    return fmt


def _have(module):
    try:
        __import__(module)
        return True
    except ImportError:
        return False


def _runtime(fmt):
    return RUNTIMES[fmt]


def available(fmt):
    """Whether this machine has the runtime for format ``fmt`` (TensorRT: and CUDA through torch)."""
    if fmt == TRT:
        if not (_have("tensorrt") and _have("torch")):
            return False
        import torch

        return bool(torch.cuda.is_available())
    return _have(_runtime(fmt))


def sibling(path, fmt):
    """The file of format ``fmt`` exported beside ``path`` (``deepflight export`` names)."""
    return os.path.join(os.path.dirname(os.path.abspath(path)), FILE_NAMES[fmt])


def resolve(path, backend=AUTO):
    """(file, format) the runner will fly for ``--model path --backend backend``."""
    if backend not in BACKENDS:
        raise ModelRefused("unknown backend %r (choose from %s)" % (backend, ", ".join(BACKENDS)))
    fmt = file_format(path)
    if backend == AUTO:
        if available(fmt):
            return path, fmt
        for other in (ONNX, TS, INT8):
            alt = sibling(path, other)
            if other != fmt and available(other) and os.path.isfile(alt):
                return alt, file_format(alt)
        raise ModelRefused("%s: needs %s, which is not installed, and no sibling model this machine can run"
                           % (path, _runtime(fmt)))
    if fmt != backend:
        alt = sibling(path, backend)
        if not os.path.isfile(alt):
            raise ModelRefused("%s holds a %s model; backend %s needs %s, which does not exist"
                               % (path, fmt, backend, alt))
        path, fmt = alt, file_format(alt)
        if fmt != backend:
            raise ModelRefused("%s holds a %s model, not %s" % (path, fmt, backend))
    if not _have(_runtime(fmt)):
        raise ModelRefused("backend %s needs %s, which is not installed" % (backend, _runtime(fmt)))
    if fmt == TRT and not available(TRT):
        raise ModelRefused("backend trt needs CUDA, which torch does not see here")
    return path, fmt


def _load_trt(path, sample=ONE_SAMPLE):
    """A deserialized engine run on torch's CUDA stream; float32 input (0..255, as the ONNX's uint8)
    of the shape ``sample`` (a batch of one observation of the model's sensor)."""
    import tensorrt as trt
    import torch

    logger = trt.Logger(trt.Logger.WARNING)
    with open(path, "rb") as f:
        engine = trt.Runtime(logger).deserialize_cuda_engine(f.read())
    if engine is None:
        raise ModelRefused("%s: TensorRT %s cannot deserialize it (built by another TensorRT version or "
                           "on another GPU? rebuild it on this device)" % (path, trt.__version__))
    context = engine.create_execution_context()
    torch_dtype = {trt.float32: torch.float32, trt.float16: torch.float16}
    if hasattr(engine, "num_io_tensors"):  # TensorRT >= 8.5 names its tensors
        names = [engine.get_tensor_name(i) for i in range(engine.num_io_tensors)]
        inputs = [n for n in names if engine.get_tensor_mode(n) == trt.TensorIOMode.INPUT]
        outputs = [n for n in names if n not in inputs]
        dtype_of = engine.get_tensor_dtype
    else:  # TensorRT 8.2 (JetPack 4.6): bindings by index
        names = [engine.get_binding_name(i) for i in range(engine.num_bindings)]
        inputs = [n for i, n in enumerate(names) if engine.binding_is_input(i)]
        outputs = [n for n in names if n not in inputs]

        def dtype_of(name):
            return engine.get_binding_dtype(names.index(name))
    if len(inputs) != 1 or len(outputs) != 1:
        raise ModelRefused("%s: expected one input and one output, the engine has %s" % (path, names))
    for n in names:
        if dtype_of(n) not in torch_dtype:
            raise ModelRefused("%s: tensor %s is %s; build the engine with float32 I/O "
                               "(build_trt_engine.sh does)" % (path, n, dtype_of(n)))
    x = torch.zeros(sample, dtype=torch_dtype[dtype_of(inputs[0])], device="cuda")
    y = torch.zeros((1, N_ACTIONS), dtype=torch_dtype[dtype_of(outputs[0])], device="cuda")
    stream = torch.cuda.current_stream()
    if hasattr(engine, "num_io_tensors"):
        context.set_input_shape(inputs[0], sample)
        context.set_tensor_address(inputs[0], x.data_ptr())
        context.set_tensor_address(outputs[0], y.data_ptr())

        def execute():
            return context.execute_async_v3(stream.cuda_stream)
    else:
        i_in = names.index(inputs[0])
        if -1 in tuple(engine.get_binding_shape(i_in)):
            context.set_binding_shape(i_in, sample)
        bindings = [0] * len(names)
        bindings[i_in], bindings[names.index(outputs[0])] = x.data_ptr(), y.data_ptr()

        def execute():
            return context.execute_async_v2(bindings, stream.cuda_stream)

    def run(frames):
        x.copy_(torch.from_numpy(np.ascontiguousarray(frames, dtype=np.uint8)))
        if not execute():
            raise RuntimeError("TensorRT execution failed")
        return y.float().cpu().numpy()  # .cpu() waits for the stream

    return run


_LOADERS = {ONNX: modelfile.load_onnx, TRT: _load_trt, TS: modelfile.load_torchscript,
            INT8: modelfile.load_torchscript}


def record_of(path, fmt):
    """The record of the model file ``path`` of format ``fmt``; an engine's is that of the
    ``dqn.onnx`` beside it (build_trt_engine.sh builds it from that file, into its folder)."""
    if fmt != TRT:
        return modelfile.read_record(path, fmt)
    onnx_path = sibling(path, ONNX)
    if not os.path.isfile(onnx_path):
        raise ModelRefused("%s: a TensorRT engine carries no record of the action set and observation it was "
                           "built for; the runner reads it from the %s it was built from, which is not beside "
                           "it (keep them together, as build_trt_engine.sh leaves them)" % (path, onnx_path))
    return modelfile.read_record(onnx_path, modelfile.file_format(onnx_path))


class Policy(object):
    """``q_values(obs)`` and ``act(obs)`` for an observation stack of ``sensor``'s
    (``uint8 (4, 84, 84)`` for rgb and depth, ``(4, 1081)`` for laser); a model whose record
    names another sensor is refused (:class:`ModelRefused`, naming both)."""

    def __init__(self, path, backend=AUTO, warmup=20, sensor=DEFAULT_SENSOR):
        self.requested = path
        self.sensor = check_sensor(sensor)
        self.sample_shape = (1,) + observation_shape(sensor)
        self.path, self.format = resolve(path, backend)
        try:
            # first the file is the one exported (export.json's sha256; a TensorRT engine is built
            # here from the ONNX file, which is checked when it is built and read for its record)
            modelfile.verify_export(self.path if self.format != TRT else sibling(self.path, ONNX))
            self.record = record_of(self.path, self.format)
            try:
                self._run = (_load_trt(self.path, self.sample_shape) if self.format == TRT
                             else _LOADERS[self.format](self.path))
            except ModelFileError:
                raise
            except Exception as e:
                raise ModelRefused("%s: cannot load as %s (%s)" % (self.path, self.format, first_line(e)))
            modelfile.check_model(self.path, self._run, self.record, BY, sensor)
        except ModelRefused:
            raise
        except ModelFileError as e:
            raise ModelRefused(str(e))
        self.engine = quantized_engine() if self.format == INT8 else None
        t0 = time.perf_counter()
        dummy = np.zeros(self.sample_shape, np.uint8)
        for _ in range(warmup):
            self._run(dummy)
        self.warmup_ms = (time.perf_counter() - t0) * 1e3 / max(1, warmup)

    def describe(self):
        extra = " (%s engine)" % self.engine if self.engine else ""
        sensor = "" if self.sensor == DEFAULT_SENSOR else ", %s sensor" % self.sensor
        return "%s on %s%s%s" % (self.path, self.format, extra, sensor)

    def q_values(self, obs):
        return self._run(np.ascontiguousarray(obs, dtype=np.uint8).reshape(self.sample_shape))[0]

    def act(self, obs):
        return int(np.argmax(self.q_values(obs)))
