"""Export a trained Q-network for the onboard computer (issue 4, SPEC §2): three files, each verified.

* ``dqn.ts`` — scripted float32 TorchScript. Input ``uint8 (N, 4, 84, 84)``, output
  ``float32 (N, 9)``; loads with plain ``torch.jit.load``, no deepflight needed. torch 1.10
  (JetPack 4.6, Jetson TX2) reads archives up to file format version 6, so the version
  record of the written archive is read back and anything above 6 is refused.
* ``dqn_int8.ts`` — eager-mode static int8 (a laser checkpoint's scan network too: quantized
  Conv1d; where its argmax misses the gate the export writes the float files only, says so,
  and ``export.json`` records the figures with ``"written": false``, as issue 29 allows): conv+ReLU and linear+ReLU fused, activations
  calibrated on real simulator frames, qnnpack qconfig (ARM). The 1/255 scaling stays in the
  model, so the file takes the same raw uint8 frames, and its input is quantized with scale
  1/255 and zero point 0, which holds every frame value exactly. Before calibration each
  ReLU layer's output channels are rescaled to more even ranges (:func:`equalize_activations`;
  the same function, computed by other weights), and each int8 layer's weights are rounded to
  their grid by AdaRound (:func:`adaround_weights`) instead of to the nearest step. The last layer (512 -> 9) stays float:
  Q-values share a large common part and differ by small action gaps, and 8 bits over the
  whole Q range would round those gaps away; it costs 4.6 k multiply-adds of 3.3 M.
  ``--int8-float-hidden`` keeps the hidden layer (3136 -> 512, 1.6 M of the 1.7 M weights)
  float as well: only the convolutions are int8, the file is about 4x larger, and its argmax
  misses the float32 one less often (the misses are near-ties of two Q-values).
  ``--int8-float-conv3`` keeps the third convolution (64 -> 64, 3x3) float too: only the first
  two convolutions are int8, 6.0 M of the 9.3 M multiply-adds. Its output is the last int8
  activation before the Q-values, and 8 bits there are what flips the remaining near-ties.
  Verified under qnnpack, the engine the file is made for and the one deepflight loads it
  with on every machine (x86 torch has it too): the argmax agrees with the float32 network
  on at least ``INT8_MIN_AGREEMENT`` of held-out frames. The fbgemm (x86) figure is
  measured and reported, not required: fbgemm adds pairs of 8-bit products in 16 bits, which
  activations over the full 0-255 range (what qnnpack wants) can saturate.
* ``dqn.onnx`` — opset 13 (TensorRT 8.2 on JetPack 4.6 takes <= 13) from the TorchScript-based
  exporter (``dynamo=False``; the dynamo exporter starts at opset 18), dynamic batch axis.
  Verified with onnxruntime against the TorchScript file at batch 1 and batch 8.

Calibration frames come from forests of seeds ``CALIBRATION_SEED_BASE`` up in the looks
training flies (``plain`` and ``randomized``), held-out frames from ``HELDOUT_SEED_BASE`` up,
in both forests of SPEC §1 and every look, ``unseen`` included (an equal share from each,
agreement reported per forest and look, and required in every look), flown by the network
with 30 % random actions: both apart from training seeds (below 1 000 000) and
evaluation seeds (from 1 000 000). Everything is written into a temporary folder inside the
output folder and moved into place only when every check passed, so a failed export leaves
no partial files. ``export.json`` records the verification figures.

Each file carries the checkpoint's model record (the action table and observation the
network was trained for; :mod:`deepflight.common.modelfile`): TorchScript as the extra file
``deepflight.json``, ONNX in its metadata. A checkpoint whose record is not this build's is
refused, as the runner and the evaluator would refuse its files.
"""
from __future__ import annotations

import contextlib
import copy
import os
import re
import shutil
import tempfile
import zipfile

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from deepflight.common.looks import LOOKS, TRAINING_LOOKS
from deepflight.common.modelfile import (CHECKPOINT, EXPORTED, FILE_NAMES, MANIFEST_FILE, check_record, model_record,
                                         read_record, record_sensor, save_torchscript, set_onnx_record,
                                         stamp_manifest)
