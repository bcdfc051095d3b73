"""Hostile input in the files the runner reads: onboard.conf and the model (issue 11).

Every key of onboard.conf with values of the wrong type and out of range, unknown keys and
sections, and a few thousand random mutations of a good file: :func:`config.load` either
returns a configuration whose every value is in range or raises one-line
:class:`ConfigError` naming the file, never anything else. Model files truncated at many
lengths, random bytes behind each format's magic, and models of the wrong shape or action
table: the :class:`Policy` refuses each with :class:`ModelRefused` naming the file. And through
``deepflight fly``: exit 2 with "refusing to start", before anything is sent to the link.
"""
import json
import math
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from deepflight.common.modelfile import MANIFEST_FILE, stamp_manifest
from deepflight.onboard.config import ALTITUDE_RANGE_M, LIMIT_KEYS, MAX_DURATION_S, ConfigError, OnboardConfig, load
from deepflight.onboard.inference import ModelRefused, Policy
from runner_helpers import ROOT, free_udp_port

GOOD = """\
[vehicle]
mavlink = udpin:127.0.0.1:14540
on_link_loss = exit
signing_key =
[camera]
source = udp:5600
size = 84x84
[model]
path = dqn.ts
backend = ts
[flight]
arm = yes
takeoff = yes
altitude_m = 2.5
duration_s = 30
log = flight.jsonl
[limits]
max_yaw_rate_rad_s = 0.8
max_forward_m_s = 1.0
max_flight_s = 600
geofence_m = 150
stale_frame_s = 0.3
link_timeout_s = 3.0
"""

NUMBER_JUNK = ["abc", "1.0.0", "yes", "0x10", "1,5", "--1", "nan", "inf", "-inf", "1e400", "１"]
BAD_VALUES = {
    ("vehicle", "mavlink"): ["bogus", "udpin", "udpin:", "udpin:host", "udpin:host:0", "udpin:host:65536",
                             "udpin:host:-1", "udpin:host:１４５４０", "tcp:host", "serial:", "serial:/dev/x",
                             "serial:/dev/x:fast", "http://host:80", ":14540"],
    ("vehicle", "on_link_loss"): ["WAIT", "stop", "0", "yes"],
    ("camera", "source"): ["udp:", "udp:notaport", "udp:70000", "udp:host:", "udp:-5"],
    ("camera", "size"): ["84", "84x", "x84", "0x84", "84x0", "-84x84", "84x84x3", "1e2x84", "84.0x84", "99999x84",
                         "abc"],
    ("model", "path"): ["missing.ts", "."],
    ("model", "backend"): ["gpu", "TS", "tensorrt", "1"],
    ("flight", "arm"): ["maybe", "2", "yess", "-1"],
    ("flight", "takeoff"): ["maybe", "2"],
    ("flight", "altitude_m"): NUMBER_JUNK + ["0.49", "20.01", "-2", "0", "1e9"],
    ("flight", "duration_s"): NUMBER_JUNK + ["0", "-1", "%g" % (MAX_DURATION_S + 1)],
    ("flight", "log"): ["no/such/folder/flight.jsonl"],
}
for _key, (_field, _low, _high, _unit) in LIMIT_KEYS.items():
    BAD_VALUES[("limits", _key)] = NUMBER_JUNK + ["%g" % _low, "%g" % (_low - 1), "%g" % (_high * 1.01), "-0"]


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "dqn.ts").write_bytes(b"not checked by the config, only that it exists")
    return tmp_path


def _with(text, section, key, value):
    lines, out, here = text.splitlines(), [], None
    for line in lines:
        if line.startswith("["):
            here = line.strip("[]")
        if here == section and line.split("=")[0].strip() == key:
            line = "%s = %s" % (key, value)
        out.append(line)
    return "\n".join(out) + "\n"


def _load_text(folder, text):
    path = folder / "onboard.conf"
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return load(str(path)), str(path)


def test_the_good_file_loads(folder):
    cfg, _ = _load_text(folder, GOOD)
    assert cfg.mavlink == "udpin:127.0.0.1:14540" and cfg.altitude_m == 2.5 and cfg.duration_s == 30.0
    assert cfg.model == str(folder / "dqn.ts") and cfg.signing_key is None


@pytest.mark.parametrize("section,key", sorted(BAD_VALUES))
def test_every_key_refuses_wrong_types_and_out_of_range(folder, section, key):
    for value in BAD_VALUES[(section, key)]:
        with pytest.raises(ConfigError) as e:
            _load_text(folder, _with(GOOD, section, key, value))
        text = str(e.value)
        assert "\n" not in text and str(folder / "onboard.conf") in text, (value, text)
        assert "[%s] %s" % (section, key) in text, (value, text)


