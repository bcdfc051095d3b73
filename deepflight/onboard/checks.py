"""The companion computer's readiness checks behind ``deepflight onboard-check``.

Each check adds one line to a :class:`Report` (``ok``, ``skip`` with the reason, or ``FAIL``
with what went wrong): the configuration file, Python/torch/CUDA, the model on every
backend, the camera, the MAVLink link. ``opts`` is the command's options (see
:mod:`deepflight.cli.onboard.check` for each). Python 3.6 compatible, as the runner.
"""
import os
import sys
import time

from deepflight.common.modelfile import INT8, ONNX, RUNNER_FORMATS, TRT, TS
from deepflight.onboard.config import DEFAULT_PATH

ALL_BACKENDS = RUNNER_FORMATS
OK, SKIP, FAIL = "ok", "skip", "FAIL"


class Report(object):
    def __init__(self, out):
        self.out = out
        self.lines = []

    def add(self, status, name, detail):
        self.lines.append((status, name, detail))
        self.out.write("  [%-4s] %-12s %s\n" % (status, name, detail))
        self.out.flush()

    @property
    def failed(self):
        return [name for status, name, _ in self.lines if status == FAIL]


def _err(e):
    text = " ".join(str(e).split())
    return text or type(e).__name__


def check_config(report, args):
    from deepflight.onboard.config import ConfigError, load

    path = args.config or (DEFAULT_PATH if os.path.exists(DEFAULT_PATH) else None)
    if path is None:
        report.add(SKIP, "config", "no --config and no %s: fly's defaults" % DEFAULT_PATH)
        return None, True
    try:
        cfg = load(path, check_model=False)
    except ConfigError as e:
        report.add(FAIL, "config", str(e))
        return None, False
    report.add(OK, "config", "%s: model %s (%s), camera %r, link %s" % (path, cfg.model, cfg.backend, cfg.camera,
                                                                       cfg.mavlink))
    return cfg, True


def check_torch(report, args):
    report.add(OK, "python", "%d.%d.%d (%s)" % (sys.version_info[:3] + (sys.executable,)))
    try:
        import torch
    except ImportError as e:
        report.add(FAIL, "torch", "cannot import torch (%s): install NVIDIA's wheel, see deployment/jetson/README.md"
                   % _err(e))
        return
    if torch.cuda.is_available():
        report.add(OK, "torch", "%s, CUDA %s on %s" % (torch.__version__, torch.version.cuda,
                                                       torch.cuda.get_device_name(0)))
    else:
        report.add(FAIL if args.require_cuda else OK, "torch",
                   "%s, no CUDA device (the TorchScript and int8 models run on the CPU)" % torch.__version__)


def _percentile(values, q):
    s = sorted(values)
    k = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
    return s[k]


def check_backend(report, backend, model, configured, args):
    """One backend: resolve its file, load it (the runner's checks), time ``--inferences`` passes."""
    import numpy as np

    from deepflight.common.observation import SHAPE
    from deepflight.onboard import inference

    name = "model %s" % backend
    must = backend == configured
    try:
        fmt = inference.file_format(model)
    except inference.ModelRefused as e:
        report.add(FAIL, name, str(e))
        return
    path = model if fmt == backend else inference.sibling(model, backend)
    if not inference.available(backend):
        why = {ONNX: "onnxruntime is not installed", TRT: "TensorRT (the tensorrt module) or CUDA is absent",
               TS: "torch is not installed", INT8: "torch is not installed"}[backend]
        report.add(FAIL if must else SKIP, name, why)
        return
    if not os.path.isfile(path):
        hint = " (deployment/jetson/build_trt_engine.sh builds it)" if backend == TRT else ""
        report.add(FAIL if must else SKIP, name, "%s: no such file%s" % (path, hint))
        return
    try:
        policy = inference.Policy(model, backend)
    except inference.ModelRefused as e:
        report.add(FAIL, name, str(e))
        return
    rng = np.random.RandomState(0)
    times = []
    try:
        for _ in range(max(1, args.inferences)):
            obs = rng.randint(0, 256, SHAPE).astype(np.uint8)
            t0 = time.perf_counter()
            q = policy.q_values(obs)
            times.append((time.perf_counter() - t0) * 1e3)
            if q.shape != (inference.N_ACTIONS,) or not np.all(np.isfinite(q)):
                raise ValueError("Q-values %s %s" % (q.dtype, q.shape))
    except Exception as e:
        report.add(FAIL, name, "%s: inference %d failed (%s)" % (policy.path, len(times) + 1, _err(e)))
        return
    p50, p99 = _percentile(times, 50), _percentile(times, 99)
    detail = "%s: %d inferences, p50 %.2f ms, p99 %.2f ms" % (policy.describe(), len(times), p50, p99)
    if p99 > args.max_infer_ms:
        report.add(FAIL, name, detail + " (over %.0f ms)" % args.max_infer_ms)
    else:
        report.add(OK, name, detail)


