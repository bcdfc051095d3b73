"""``deepflight fly``: the onboard runner, on the simulated vehicle or on the aircraft.

Python 3.6 compatible, as the whole runner: this is what the Jetson runs.
"""
import argparse
import math

from deepflight.common.goal import DEFAULT_WEIGHT
from deepflight.common.sensors import DEFAULT_SENSOR, SENSORS
from deepflight.onboard.config import (DEFAULT_CAMERA, DEFAULT_CAMERA_SIZE, DEFAULT_MAVLINK, DEFAULT_MODEL,
                                       DEFAULT_SCAN_CAMERA)
from deepflight.onboard.frame_record import FrameRecorder  # --record-frames; numpy only, and shipped (deploy.sh)
from deepflight.onboard.inference import AUTO, BACKENDS


def _positive(text):
    v = float(text)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError("%r must be a positive number" % text)
    return v


def _camera_size(text):
    from deepflight.link.camera_stream import parse_size

    try:
        return parse_size(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e))


def _weight(text):
    from deepflight.onboard.config import MISSION_WEIGHT_RANGE

    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (MISSION_WEIGHT_RANGE[0] <= v <= MISSION_WEIGHT_RANGE[1]):
        raise argparse.ArgumentTypeError("%r must be a number in [%g, %g]" % ((text,) + MISSION_WEIGHT_RANGE))
    return v


def configure(parser):
    from deepflight.link.camera_stream import MAX_SIDE_PX
    from deepflight.onboard.safety import Limits

    lim = Limits()
    parser.add_argument("--model", default=DEFAULT_MODEL, help="exported model (default %s)" % DEFAULT_MODEL)
    parser.add_argument("--config", metavar="FILE",
                        help="settings from an onboard.conf (INI, see deployment/jetson); options given here "
                             "with a value other than their default override the file's")
    parser.add_argument("--backend", choices=BACKENDS, default=AUTO,
                        help="inference runtime; a format other than --model's flies its sibling file "
                             "(dqn.ts, dqn_int8.ts, dqn.onnx, dqn_fp16.engine) (default auto)")
    parser.add_argument("--mavlink", default=DEFAULT_MAVLINK, metavar="URL",
                        help="autopilot link: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                             "serial:DEVICE:BAUD (default %s: this machine only; udpin:0.0.0.0:14540 "
                             "listens on every interface)" % DEFAULT_MAVLINK)
    parser.add_argument("--camera", default=DEFAULT_CAMERA, metavar="SOURCE",
                        help="udp:[HOST:]PORT for the simulator's frame stream (no HOST: 127.0.0.1 only; "
                             "udp:0.0.0.0:PORT for every interface), or anything OpenCV opens: "
                             "device index, /dev/videoN, video file, URL, GStreamer pipeline (default %s)"
                             % DEFAULT_CAMERA)
    parser.add_argument("--sensor", choices=SENSORS, default=DEFAULT_SENSOR,
                        help="what the model reads (SPEC §1; its record must name it, else exit 2): rgb (default: "
                             "camera frames), depth (16-bit depth images in mm: the sim stream's, or a depth camera "
                             "opened raw by VideoCapture) or laser (the scan stream; --camera defaults to %s)"
                             % DEFAULT_SCAN_CAMERA)
    parser.add_argument("--camera-size", type=_camera_size, default=DEFAULT_CAMERA_SIZE, metavar="WxH",
                        help="the only frame size a udp: stream may carry, each side at most %d px; "
                             "other frames are dropped and counted (default %s, the policy's render)"
                             % (MAX_SIDE_PX, DEFAULT_CAMERA_SIZE))
    parser.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing (SPEC §5): FILE holds the 32-byte secret as 64 hex characters and "
                             "is readable by its owner only; sign everything sent, drop what is unsigned, signed "
                             "with another key or replayed")
    parser.add_argument("--duration", type=_positive, metavar="S", help="seconds under the policy, then hold")
    parser.add_argument("--arm", action="store_true", help="arm the vehicle (else wait for the pilot to)")
    parser.add_argument("--takeoff", action="store_true", help="with --arm: take off to --altitude first")
    parser.add_argument("--altitude", type=_positive, default=2.0, help="takeoff altitude, m (default 2.0)")
    parser.add_argument("--log", metavar="FILE.jsonl", help="JSON lines: decisions, latency, safety verdicts")
    parser.add_argument("--record-frames", metavar="DIR",
                        help="keep each decision's policy frame (84x84 gray) in DIR, for `deepflight replay` "
                             "(off by default; about 70 kB a second of flight)")
    parser.add_argument("--mission", action="store_true",
                        help="fly the vehicle's mission (uploaded by a ground station): download it before arming, "
                             "fly each waypoint's leg with the policy leaning toward it, show progress in "
                             "MISSION_CURRENT, and hand the RTL or LAND item to the autopilot (docs/missions.md)")
    parser.add_argument("--mission-weight", type=_weight, default=DEFAULT_WEIGHT, metavar="W",
                        help="with --mission: the goal rule's lean toward the next waypoint, Q units per radian "
                             "(0: the network alone; default %g, measured in docs/missions.md)" % DEFAULT_WEIGHT)
    parser.add_argument("--on-link-loss", choices=("wait", "exit"), default="wait",
                        help="no heartbeat for --link-timeout: stop commanding and wait, or exit 3")
    g = parser.add_argument_group("safety limits")
    g.add_argument("--max-yaw-rate", type=_positive, default=lim.max_yaw_rate_rad_s, metavar="RAD_S")
    g.add_argument("--max-speed", type=_positive, default=lim.max_forward_m_s, metavar="M_S")
    g.add_argument("--max-flight-time", type=_positive, default=lim.max_flight_s, metavar="S")
    g.add_argument("--geofence", type=_positive, default=lim.geofence_m, metavar="M",
                   help="horizontal distance from where the policy took control (default %g)" % lim.geofence_m)
    g.add_argument("--stale-frame", type=_positive, default=lim.stale_frame_s, metavar="S",
                   help="hover when the newest frame is older (default %g)" % lim.stale_frame_s)
    g.add_argument("--link-timeout", type=_positive, default=lim.link_timeout_s, metavar="S")
    # What each option is when not given, so --config knows which ones the command line set.
    parser.set_defaults(_fly_defaults={k: v for k, v in vars(parser.parse_args([])).items()
                                       if not k.startswith("_")})


