"""Model files, for the exporter, the evaluator and the onboard runner alike: the one home of
the model formats (their names, the file names ``deepflight export`` writes, the runtimes),
which format a file holds (read from its content, not its name), loading TorchScript and
ONNX on one CPU thread, each file's record of what it was built for, and the checks every
loaded model must pass.

The record (:func:`model_record`) is a small JSON object every exported file and every
training checkpoint carries: the observation the model takes and the action set its outputs
stand for, in order::

    {"format_version": 1,
     "observation": {"stack": 4, "height": 84, "width": 84, "dtype": "uint8"},
     "actions": {"n": 9, "yaw_rates_rad_s": [-0.800000011920929, ..., 0.800000011920929],
                 "forward_m_s": 1.0}}

TorchScript keeps it as the extra file ``deepflight.json`` (``torch.jit.load(path,
_extra_files=...)`` reads it back), ONNX as the metadata entry ``deepflight``, a checkpoint
under its ``record`` key. A model is flown only if its record is this build's
(:func:`check_model`): a network trained for another action table gives nine Q-values as
well, and only the record tells its actions apart from ours. A checkpoint written before
records is read by its ``n_actions`` and ``in_channels`` at the paper's rates and speed (the
only ones the trainer flew); an exported file without a record is refused, to be exported
again.

Python 3.6 compatible; imports torch, onnx or onnxruntime only when a file needs it.
"""
import json
import os
import zipfile

import numpy as np

from deepflight.common.actions import FORWARD_SPEED_M_S, N_ACTIONS, yaw_rate_of
from deepflight.common.observation import FRAME_SIZE, SHAPE as INPUT_SHAPE, STACK
from deepflight.common.sensors import DEFAULT_SENSOR, LASER_BEAMS, observation_shape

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

# The record: its keys in each format, and the version of its layout.
RECORD_VERSION = 1
RECORD_FILE = "deepflight.json"  # TorchScript: the archive's extra file
RECORD_KEY = "deepflight"  # ONNX: the metadata_props entry
CHECKPOINT_RECORD_KEY = "record"  # a checkpoint: the dict's key
OBSERVATION_DTYPE = "uint8"
_RATE_TOLERANCE = 1e-6  # rad/s: a float32 rate and its float64 neighbours are the same action


class ModelFileError(ValueError):
    """A model or checkpoint file that is missing, truncated, or of the wrong kind or shape."""


# -- integrity: export.json lists every exported file with its sha256 ----------------------------
MANIFEST_FILE = "export.json"  # written by `deepflight export` beside the files it lists
MAX_MANIFEST_BYTES = 4 << 20  # a manifest is a few kB: a larger one is not read at all


def sha256_file(path):
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stamp_manifest(folder, names, report=None):
    """Write ``folder``'s export.json: ``report`` (export's figures, or an existing manifest)
    with each of ``names``' sha256 and size added to its entry. Returns the manifest."""
    report = dict(report or {})
    for name in names:
        path = os.path.join(folder, name)
        entry = dict(report.get(name) or {})
        entry.update(sha256=sha256_file(path), bytes=os.path.getsize(path))
        report[name] = entry
    with open(os.path.join(folder, MANIFEST_FILE), "w") as f:
        json.dump(report, f, indent=1)
    return report