@pytest.mark.parametrize("section,line,words", [
    ("vehicle", "mavlnk = udpin:127.0.0.1:1", "unknown key 'mavlnk'"),
    ("limits", "max_yaw_rate = 0.5", "unknown key 'max_yaw_rate'"),
    ("flight", "alt = 2", "unknown key 'alt'"),
    ("camera", "fps = 30", "unknown key 'fps'"),
    ("model", "engine = trt", "unknown key 'engine'"),
    ("safety", "geofence_m = 5", "unknown section [safety]"),
    ("DEFAULT", "arm = yes", "keys outside a section"),
])
def test_unknown_keys_and_sections_are_refused(folder, section, line, words):
    header = "[%s]\n" % section
    if header in GOOD:
        text = GOOD.replace(header, header + line + "\n", 1)  # a misspelt key among the real ones
    else:
        text = GOOD + header + line + "\n"
    with pytest.raises(ConfigError) as e:
        _load_text(folder, text)
    assert words in str(e.value), str(e.value)


@pytest.mark.parametrize("raw,words", [
    (b"[vehicle]\nmavlink = \xff\xfe\n", "not a UTF-8 text file"),
    (bytes(range(256)), "not a UTF-8 text file"),
    (b"[vehicle]\nmavlink = udpin:127.0.0.1:14540\x00\n", "control character"),
    (b"[vehicle]\nmavlink = udpin:127.0.0.1:14540\n  udpin:0.0.0.0:1\n", "line break"),
    (b"[vehicle]\nmavlink = udpin:127.0.0.1:1\nmavlink = udpin:127.0.0.1:2\n", "not a valid INI file"),
    (b"[vehicle]\n[vehicle]\n", "not a valid INI file"),
    (b"mavlink = udpin:127.0.0.1:1\n", "not a valid INI file"),
    (b"[vehicle\nmavlink = x\n", "not a valid INI file"),
    (b"#" * (2 << 20), "larger than"),
])
def test_files_that_are_not_configurations(folder, raw, words):
    with pytest.raises(ConfigError) as e:
        _load_text(folder, raw)
    assert words in str(e.value) and "\n" not in str(e.value)


def _in_range(cfg):
    assert isinstance(cfg, OnboardConfig)
    assert ALTITUDE_RANGE_M[0] <= cfg.altitude_m <= ALTITUDE_RANGE_M[1]
    assert cfg.duration_s is None or 0 < cfg.duration_s <= MAX_DURATION_S
    for key, (field, low, high, _) in LIMIT_KEYS.items():
        v = getattr(cfg.limits, field)
        assert math.isfinite(v) and low < v <= high, (key, v)
    assert cfg.on_link_loss in ("wait", "exit") and cfg.backend in ("auto", "ts", "int8", "onnx", "trt")
    assert all(ord(c) >= 32 for c in cfg.mavlink + cfg.camera + cfg.model)
    w, h = cfg.camera_size
    assert 0 < w <= 1920 and 0 < h <= 1920


def test_random_mutations_load_in_range_or_are_refused(folder):
    """3000 random edits of the good file (one or two each): spans deleted or repeated, random
    bytes (non-UTF-8, NUL, newlines, brackets, '=') or characters of numbers and words inserted."""
    rng = np.random.default_rng(11)
    good = GOOD.encode()
    alphabet = np.frombuffer(b"0123456789.-+eEx:=[]#; \n\t\x00\xff\xc3abcyesnoinfa/", np.uint8)
    accepted = refused = 0
    for i in range(3000):
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 3))):
            op = int(rng.integers(0, 4))
            at = int(rng.integers(0, len(b) + 1))
            if op == 0 and len(b) > 1:
                del b[at:at + int(rng.integers(1, 12))]
            elif op == 1:
                b[at:at] = bytes(rng.choice(alphabet, int(rng.integers(1, 6))))
            elif op == 2:
                b[at:at] = b[max(0, at - 20):at]
            else:
                b[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 4)), dtype=np.uint8))
        try:
            cfg, _ = _load_text(folder, bytes(b))
        except ConfigError as e:
            assert "\n" not in str(e), bytes(b)
            refused += 1
            continue
        _in_range(cfg)
        accepted += 1
    assert refused > 1000 and accepted > 50, (accepted, refused)  # both branches exercised