from deepflight.common.sensors import DEFAULT_SENSOR, observation_shape
from deepflight.common.seeds import CALIBRATION_SEED_BASE, HELDOUT_SEED_BASE
from deepflight.policy.checkpoint import ModelFileError, load_qnetwork
from deepflight.policy.network import FRAME_SIZE, IN_CHANNELS, N_ACTIONS, QNetwork

TS_MAX_FILE_VERSION = 6  # the newest TorchScript file format torch 1.10 reads
ONNX_OPSET = 13  # the newest opset TensorRT 8.2 (JetPack 4.6) accepts
INT8_MIN_AGREEMENT = 0.99
INT8_ENGINE = "qnnpack"  # the quantized engine dqn_int8.ts is made and verified for
ONNX_MAX_ABS_DIFF = 1e-4
TS_MAX_ABS_DIFF = 1e-5  # scripted copy against the eager network: the same arithmetic
ONNX_BATCHES = (1, 8)

TS_FILE, INT8_FILE, ONNX_FILE = (FILE_NAMES[f] for f in EXPORTED)
REPORT_FILE = MANIFEST_FILE
FILES = (TS_FILE, INT8_FILE, ONNX_FILE, REPORT_FILE)
BY = "this deepflight"  # who flies, in the record check's messages


class ExportError(RuntimeError):
    """An export that could not be written or did not pass its own verification."""


# -- TorchScript archives --------------------------------------------------------------------
_VERSION_RECORD = re.compile(r"^[^/]+/(\.data/)?version$")


