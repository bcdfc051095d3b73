"""``deepflight onboard-check``: is this companion computer ready to fly? (run on the device)

Checks, in order, each one line of the report (``ok``, ``skip`` with the reason, or
``FAIL`` with what went wrong):

1. the configuration file (``--config``, default ``/etc/deepflight/onboard.conf`` where it
   exists), parsed by :mod:`deepflight.onboard.config`;
2. Python, torch and CUDA (no CUDA is reported, not failed, unless ``--require-cuda``: the
   TX2 runs ``dqn_int8.ts`` on its CPUs);
3. the model on every backend (``ts``, ``int8``, ``onnx``, ``trt``): loads, passes the
   runner's own refusal checks and warm-up, then ``--inferences`` timed passes on random
   frames, finite Q-values each, p99 within ``--max-infer-ms`` (default the 0.1 s policy
   period). A backend whose runtime or file is absent is skipped, except the configured
   one, which must pass;
4. the camera opens and delivers ``--frames`` frames within ``--camera-timeout``, which
   the runner's preprocessing accepts;
5. the MAVLink link (a serial port or any URL) opens and an autopilot heartbeat arrives
   within ``--heartbeat-timeout``. Nothing is commanded: the check only listens and sends
   the onboard computer's own heartbeat.

Exit 0 when nothing failed, 1 otherwise. Python 3.6 compatible, as the runner.
"""
import os
import sys
import time

from deepflight.onboard.config import DEFAULT_CAMERA, DEFAULT_MAVLINK, DEFAULT_MODEL, DEFAULT_PATH

ALL_BACKENDS = ("ts", "int8", "onnx", "trt")
OK, SKIP, FAIL = "ok", "skip", "FAIL"


def configure(parser):
    parser.add_argument("--config", metavar="FILE",
                        help="onboard.conf to check and take settings from (default %s where it exists)"
                             % DEFAULT_PATH)
    parser.add_argument("--model", help="model file (default: the config's, else fly's default)")
    parser.add_argument("--backend", help="the backend the runner is configured with: it must pass "
                                          "(default: the config's, else auto)")
    parser.add_argument("--backends", default=",".join(ALL_BACKENDS),
                        help="backends to benchmark, comma-separated (default %s)" % ",".join(ALL_BACKENDS))
    parser.add_argument("--inferences", type=int, default=200, metavar="N", help="timed passes per backend")
    parser.add_argument("--max-infer-ms", type=float, default=100.0, metavar="MS",
                        help="p99 inference time allowed (default 100, the policy period)")
    parser.add_argument("--camera", metavar="SOURCE", help="camera source (default: the config's)")
    parser.add_argument("--frames", type=int, default=10, help="frames the camera must deliver (default 10)")
    parser.add_argument("--camera-timeout", type=float, default=5.0, metavar="S")
    parser.add_argument("--mavlink", metavar="URL", help="autopilot link (default: the config's)")
    parser.add_argument("--heartbeat-timeout", type=float, default=5.0, metavar="S")
    parser.add_argument("--require-cuda", action="store_true", help="fail when torch sees no CUDA device")
    parser.add_argument("--skip", default="", metavar="CHECKS",
                        help="comma-separated checks not to run: model, camera, link")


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
        why = {"onnx": "onnxruntime is not installed", "trt": "TensorRT (the tensorrt module) or CUDA is absent",
               "ts": "torch is not installed", "int8": "torch is not installed"}[backend]
        report.add(FAIL if must else SKIP, name, why)
        return
    if not os.path.isfile(path):
        hint = " (deployment/jetson/build_trt_engine.sh builds it)" if backend == "trt" else ""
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


def main(args):
    out = sys.stdout
    out.write("deepflight onboard-check\n")
    report = Report(out)
    skip = set(s.strip() for s in args.skip.split(",") if s.strip())
    unknown = skip - {"model", "camera", "link"}
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    bad = [b for b in backends if b not in ALL_BACKENDS]
    if unknown or bad:
        print("deepflight onboard-check: unknown %s" % ", ".join(sorted(unknown | set(bad))), file=sys.stderr)
        return 2
    cfg, ok = check_config(report, args)
    if not ok:
        out.write("result: FAIL (config): fix the configuration first\n")
        return 1
    model = args.model or (cfg.model if cfg else DEFAULT_MODEL)
    configured = args.backend or (cfg.backend if cfg else "auto")
    camera = args.camera or (cfg.camera if cfg else DEFAULT_CAMERA)
    mavlink = args.mavlink or (cfg.mavlink if cfg else DEFAULT_MAVLINK)
    check_torch(report, args)
    if "model" not in skip:
        if not os.path.isfile(model):
            report.add(FAIL, "model", "%s: no such model file" % model)
        else:
            if configured == "auto":
                from deepflight.onboard import inference

                try:
                    configured = inference.resolve(model, "auto")[1]
                except inference.ModelRefused as e:
                    report.add(FAIL, "model auto", str(e))
            for b in backends:
                check_backend(report, b, model, configured, args)
            if configured not in backends and configured in ALL_BACKENDS:
                check_backend(report, configured, model, configured, args)
    if "camera" not in skip:
        check_camera(report, camera, args, cfg.camera_size if cfg else None)
    if "link" not in skip:
        check_link(report, mavlink, args, cfg.signing_key if cfg else None)
    failed = report.failed
    if failed:
        out.write("result: FAIL (%s)\n" % ", ".join(failed))
        return 1
    out.write("result: ok (%d checks, %d skipped)\n" % (len(report.lines),
                                                       sum(1 for s, _, _ in report.lines if s == SKIP)))
    return 0