def verify_export(path):
    """Raise ModelFileError unless the file at ``path`` is listed in the export.json beside it
    with the sha256 it has now: a file damaged or changed after its export (a flipped bit on
    the way to the aircraft loads and flies otherwise) is refused before anything arms."""
    folder, name = os.path.split(os.path.abspath(path))
    manifest = os.path.join(folder, MANIFEST_FILE)
    if not os.path.isfile(manifest):
        raise ModelFileError("%s: no %s beside it to check the file against (`deepflight export` writes one; "
                             "copy it with the model)" % (path, MANIFEST_FILE))
    if os.path.getsize(manifest) > MAX_MANIFEST_BYTES:
        raise ModelFileError("%s: %s is %d bytes, not an export's manifest" % (path, manifest,
                                                                             os.path.getsize(manifest)))
    try:
        with open(manifest) as f:
            entry = json.load(f).get(name)
    except (OSError, ValueError, AttributeError) as e:
        raise ModelFileError("%s: %s is not readable (%s)" % (path, manifest, first_line(e)))
    want = entry.get("sha256") if isinstance(entry, dict) else None
    if not isinstance(want, str):
        raise ModelFileError("%s: not listed with a sha256 in %s: export it again (`deepflight export`)"
                             % (path, manifest))
    got = sha256_file(path)
    if got != want:
        raise ModelFileError("%s: sha256 %s… differs from %s's %s…: the file changed after its export "
                             "(damaged in the copy?); copy it again, or export it again" % (path, got[:12],
                                                                                            MANIFEST_FILE, want[:12]))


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


def check_io(path, run, fills=(0, 255), sensor=DEFAULT_SENSOR):
    """Raise ModelFileError unless ``run`` maps one all-``fill`` observation of ``sensor``'s
    shape (common/sensors.py) to finite float32 (1, 9). Every model passes it, whatever its
    record says (:func:`check_model`)."""
    shape = observation_shape(sensor)
    for fill in fills:
        try:
            out = np.asarray(run(np.full((1,) + shape, fill, np.uint8)))
        except Exception as e:
            raise ModelFileError("%s: the model does not take uint8 %s observations of the %s sensor (%s)"
                                 % (path, (1,) + shape, sensor, first_line(e)))
        if out.shape != (1, N_ACTIONS) or out.dtype != np.float32:
            raise ModelFileError("%s: the model gives %s %s for one observation; expected float32 (1, %d) Q-values"
                                 % (path, out.dtype, out.shape, N_ACTIONS))
        if not np.all(np.isfinite(out)):
            raise ModelFileError("%s: the model gives non-finite Q-values" % path)


# -- the record ------------------------------------------------------------------------------
def model_record(yaw_rates_rad_s=None, forward_m_s=FORWARD_SPEED_M_S, stack=STACK, height=FRAME_SIZE,
                 width=FRAME_SIZE, sensor=DEFAULT_SENSOR):
    """What a model expects, as a JSON-ready dict; the defaults are this build's: the action
    table of common/actions.py (output ``i`` is the Q-value of yaw rate ``yaw_rates_rad_s[i]``)
    and the observation of common/observation.py, from the ``rgb`` camera. A ``laser`` model's
    frames are 1 x 1081 (one scan); a record without a sensor (written before sensors) is rgb's."""
    if yaw_rates_rad_s is None:
        yaw_rates_rad_s = [yaw_rate_of(a) for a in range(N_ACTIONS)]
    if sensor == "laser":
        height, width = 1, LASER_BEAMS
    record = {"format_version": RECORD_VERSION,
              "observation": {"stack": int(stack), "height": int(height), "width": int(width),
                              "dtype": OBSERVATION_DTYPE},
              "actions": {"n": len(yaw_rates_rad_s), "yaw_rates_rad_s": [float(r) for r in yaw_rates_rad_s],
                          "forward_m_s": float(forward_m_s)}}
    if sensor != DEFAULT_SENSOR:  # rgb's record stays as it was, byte for byte
        record["sensor"] = sensor
    return record


def record_sensor(record):
    """The sensor a model's record names (``rgb`` for a record written before sensors)."""
    return record.get("sensor", DEFAULT_SENSOR)


def file_sensor(path):
    """The sensor the model file in ``path`` reads, from its record (ModelFileError if unreadable)."""
    return record_sensor(read_record(path))


def record_json(record):
    return json.dumps(record, sort_keys=True)