def torchscript_file_version(path: str) -> int:
    """The file format version an archive declares (``<archive>/.data/version`` or ``<archive>/version``)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if _VERSION_RECORD.match(n)]
            if not names:
                raise ModelFileError(f"{path}: TorchScript archive has no version record")
            # Newer writers keep the record under .data/; prefer it when both exist.
            name = sorted(names, key=lambda n: "/.data/" not in n)[0]
            text = z.read(name).decode("ascii", "replace").strip()
    except (zipfile.BadZipFile, OSError) as e:
        raise ModelFileError(f"{path}: not a readable TorchScript archive ({e})") from None
    try:
        return int(text)
    except ValueError:
        raise ModelFileError(f"{path}: version record {text!r} is not an integer") from None


def check_torchscript_version(path: str, max_version: int = TS_MAX_FILE_VERSION) -> int:
    v = torchscript_file_version(path)
    if v > max_version:
        raise ExportError(f"{path}: TorchScript file format version {v} is newer than {max_version}, "
                          f"the newest torch 1.10 (Jetson TX2, JetPack 4.6) reads")
    return v


@contextlib.contextmanager
def quantized_engine(name: str):
    """Run with ``torch.backends.quantized.engine`` set to ``name``; packed weights are built
    for the engine active when a quantized module is created or a file is loaded."""
    if name not in torch.backends.quantized.supported_engines:
        raise ExportError(f"quantized engine {name!r} is not available in this torch build "
                          f"(have: {', '.join(torch.backends.quantized.supported_engines)})")
    old = torch.backends.quantized.engine
    torch.backends.quantized.engine = name
    try:
        yield
    finally:
        torch.backends.quantized.engine = old


# -- frames from the simulator ---------------------------------------------------------------
def collect_frames(net: nn.Module, count: int, seed_base: int, stride: int = 3, epsilon: float = 0.3,
                   max_episode_steps: int = 200, forests=None, looks=TRAINING_LOOKS,
                   sensor: str = DEFAULT_SENSOR) -> np.ndarray:
    """``count`` observations ``uint8 (count, 4, 84, 84)`` (a laser's ``(count, 4, 1081)``) of
    ``sensor`` from rollouts in fresh forests.

    The network flies (greedy, with ``epsilon`` random actions), so the frames are the ones it
    meets in flight, mixed with what off-policy actions lead to; every ``stride``-th step is
    kept, so neighbouring frames are less alike. Episode ``k`` flies the forest of seed
    ``seed_base + k`` of the named forest and look ``(forests × looks)[k mod n]`` (default: every
    forest of SPEC §1 in the looks training flies, so the frames come from all of them).
    """
    from deepflight.sim.config import FORESTS
    from deepflight.sim.env import ForestEnv

    envs = [ForestEnv(forest=name, looks=look, sensor=sensor) for name in (forests or list(FORESTS)) for look in looks]
    frames = []
    try:
        for k in range(10 * count + 10):
            seed = seed_base + k
            env = envs[k % len(envs)]
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            for step in range(max_episode_steps):
                if step % stride == 0:
                    frames.append(obs)
                    if len(frames) == count:
                        return np.stack(frames)
                if rng.random() < epsilon:
                    action = int(rng.integers(N_ACTIONS))
                else:
                    with torch.no_grad():
                        action = int(net(torch.from_numpy(obs[None])).argmax(1))
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
    finally:
        for env in envs:
            env.close()
    raise ExportError(f"collected only {len(frames)} of {count} frames")  # unreachable in practice


def heldout_frames(net: nn.Module, count: int, sensor: str = DEFAULT_SENSOR) -> dict:
    """The export's held-out frames, ``{"forest/look": frames}``: ``count`` in all, an equal
    share from each forest of SPEC §1 in each look, ``unseen`` included (seeds
    ``HELDOUT_SEED_BASE`` up)."""
    from deepflight.sim.config import FORESTS

    groups = [(forest, look) for forest in FORESTS for look in LOOKS]
    return {f"{forest}/{look}": collect_frames(net, count // len(groups) + (i < count % len(groups)),
                                               HELDOUT_SEED_BASE, forests=[forest], looks=(look,), sensor=sensor)
            for i, (forest, look) in enumerate(groups)}


# -- int8 --------------------------------------------------------------------------------------
class Int8QNetwork(nn.Module):
    """The QNetwork laid out for eager-mode static quantization: quant stub after the 1/255
    scaling, the int8 trunk, dequant stub, then the float output layer. With
    ``float_hidden`` the hidden layer (Linear 3136 -> 512 and its ReLU) sits after the dequant
    stub and stays float too; with ``float_conv3`` (which implies ``float_hidden``) so does the
    third convolution (and its ReLU and the flattening)."""

    def __init__(self, net: QNetwork, float_hidden: bool = False, float_conv3: bool = False):
        super().__init__()
        float_hidden = float_hidden or float_conv3
        self.quant = torch.ao.quantization.QuantStub()
        self.features = copy.deepcopy(net.features[:FLOAT_CONV3_FROM] if float_conv3 else net.features)
        self.float_features = copy.deepcopy(net.features[FLOAT_CONV3_FROM:]) if float_conv3 else nn.Identity()
        hidden = copy.deepcopy(net.head[:2])  # Linear(3136, 512), ReLU
        self.hidden = nn.Identity() if float_hidden else hidden
        self.dequant = torch.ao.quantization.DeQuantStub()
        self.float_hidden = hidden if float_hidden else nn.Identity()
        self.out = copy.deepcopy(net.head[2])  # Linear(512, n_actions), float

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = self.quant(frames.float() * (1.0 / 255.0))
        return self.out(self.float_hidden(self.float_features(self.dequant(self.hidden(self.features(x))))))


# ReLU layers whose output channels are rescaled before quantization, each with the layer
# that reads them (indices into QNetwork.features / .head), and the exponent and bound of the
# rescaling; see equalize_activations.
EQUALIZED_PAIRS = (("features", 0, "features", 2), ("features", 2, "features", 4), ("head", 0, "head", 2))
EQUALIZE_ALPHA = 0.5
EQUALIZE_MAX_SCALE = 32.0
FLOAT_CONV3_FROM = 4  # QNetwork.features[4:]: the third convolution, its ReLU and the flattening
ADAROUND_ITERATIONS = 1000  # optimizer steps per layer (0: round to nearest)
ADAROUND_BATCH = 32


def equalize_activations(net: QNetwork, calibration: np.ndarray, alpha: float = EQUALIZE_ALPHA,
                         max_scale: float = EQUALIZE_MAX_SCALE) -> QNetwork:
    """A copy of ``net`` that computes the same function with more even activation ranges.

    An int8 activation tensor has one scale for all its channels, so a channel whose outputs
    stay small on the calibration frames keeps only a few of the 256 levels. Since
    ReLU(s x) = s ReLU(x) for s > 0, output channel c of a ReLU layer can be multiplied by
    s_c and the matching input weights of the next layer divided by s_c without changing the
    network (cross-layer equalization, Nagel et al. 2019). Here s_c = (max over channels of the
    largest calibration activation / channel c's largest)^alpha, at most ``max_scale``: alpha
    0.5 splits the spread between the activation and the next layer's weights (which are
    quantized per output channel, so their input columns share a scale), as SmoothQuant does.
    """
    net = copy.deepcopy(net).eval()
    with torch.no_grad():
        for src_seq, src, dst_seq, dst in EQUALIZED_PAIRS:
            a, b = getattr(net, src_seq)[src], getattr(net, dst_seq)[dst]
            peak = torch.zeros(a.out_channels if isinstance(a, (nn.Conv1d, nn.Conv2d)) else a.out_features)
            for batch in np.array_split(calibration, max(1, len(calibration) // 64)):
                x = torch.from_numpy(batch).float() * (1.0 / 255.0)
                if src_seq == "head":
                    x = net.features(x)
                    y = torch.relu(a(x))
                else:
                    y = torch.relu(a(net.features[:src](x)))
                dims = (0,) + tuple(range(2, y.dim()))  # every axis but the channels
                peak = torch.maximum(peak, y.amax(dim=dims))
            scale = (peak.max() / peak.clamp_min(1e-12)) ** alpha
            scale = scale.clamp(1.0, max_scale)
            shape = (-1,) + (1,) * (a.weight.dim() - 1)
            a.weight.mul_(scale.view(shape))
            a.bias.mul_(scale)
            b.weight.div_(scale.view((1, -1) + (1,) * (b.weight.dim() - 2)))
    return net


def _int8_step(weight: torch.Tensor) -> torch.Tensor:
    """The per-output-channel step of a symmetric int8 weight grid, as the export's weight
    observer (per-channel symmetric, qint8 -128..127) computes it: the channel's largest
    magnitude over 127.5."""
    return weight.abs().amax(dim=tuple(range(1, weight.dim())), keepdim=True).clamp_min(1e-12) / 127.5


# AdaRound's grid for the weights other than each channel's peak: -127..127 steps. The peak is
# 127.5 steps by the step's definition, and a weight rounded to -128 would outgrow it, so the
# observer would derive another step for that channel (run Q's network has such a weight).
ADAROUND_LEVEL = 127


def _adaround_layer(layer: nn.Module, inputs: torch.Tensor, iterations: int, seed: int) -> torch.Tensor:
    """AdaRound (Nagel et al. 2020) for one layer: whether each weight rounds down or up on its
    int8 grid, chosen to reproduce the layer's float outputs on ``inputs``. A soft rounding
    variable per weight (a rectified sigmoid) is optimized for the layer's output error plus
    a term that pushes each variable to 0 or 1, whose exponent anneals from 20 to 2 after the
    first 20 % of the steps; then each is rounded. Each weight moves less than one step. Each
    channel's largest-magnitude weight keeps its float value, so the observer derives the same
    step from the rounded weights and quantizes every other one to the chosen integer."""
    if isinstance(layer, (nn.Conv1d, nn.Conv2d)):
        conv = F.conv1d if isinstance(layer, nn.Conv1d) else F.conv2d

        def forward(x, w):
            return conv(x, w, layer.bias, layer.stride, layer.padding)
    else:
        def forward(x, w):
            return F.linear(x, w, layer.bias)
    w = layer.weight.detach()
    step = _int8_step(w)
    low = torch.floor(w / step)
    zeta, gamma = 1.1, -0.1  # the rectified sigmoid's stretch
    p = (((w / step - low).clamp(0.01, 0.99)) - gamma) / (zeta - gamma)
    v = torch.log(p / (1 - p)).requires_grad_(True)  # starts at the float weight

    def soft():
        return torch.clamp(torch.sigmoid(v) * (zeta - gamma) + gamma, 0.0, 1.0)

    with torch.no_grad():
        target = forward(inputs, w)
    opt = torch.optim.Adam([v], lr=1e-2)
    gen = torch.Generator().manual_seed(seed)
    for it in range(iterations):
        batch = torch.randint(0, len(inputs), (min(ADAROUND_BATCH, len(inputs)),), generator=gen)
        out = forward(inputs[batch], step * torch.clamp(low + soft(), -ADAROUND_LEVEL, ADAROUND_LEVEL))
        loss = ((out - target[batch]) ** 2).flatten(1).sum(1).mean()
        frac = it / iterations
        if frac >= 0.2:
            beta = 20.0 - 18.0 * (frac - 0.2) / 0.8
            loss = loss + 0.01 * (1 - (2 * soft() - 1).abs() ** beta).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        rounded = (step * torch.clamp(low + (soft() >= 0.5).float(), -ADAROUND_LEVEL, ADAROUND_LEVEL)).flatten(1)
        flat = w.flatten(1)
        rows = torch.arange(len(flat))
        peak = flat.abs().argmax(1)
        rounded[rows, peak] = flat[rows, peak]
        return rounded.view_as(w)


def adaround_weights(net: QNetwork, calibration: np.ndarray, float_hidden: bool = False,
                     iterations: int = ADAROUND_ITERATIONS, float_conv3: bool = False) -> QNetwork:
    """A copy of ``net`` whose int8 layers' weights (the convolutions, and the hidden layer
    unless ``float_hidden``) lie on their int8 grids as AdaRound chose, layer by layer on the
    calibration frames. Rounding each weight to its nearest step is the best choice for each
    weight alone but not for the layer's output, where the errors add up: the stage-3
    networks' int8 copies lost 1.15 % of their argmaxes to the weights alone that way, 0.15 %
    with AdaRound. ``iterations`` 0 returns ``net`` unchanged."""
    net = copy.deepcopy(net).eval()
    if iterations <= 0:
        return net
    convs = (0, 2) if float_conv3 else (0, 2, 4)
    layers = [(net.features, i) for i in convs] + ([] if float_hidden or float_conv3 else [(net.head, 0)])
    x = torch.from_numpy(calibration).float() * (1.0 / 255.0)
    for seq, i in layers:
        with torch.no_grad():  # the inputs come through the layers before, already rounded
            inputs = seq[:i](x) if seq is net.features else net.features(x)
        rounded = _adaround_layer(seq[i], inputs, iterations, seed=i)
        with torch.no_grad():
            seq[i].weight.copy_(rounded)
    return net


def quantize_int8(net: QNetwork, calibration: np.ndarray, float_hidden: bool = False,
                  adaround_iterations: int = ADAROUND_ITERATIONS, float_conv3: bool = False) -> nn.Module:
    """A static int8 copy of ``net`` calibrated on ``calibration`` frames, scripted; with
    ``float_hidden`` only the convolutions are int8, with ``float_conv3`` only the first two."""
    import warnings

    tq = torch.ao.quantization
    even = equalize_activations(net, calibration)
    float_hidden = float_hidden or float_conv3
    model = Int8QNetwork(adaround_weights(even, calibration, float_hidden, adaround_iterations, float_conv3),
                         float_hidden, float_conv3).eval()
    fused = [["features.0", "features.1"], ["features.2", "features.3"]] + ([] if float_conv3 else [["features.4", "features.5"]])
    tq.fuse_modules(model, fused if float_hidden else fused + [["hidden.0", "hidden.1"]], inplace=True)
    # qnnpack-compatible qconfig: 8-bit activations with min/max ranges (ReLU outputs are
    # mostly zeros, which pulls a histogram observer's range in and clips the large
    # activations that decide Q) and per-channel symmetric weights, which qnnpack runs since
    # torch 1.7 (so torch 1.10 on JetPack 4.6 does). Per-channel weights raised the argmax
    # agreement of a 50 k-step checkpoint from 96.2 % to 98.5 % of held-out frames.
    model.qconfig = tq.QConfig(activation=tq.MinMaxObserver.with_args(reduce_range=False),
                               weight=tq.default_per_channel_weight_observer)
    # The input is a uint8 frame over 255: scale 1/255 and zero point 0 hold it exactly,
    # where a calibrated range (frames peak at 230) would round every pixel.
    model.quant.qconfig = tq.QConfig(
        activation=tq.FixedQParamsObserver.with_args(scale=1.0 / 255.0, zero_point=0, dtype=torch.quint8,
                                                     quant_min=0, quant_max=255),
        weight=tq.default_per_channel_weight_observer)
    model.out.qconfig = None
    model.float_hidden.qconfig = None
    model.float_features.qconfig = None
    with warnings.catch_warnings(), quantized_engine(INT8_ENGINE):
        warnings.filterwarnings("ignore", message=".*(migrate|torchao|deprecat).*")
        tq.prepare(model, inplace=True)
        with torch.no_grad():
            for batch in np.array_split(calibration, max(1, len(calibration) // 64)):
                model(torch.from_numpy(batch))
        tq.convert(model, inplace=True)
        return torch.jit.script(model)


# -- the export --------------------------------------------------------------------------------
def _q(model, frames: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return model(torch.from_numpy(frames)).numpy()


def _check_output_dir(out_dir: str) -> bool:
    """Make sure ``out_dir`` can take the files; returns whether it was created here."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ExportError(f"cannot write to {out_dir}: it is a file, not a folder")
    created = False
    if not os.path.isdir(out_dir):
        try:
            os.makedirs(out_dir)
            created = True
        except OSError as e:
            raise ExportError(f"cannot create output folder {out_dir}: {e.strerror}") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise ExportError(f"cannot write to {out_dir}: permission denied")
    return created


