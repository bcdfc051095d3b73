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

from deepflight.onboard.checks import (ALL_BACKENDS, SKIP, FAIL, Report, check_backend, check_camera, check_config,
                                       check_link, check_torch)
from deepflight.onboard.config import DEFAULT_CAMERA, DEFAULT_MAVLINK, DEFAULT_MODEL, DEFAULT_PATH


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