def main(args):
    import signal
    import sys

    from deepflight.common.clock import MonotonicClock
    from deepflight.onboard.inference import ModelRefused, Policy
    from deepflight.onboard.runner import EXIT_LINK_ERROR, EXIT_REFUSED, JsonLog, Runner, RunnerConfig
    from deepflight.onboard.safety import Limits

    def say(text):
        print("deepflight fly: %s" % text, file=sys.stderr, flush=True)

    # Everything that can refuse does so here, before the link is even opened.
    if getattr(args, "config", None):
        from deepflight.onboard.config import ConfigError, load, merge_into

        try:
            merge_into(args, load(args.config), args._fly_defaults)
        except ConfigError as e:
            say("refusing to start: %s" % e)
            return EXIT_REFUSED
    if args.takeoff and not args.arm:
        say("refusing to start: --takeoff needs --arm (without --arm the pilot arms and takes off)")
        return EXIT_REFUSED
    signing = None
    if getattr(args, "signing_key", None):
        import time

        from deepflight.link.signing import LinkSigning, SigningKeyError, load_key

        try:
            signing = LinkSigning(load_key(args.signing_key), time.time, link_id=1)
        except SigningKeyError as e:
            say("refusing to start: %s" % e)
            return EXIT_REFUSED
    try:
        limits = Limits(args.max_yaw_rate, args.max_speed, args.max_flight_time, args.geofence,
                        args.stale_frame, args.link_timeout)
        policy = Policy(args.model, args.backend, sensor=args.sensor)
    except (ModelRefused, ValueError) as e:
        say("refusing to start: %s" % e)
        return EXIT_REFUSED
    say("model %s, warm (%.2f ms a pass)" % (policy.describe(), policy.warmup_ms))
    clock = MonotonicClock()
    from deepflight.link.client import VehicleClient
    from deepflight.onboard.camera import open_camera

    try:
        log = JsonLog(args.log)
    except (IOError, OSError) as e:
        say("refusing to start: cannot write the log %s (%s)" % (args.log, e.strerror or e))
        return EXIT_REFUSED
    recorder = None
    if getattr(args, "record_frames", None):
        try:
            recorder = FrameRecorder(args.record_frames, say)
        except (IOError, OSError) as e:
            say("refusing to start: cannot record frames in %s (%s)" % (args.record_frames, e.strerror or e))
            log.close()
            return EXIT_REFUSED
    try:
        source = DEFAULT_SCAN_CAMERA if args.sensor == "laser" and args.camera == DEFAULT_CAMERA else args.camera
        camera = open_camera(source, clock, args.camera_size, args.sensor)
    except (IOError, OSError, ValueError) as e:
        say("refusing to start: %s" % e)
        log.close()
        if recorder is not None:
            recorder.close()
        return EXIT_REFUSED
    try:
        link = VehicleClient(args.mavlink, clock, signing=signing)
    except (OSError, ValueError) as e:
        say("cannot open %s: %s" % (args.mavlink, e))
        camera.close()
        log.close()
        if recorder is not None:
            recorder.close()
        return EXIT_LINK_ERROR
    cfg = RunnerConfig(duration_s=args.duration if args.duration else math.inf, arm=args.arm,
                       takeoff=args.takeoff, takeoff_alt_m=args.altitude, on_link_loss=args.on_link_loss,
                       limits=limits, mission=args.mission, mission_weight=args.mission_weight)
    runner = Runner(policy, camera, link, clock, cfg, log, say, recorder)

    def _signal(signum, frame):
        runner.stop("signal %d" % signum)

    signal.signal(signal.SIGINT, _signal)
    signal.signal(signal.SIGTERM, _signal)
    say("camera %s, link %s%s" % (camera.description, args.mavlink, ", MAVLink 2 signing on" if signing else ""))
    try:
        code = runner.run()
    finally:
        log.close()
        camera.close()
        link.close()
        if recorder is not None:
            recorder.close()
    s = runner.summary
    lat = "" if s["latency_ms_p50"] is None else ", latency p50 %.2f ms p99 %.2f ms" % (
        s["latency_ms_p50"], s["latency_ms_p99"])
    say("%s; %.1f s flown, %d decisions, setpoints %.1f Hz%s" % (s["reason"] or "done", s["flown_s"],
                                                                 s["decisions"], s["setpoint_rate_hz"], lat))
    if s.get("mission") is not None:
        m = s["mission"]
        say("mission: %d of %d waypoints reached in %.1f s, %.1f m flown; %s" % (
            m["reached"], m["legs"], m["time_s"], m["distance_m"], m["end"] or "not finished"))
    drops = {k: v for k, v in (s.get("camera_drops") or {}).items() if v}
    if drops:
        say("camera datagrams dropped: %s" % ", ".join("%s %d" % kv for kv in sorted(drops.items())))
    if s.get("signing_drops") is not None:
        say("signing drops: %s" % ", ".join("%s %d" % kv for kv in sorted(s["signing_drops"].items())))
    return code