def checkpoint_record(state):
    """The record of a loaded checkpoint dict: its own, or, for one written before records,
    the one its ``n_actions`` and ``in_channels`` give at the paper's rates and speed."""
    if not isinstance(state, dict):
        return None
    if CHECKPOINT_RECORD_KEY in state:
        return state[CHECKPOINT_RECORD_KEY]
    n = int(state.get("n_actions", N_ACTIONS))
    return model_record([yaw_rate_of(a, n_actions=n) for a in range(n)], stack=int(state.get("in_channels", STACK)))


def _parse(path, text):
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    try:
        return json.loads(text)
    except ValueError as e:
        raise ModelFileError("%s: its deepflight record is not JSON (%s)" % (path, e))


def _torchscript_record(path):
    try:
        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if n.endswith("/extra/" + RECORD_FILE)]
            return _parse(path, z.read(names[0])) if names else None
    except (zipfile.BadZipFile, OSError) as e:
        raise ModelFileError("%s: truncated or damaged archive (%s)" % (path, e))


def _onnx_record(path):
    try:
        import onnx
    except ImportError:  # onboard images may carry onnxruntime without onnx
        onnx = None
    try:
        if onnx is not None:
            meta = {p.key: p.value for p in onnx.load(path, load_external_data=False).metadata_props}
        else:
            import onnxruntime as ort

            session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
            meta = session.get_modelmeta().custom_metadata_map
    except Exception as e:
        raise ModelFileError("%s: cannot read the ONNX model (%s)" % (path, first_line(e)))
    return _parse(path, meta[RECORD_KEY]) if RECORD_KEY in meta else None


def _checkpoint_record(path):
    import torch

    try:
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
        except TypeError:  # torch before 1.13 has no weights_only (and loads everything)
            state = torch.load(path, map_location="cpu")
    except Exception as e:
        raise ModelFileError("%s: not a readable checkpoint (%s)" % (path, first_line(e)))
    if not isinstance(state, dict):
        raise ModelFileError("%s: not a deepflight DQN checkpoint" % path)
    return checkpoint_record(state)


def read_record(path, fmt=None):
    """The record a model file of any format carries (``fmt``: its format, read from the file
    when None), or None for an exported file written before records."""
    fmt = fmt or file_format(path)
    if fmt in (TS, INT8, TORCHSCRIPT):
        return _torchscript_record(path)
    if fmt == ONNX:
        return _onnx_record(path)
    if fmt == CHECKPOINT:
        return _checkpoint_record(path)
    raise ModelFileError("%s: a %s file carries no deepflight record" % (path, fmt))


def _rates(rates):
    return "[%s]" % ", ".join("%.3g" % r for r in rates)


def _shape(obs):
    return "%s (%d, %d, %d)" % (obs["dtype"], obs["stack"], obs["height"], obs["width"])


def record_differences(record, expected=None, by="this build"):
    """What differs between a model's record and ``expected`` (default: this build's), one
    phrase each (empty: nothing). Raises ValueError (KeyError, TypeError) on a damaged record."""
    expected = expected or model_record()
    found = []
    act, want = record["actions"], expected["actions"]
    rates = [float(r) for r in act["yaw_rates_rad_s"]]
    if int(act["n"]) != len(rates):
        raise ValueError("n is %s but %d yaw rates are listed" % (act["n"], len(rates)))
    if len(rates) != want["n"] or any(abs(a - b) > _RATE_TOLERANCE for a, b in zip(rates, want["yaw_rates_rad_s"])):
        found.append("the model flies %d actions %s rad/s, %s flies %d %s rad/s"
                     % (len(rates), _rates(rates), by, want["n"], _rates(want["yaw_rates_rad_s"])))
    if abs(float(act["forward_m_s"]) - want["forward_m_s"]) > _RATE_TOLERANCE:
        found.append("the model was trained at %g m/s forward, %s flies %g m/s"
                     % (float(act["forward_m_s"]), by, want["forward_m_s"]))
    if record_sensor(record) != record_sensor(expected):
        found.append("the model reads the %s sensor, %s feeds it %s" % (record_sensor(record), by,
                                                                        record_sensor(expected)))
    obs, want_obs = record["observation"], expected["observation"]
    if any(obs[k] != want_obs[k] for k in ("stack", "height", "width", "dtype")):
        found.append("the model takes %s observations (%s frames of %sx%s), %s gives %s"
                     % (_shape(obs), obs["stack"], obs["height"], obs["width"], by, _shape(want_obs)))
    return found