# -- model files -----------------------------------------------------------------------------
def _refused(path, backend="auto"):
    """Refused with one line naming the file. A crafted file is listed in an export.json first,
    as an exported one is, so what is fuzzed is the loading behind the sha256 check."""
    folder, manifest = os.path.dirname(str(path)), os.path.join(os.path.dirname(str(path)), MANIFEST_FILE)
    if os.path.isfile(str(path)):
        report = json.load(open(manifest)) if os.path.exists(manifest) else {}
        stamp_manifest(folder, [os.path.basename(str(path))], report)
    with pytest.raises(ModelRefused) as e:
        Policy(str(path), backend, warmup=1)
    assert str(path) in str(e.value) and "\n" not in str(e.value).strip(), str(e.value)
    return str(e.value)


@pytest.mark.parametrize("name", ["dqn.ts", "dqn_int8.ts", "dqn.onnx"])
def test_truncated_models_are_refused(models, tmp_path, name):
    data = (models / name).read_bytes()
    cuts = sorted({0, 1, 2, 3, 4, 8, 30, 64, 100, 512} | {int(len(data) * f) for f in np.linspace(0.01, 0.999, 25)}
                  | {len(data) - k for k in (1, 2, 10, 22, 100)})
    for n in cuts:
        path = tmp_path / ("cut%d" % n) / name
        path.parent.mkdir()
        path.write_bytes(data[:n])
        _refused(path)


@pytest.mark.parametrize("head", [b"PK\x03\x04", b"\x08\x07\x12", b"\x80\x02", b"\x7fELF", b"", b"{\"a\": 1}"])
def test_random_bytes_behind_each_magic_are_refused(tmp_path, head):
    rng = np.random.default_rng(len(head))
    for i in range(5):
        path = tmp_path / ("r%d" % i) / "dqn.ts"
        path.parent.mkdir()
        path.write_bytes(head + rng.integers(0, 256, int(rng.integers(1, 5000)), dtype=np.uint8).tobytes())
        text = _refused(path)
        if head == b"\x80\x02":
            assert "checkpoint" in text  # a pickle reads as a checkpoint: refused as one


def test_not_a_model_file(tmp_path):
    _refused(tmp_path / "missing.ts")
    (tmp_path / "adir.ts").mkdir()
    _refused(tmp_path / "adir.ts")
    (tmp_path / "empty.onnx").write_bytes(b"")
    assert "empty file" in _refused(tmp_path / "empty.onnx")


def _script(tmp_path, name, module):
    import torch

    path = tmp_path / name
    torch.jit.script(module).save(str(path))
    return path