def check_camera(report, source, args, size=None):
    from deepflight.common.clock import MonotonicClock
    from deepflight.common.preprocess import to_policy_frame
    from deepflight.onboard.camera import open_camera

    name = "camera"
    clock = MonotonicClock()
    try:
        cam = open_camera(source, clock, size) if size is not None else open_camera(source, clock)
    except (IOError, OSError, ValueError) as e:
        report.add(FAIL, name, _err(e))
        return
    frames = []
    try:
        deadline = clock.now_s() + args.camera_timeout
        while len(frames) < args.frames and clock.now_s() < deadline:
            f = cam.read_latest()
            if f is not None:
                frames.append(f)
                continue
            if getattr(cam, "ended", False):
                break
            time.sleep(0.005)
        if frames:
            to_policy_frame(frames[-1].image)
    except ValueError as e:
        report.add(FAIL, name, "%s: a frame the runner cannot use (%s)" % (cam.description, _err(e)))
        return
    finally:
        cam.close()
    if len(frames) < args.frames:
        report.add(FAIL, name, "%s: %d of %d frames within %.1f s" % (cam.description, len(frames), args.frames,
                                                                      args.camera_timeout))
        return
    shape = "x".join(str(n) for n in frames[-1].image.shape)
    span = frames[-1].t_s - frames[0].t_s
    rate = " at %.1f Hz" % ((len(frames) - 1) / span) if span > 0 else ""
    report.add(OK, name, "%s: %d frames %s%s" % (cam.description, len(frames), shape, rate))


def check_link(report, url, args, signing_key=None):
    """``signing_key``: the configured key file (MAVLink 2 signing, SPEC §5), checked first."""
    from deepflight.common.clock import MonotonicClock

    name = "link"
    clock = MonotonicClock()
    try:
        from deepflight.link.client import VehicleClient
        from deepflight.link.errors import LinkError
    except ImportError as e:
        report.add(FAIL, name, "cannot import the vehicle link (%s): is pymavlink installed?" % _err(e))
        return
    signing = None
    if signing_key:
        import time

        from deepflight.link.signing import LinkSigning, SigningKeyError, load_key

        try:
            signing = LinkSigning(load_key(signing_key), time.time, link_id=1)
        except SigningKeyError as e:
            report.add(FAIL, "signing key", str(e))
            return
        report.add(OK, "signing key", "%s: 32 bytes, owner only" % signing_key)
    try:
        link = VehicleClient(url, clock, signing=signing)
    except ImportError as e:  # pymavlink imports pyserial only for a serial port
        report.add(FAIL, name, "cannot open %s: %s (serial ports need pyserial)" % (url, _err(e)))
        return
    except Exception as e:  # pymavlink raises OSError, serial.SerialException (an OSError) or ValueError
        report.add(FAIL, name, "cannot open %s: %s" % (url, _err(e)))
        return
    try:
        t0 = clock.now_s()
        try:
            kind = link.connection.wait_autopilot(args.heartbeat_timeout)
        except LinkError as e:
            report.add(FAIL, name, str(e))
            return
        except (OSError, ValueError) as e:
            report.add(FAIL, name, "%s: %s" % (url, _err(e)))
            return
        s = link.telemetry.state
        report.add(OK, name, "%s: %s autopilot (system %s), mode %s, %s, heartbeat after %.1f s%s"
                   % (url, kind, link.connection.target_system, link.telemetry.mode_name, "armed" if s.armed else "disarmed",
                      clock.now_s() - t0, ", signed" if signing is not None else ""))
    finally:
        link.close()