def check_record(path, record, by="this build", expected=None):
    """Raise ModelFileError unless ``record`` (a model file's, from :func:`read_record`) is
    ``expected`` (default: this build's action table and observation); the message names the
    file, what differs and what to do."""
    if record is None:
        raise ModelFileError("%s: the file carries no record of the action set and observation it was built for "
                             "(exported before deepflight wrote one); export it again with `deepflight export "
                             "CHECKPOINT`" % path)
    try:
        version = int(record.get("format_version", 0))
        if version > RECORD_VERSION:
            raise ModelFileError("%s: its record is of format version %d, newer than this deepflight reads (%d): "
                                 "update deepflight here" % (path, version, RECORD_VERSION))
        found = record_differences(record, expected, by)
    except ModelFileError:
        raise
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise ModelFileError("%s: its deepflight record is damaged (%s: %s); export it again with `deepflight "
                             "export CHECKPOINT`" % (path, type(e).__name__, e))
    if found:
        raise ModelFileError("%s: %s; fly a model trained and exported for this action table and observation "
                             "(common/actions.py, common/observation.py), or this one with the deepflight it was "
                             "built for" % (path, "; ".join(found)))


def check_model(path, run, record, by="this build", sensor=DEFAULT_SENSOR):
    """The checks a loaded model passes before it flies or is evaluated, fed ``sensor``'s
    observations, in this order: a record that differs from this build's for that sensor
    (what the model was built for explains a wrong shape best: a model of another sensor is
    refused by name), the I/O (:func:`check_io`), then that there is a record at all."""
    expected = model_record(sensor=sensor)
    if record is not None:
        check_record(path, record, by, expected)
    check_io(path, run, sensor=sensor)
    check_record(path, record, by, expected)


# -- writing the record ----------------------------------------------------------------------
def save_torchscript(module, path, record):
    """``torch.jit.save`` with ``record`` as the archive's extra file."""
    import torch

    torch.jit.save(module, path, _extra_files={RECORD_FILE: record_json(record)})


def set_onnx_record(model, record):
    """Put ``record`` into an ``onnx.ModelProto``'s metadata, replacing an earlier one."""
    keep = [(p.key, p.value) for p in model.metadata_props if p.key != RECORD_KEY]
    del model.metadata_props[:]
    for key, value in keep + [(RECORD_KEY, record_json(record))]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value


def write_record(path, record):
    """Add ``record`` to a model file of any format in place, its weights untouched: TorchScript
    is loaded and saved again with the extra file (the archive's tensors and code are written
    as they were read), ONNX gets the metadata entry, a checkpoint the key. For files exported
    before records (tests/policy/test_model_record.py shows the outputs unchanged)."""
    import shutil
    import tempfile

    fmt = file_format(path)
    folder = tempfile.mkdtemp(prefix=".record-", dir=os.path.dirname(os.path.abspath(path)))
    tmp = os.path.join(folder, os.path.basename(path))  # the same name: TorchScript names its archive by it
    try:
        if fmt in (TS, INT8):
            import torch

            old = torch.backends.quantized.engine
            torch.backends.quantized.engine = quantized_engine()  # int8 weights are packed for it on load
            try:
                save_torchscript(torch.jit.load(path, map_location="cpu"), tmp, record)
            finally:
                torch.backends.quantized.engine = old
        elif fmt == ONNX:
            import onnx

            model = onnx.load(path)
            set_onnx_record(model, record)
            onnx.save(model, tmp)
        else:
            import torch

            state = torch.load(path, map_location="cpu", weights_only=False)
            state[CHECKPOINT_RECORD_KEY] = record
            torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