def test_models_of_the_wrong_shape_are_refused(tmp_path):
    torch = pytest.importorskip("torch")
    nn = torch.nn

    class Out(nn.Module):
        def __init__(self, n: int):
            super().__init__()
            self.n = n

        def forward(self, x):
            return x.float().mean(dim=(2, 3))[:, :1].repeat(1, self.n)

    class Out3d(nn.Module):
        def forward(self, x):
            return x.float().mean(dim=(2, 3))[:, :1].repeat(1, 9).unsqueeze(2)

    class Double(nn.Module):
        def forward(self, x):
            return x.double().mean(dim=(2, 3))[:, :1].repeat(1, 9)

    class NaNs(nn.Module):
        def forward(self, x):
            return x.float().mean(dim=(2, 3))[:, :1].repeat(1, 9) * float("nan")

    class ThreeChannels(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = nn.Conv2d(3, 9, 84)

        def forward(self, x):
            return self.conv(x.float()).flatten(1)

    class Small(nn.Module):
        def __init__(self):
            super().__init__()
            self.lin = nn.Linear(4 * 64 * 64, 9)

        def forward(self, x):
            return self.lin(x.float().flatten(1))

    cases = {"five.ts": (Out(5), "expected float32 (1, 9)"), "ten.ts": (Out(10), "expected float32 (1, 9)"),
             "3d.ts": (Out3d(), "expected float32 (1, 9)"), "double.ts": (Double(), "float64"),
             "nan.ts": (NaNs(), "non-finite"), "rgb.ts": (ThreeChannels(), "does not take uint8"),
             "small.ts": (Small(), "does not take uint8")}
    for name, (module, words) in cases.items():
        text = _refused(_script(tmp_path, name, module))
        assert words in text, (name, text)


def test_onnx_of_the_wrong_shape_is_refused(tmp_path):
    torch = pytest.importorskip("torch")

    class Five(torch.nn.Module):
        def forward(self, x):
            return x.float().mean(dim=(2, 3))[:, :1].repeat(1, 5)

    path = tmp_path / "five.onnx"
    torch.onnx.export(Five(), (torch.zeros(1, 4, 84, 84, dtype=torch.uint8),), str(path), input_names=["frames"],
                      dynamo=False)
    assert "expected float32 (1, 9)" in _refused(path)
    path = tmp_path / "float_in.onnx"
    torch.onnx.export(Five(), (torch.zeros(1, 4, 84, 84),), str(path), input_names=["frames"], dynamo=False)
    assert "must take one uint8 tensor" in _refused(path)


# -- through deepflight fly: refused before anything is sent -------------------------------
def _sink():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


def _nothing(sock, seconds=0.3):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            sock.recv(65535)
            return False
        except socket.timeout:
            pass
    return True


@pytest.mark.slow
@pytest.mark.parametrize("case", ["bad_limit", "unknown_key", "bad_url", "binary_conf", "bad_log_folder",
                                  "truncated_model", "wrong_shape_model", "other_action_table_model"])
def test_fly_refuses_before_anything_is_sent(models, tmp_path, case):
    sink = _sink()
    model = models / "dqn.ts"
    conf_text = GOOD.replace("path = dqn.ts", "path = %s" % model).replace("log = flight.jsonl", "log =")
    if case == "bad_limit":
        conf_text = _with(conf_text, "limits", "geofence_m", "5000")
    elif case == "unknown_key":
        conf_text = conf_text.replace("[limits]\n", "[limits]\nmax_speed = 3\n")
    elif case == "bad_url":
        conf_text = _with(conf_text, "vehicle", "mavlink", "udpin:0.0.0.0")
    elif case == "binary_conf":
        conf_text = conf_text.encode() + b"\xff\x00garbage"
    elif case == "bad_log_folder":
        conf_text = _with(conf_text, "flight", "log", str(tmp_path / "no" / "such" / "flight.jsonl"))
    elif case == "truncated_model":
        bad = tmp_path / "cut" / "dqn.ts"
        bad.parent.mkdir()
        bad.write_bytes(model.read_bytes()[:5000])
        conf_text = conf_text.replace("path = %s" % model, "path = %s" % bad)
    elif case == "other_action_table_model":  # nine Q-values, for actions 0.1 rad/s apart: only its record tells
        import torch

        from deepflight.common.actions import yaw_rate_of
        from deepflight.common.modelfile import model_record, save_torchscript

        bad = tmp_path / "narrow.ts"
        save_torchscript(torch.jit.load(str(model)), str(bad),
                         model_record([yaw_rate_of(a, step_rad_s=0.1) for a in range(9)]))
        conf_text = conf_text.replace("path = %s" % model, "path = %s" % bad)
    else:
        import torch

        class Five(torch.nn.Module):
            def forward(self, x):
                return x.float().mean(dim=(2, 3))[:, :1].repeat(1, 5)

        bad = _script(tmp_path, "five.ts", Five())
        conf_text = conf_text.replace("path = %s" % model, "path = %s" % bad)
    if case in ("truncated_model", "wrong_shape_model", "other_action_table_model"):
        stamp_manifest(str(bad.parent), [bad.name])  # listed as exported: the loading behind the sha256 is what fails
    conf = tmp_path / "onboard.conf"
    conf.write_bytes(conf_text if isinstance(conf_text, bytes) else conf_text.encode())
    args = ["--config", str(conf), "--camera", "udp:127.0.0.1:%d" % free_udp_port()]
    if case != "bad_url":  # the command line's link wins over the file's; bad_url must reach the file's
        args += ["--mavlink", "udpout:127.0.0.1:%d" % sink.getsockname()[1]]
    try:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly"] + args, capture_output=True, text=True,
                             timeout=120, cwd=str(ROOT))
        assert res.returncode == 2, res.stderr
        assert "refusing to start" in res.stderr and "Traceback" not in res.stderr, res.stderr
        if case == "other_action_table_model":
            assert "the model flies 9 actions [-0.4, -0.3" in res.stderr and "this runner flies 9" in res.stderr
        assert _nothing(sink)
    finally:
        sink.close()


@pytest.mark.slow
def test_fly_refuses_an_unwritable_log_before_anything_is_sent(models, tmp_path):
    sink = _sink()
    try:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--model", str(models / "dqn.ts"),
                              "--log", str(tmp_path / "no" / "such" / "flight.jsonl"),
                              "--camera", "udp:127.0.0.1:%d" % free_udp_port(),
                              "--mavlink", "udpout:127.0.0.1:%d" % sink.getsockname()[1]],
                             capture_output=True, text=True, timeout=120, cwd=str(ROOT))
        assert res.returncode == 2 and "refusing to start: cannot write the log" in res.stderr, res.stderr
        assert "Traceback" not in res.stderr and _nothing(sink)
    finally:
        sink.close()