def load_exportable(checkpoint: str) -> QNetwork:
    """The checkpoint's network (its sensor's: QNetwork for rgb and depth, ScanQNetwork for
    laser), refused unless it has the exported shape (4 frames in, 9 out) and its record is
    this build's action table and observation of the sensor it names."""
    net = load_qnetwork(checkpoint)
    record = read_record(checkpoint, CHECKPOINT)
    sensor = record_sensor(record) if isinstance(record, dict) else DEFAULT_SENSOR
    if net.head[2].out_features != N_ACTIONS or net.features[0].in_channels != IN_CHANNELS:
        what = "scans of 1081 beams" if sensor == "laser" else f"frames of {FRAME_SIZE}x{FRAME_SIZE}"
        raise ModelFileError(f"{checkpoint}: network has {net.features[0].in_channels} input frames and "
                             f"{net.head[2].out_features} actions; the exported model must take "
                             f"{IN_CHANNELS} {what} and give {N_ACTIONS} Q-values")
    check_record(checkpoint, record, BY, model_record(sensor=sensor))
    return net


def export(checkpoint: str, out_dir: str, *, calibration_frames: int = 300, heldout_frames: int = 500,
           min_int8_agreement: float = INT8_MIN_AGREEMENT, int8_float_hidden: bool = False,
           adaround_iterations: int = ADAROUND_ITERATIONS, int8_float_conv3: bool = False, log=print) -> dict:
    """Write and verify ``dqn.ts``, ``dqn_int8.ts``, ``dqn.onnx`` (each with the checkpoint's
    record) and ``export.json`` into ``out_dir``.

    Returns the report written to ``export.json``. Raises ModelFileError for a bad checkpoint
    and ExportError for an unwritable folder or a failed verification; either way no file is
    left behind (existing files from an earlier export stay as they were).
    """
    if calibration_frames < 16 or heldout_frames < max(ONNX_BATCHES):
        raise ExportError(f"need at least 16 calibration and {max(ONNX_BATCHES)} held-out frames")
    if not 0 <= adaround_iterations <= 100_000:
        raise ExportError(f"AdaRound iterations {adaround_iterations}: must be in [0, 100000] (0: nearest rounding)")
    net = load_exportable(checkpoint)  # before touching the disk
    record = read_record(checkpoint, CHECKPOINT)
    sensor = record_sensor(record)
    created = _check_output_dir(out_dir)
    try:
        tmp = tempfile.mkdtemp(prefix=".export-", dir=out_dir)
    except OSError as e:
        raise ExportError(f"cannot write to {out_dir}: {e.strerror}") from None
    try:
        report = _export_into(net, record, tmp, calibration_frames, heldout_frames, min_int8_agreement,
                              int8_float_hidden or int8_float_conv3, int8_float_conv3,
                              adaround_iterations, log, sensor)
        report["checkpoint"] = os.path.abspath(checkpoint)
        # each file's sha256: the runner and onboard-check refuse a file that no longer has it
        report = stamp_manifest(tmp, [n for n in (TS_FILE, INT8_FILE, ONNX_FILE) if os.path.exists(os.path.join(tmp, n))],
                                report)
        for name in FILES:
            if name == INT8_FILE and not os.path.exists(os.path.join(tmp, name)):  # depth, laser: int8 missed its gate
                stale = os.path.join(out_dir, name)  # an earlier export's int8 would fly with the new float files
                if os.path.exists(stale):
                    os.remove(stale)
                continue
            os.replace(os.path.join(tmp, name), os.path.join(out_dir, name))
        return report
    except BaseException:
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _export_into(net: QNetwork, record: dict, tmp: str, n_calib: int, n_heldout: int, min_agreement: float,
                 float_hidden: bool, float_conv3: bool, adaround_iterations: int, log,
                 sensor: str = DEFAULT_SENSOR) -> dict:
    import onnx
    import onnxruntime

    from deepflight.policy.model_policy import load_model

    torch.set_num_threads(1)
    log(f"collecting {n_calib} calibration frames (seeds {CALIBRATION_SEED_BASE}+) and "
        f"{n_heldout} held-out frames (seeds {HELDOUT_SEED_BASE}+) of the {sensor} sensor")
    calib = collect_frames(net, n_calib, CALIBRATION_SEED_BASE, sensor=sensor)
    by_forest = heldout_frames(net, n_heldout, sensor)
    held = np.concatenate(list(by_forest.values()))
    q_float = _q(net, held)
    report = {**{m.__name__: m.__version__ for m in (torch, onnx, onnxruntime)},
              "sensor": sensor, "calibration_frames": n_calib, "calibration_seed_base": CALIBRATION_SEED_BASE,
              "heldout_frames": n_heldout, "heldout_seed_base": HELDOUT_SEED_BASE,
              "heldout_groups": {name: len(f) for name, f in by_forest.items()},
              "frames_policy": "the network flies with 30 % random actions (epsilon 0.3)"}

    # float32 TorchScript
    ts_path = os.path.join(tmp, TS_FILE)
    save_torchscript(torch.jit.script(copy.deepcopy(net)), ts_path, record)
    report[TS_FILE] = {"file_version": check_torchscript_version(ts_path)}
    ts = load_model(ts_path, sensor=sensor)
    diff = float(np.abs(ts(held) - q_float).max())
    if not diff <= TS_MAX_ABS_DIFF:
        raise ExportError(f"dqn.ts differs from the network by {diff:.3g} (> {TS_MAX_ABS_DIFF})")
    report[TS_FILE]["max_abs_diff_vs_network"] = diff
    log(f"dqn.ts: file version {report[TS_FILE]['file_version']}, max |diff| vs network {diff:.2g}")

    # int8 TorchScript, checked as a loaded file under both engines
    int8_path = os.path.join(tmp, INT8_FILE)
    entry = {}
    try:
        if adaround_iterations:
            log(f"rounding the int8 weights with AdaRound ({adaround_iterations} steps per layer)")
        save_torchscript(quantize_int8(net, calib, float_hidden=float_hidden, adaround_iterations=adaround_iterations,
                                       float_conv3=float_conv3), int8_path, record)
        float_layers = (["conv3"] if float_conv3 else []) + (["hidden"] if float_hidden else []) + ["out"]
        entry = {"file_version": check_torchscript_version(int8_path), "qconfig": INT8_ENGINE,
                 "float_layers": float_layers, "min_agreement": min_agreement,
                 "weight_rounding": f"adaround, {adaround_iterations} steps per layer" if adaround_iterations else "nearest"}
        float_actions = q_float.argmax(1)
        for engine in ("qnnpack", "fbgemm"):
            if engine not in torch.backends.quantized.supported_engines:
                continue
            q8 = load_model(int8_path, engine=engine, sensor=sensor)
            same = q8(held).argmax(1) == float_actions
            agreement = float(np.mean(same))
            entry[f"argmax_agreement_{engine}"] = agreement
            start, by_look = 0, {}
            for name, f in by_forest.items():
                entry[f"argmax_agreement_{engine}_{name}"] = float(np.mean(same[start:start + len(f)]))
                by_look.setdefault(name.split("/")[1], []).append(same[start:start + len(f)])
                start += len(f)
            for look, parts in by_look.items():
                entry[f"argmax_agreement_{engine}_{look}"] = float(np.mean(np.concatenate(parts)))
            log(f"dqn_int8.ts ({engine}): argmax agrees with float32 on {100 * agreement:.2f} % of "
                f"{n_heldout} held-out frames" + ("" if engine == INT8_ENGINE else " (reported; the file is made for "
                                                   f"{INT8_ENGINE})"))
            if engine == INT8_ENGINE and not agreement >= min_agreement:
                raise ExportError(f"dqn_int8.ts ({engine} engine): argmax agrees with float32 on only "
                                  f"{100 * agreement:.2f} % of held-out frames (need {100 * min_agreement:.1f} %)")
            worst_look = min(by_look, key=lambda k: entry[f"argmax_agreement_{engine}_{k}"])
            if engine == INT8_ENGINE and not entry[f"argmax_agreement_{engine}_{worst_look}"] >= min_agreement:
                raise ExportError(f"dqn_int8.ts ({engine} engine): argmax agrees with float32 on only "
                                  f"{100 * entry[f'argmax_agreement_{engine}_{worst_look}']:.2f} % of the held-out "
                                  f"frames in {worst_look} looks (need {100 * min_agreement:.1f} % in every look)")
        entry["argmax_agreement"] = entry[f"argmax_agreement_{INT8_ENGINE}"]
        report[INT8_FILE] = entry
    except ExportError as e:
        if sensor == DEFAULT_SENSOR:  # the camera model ships int8 (the Jetson's): its gate stays an error
            raise
        # issue 29 allows a depth or laser model int8 only where it keeps the argmax: float files only then
        if os.path.exists(int8_path):
            os.remove(int8_path)
        report[INT8_FILE] = dict(entry, written=False, reason=str(e))
        log(f"dqn_int8.ts not written ({sensor}: float files only): {e}")

    # ONNX, against the TorchScript file
    onnx_path = os.path.join(tmp, ONNX_FILE)
    _export_onnx(net, onnx_path, sensor)
    model = onnx.load(onnx_path)
    set_onnx_record(model, record)
    onnx.save(model, onnx_path)
    onnx.checker.check_model(model)
    opset = max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))
    if opset > ONNX_OPSET:
        raise ExportError(f"dqn.onnx has opset {opset}; TensorRT 8.2 takes at most {ONNX_OPSET}")
    ort = load_model(onnx_path, sensor=sensor)
    q_ts = ts(held)
    worst = 0.0
    for batch in ONNX_BATCHES:
        for start in range(0, len(held) - batch + 1, batch):
            d = float(np.abs(ort(held[start:start + batch]) - q_ts[start:start + batch]).max())
            worst = max(worst, d)
    if not worst <= ONNX_MAX_ABS_DIFF:
        raise ExportError(f"dqn.onnx differs from dqn.ts by {worst:.3g} under onnxruntime (> {ONNX_MAX_ABS_DIFF})")
    report[ONNX_FILE] = {"opset": opset, "max_abs_diff_vs_torchscript": worst, "batches": list(ONNX_BATCHES)}
    log(f"dqn.onnx: opset {opset}, max |diff| vs dqn.ts {worst:.2g} at batch sizes {list(ONNX_BATCHES)}")
    return report


def _export_onnx(net: QNetwork, path: str, sensor: str = DEFAULT_SENSOR) -> None:
    import warnings

    dummy = torch.zeros((1,) + observation_shape(sensor), dtype=torch.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(copy.deepcopy(net).eval(), (dummy,), path, dynamo=False, opset_version=ONNX_OPSET,
                          input_names=["frames"], output_names=["q_values"],
                          dynamic_axes={"frames": {0: "batch"}, "q_values": {0: "batch"}})
