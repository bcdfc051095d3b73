"""``deepflight sitl``: the simulated MAVLink vehicle, as PX4 SITL (or ArduCopter) towards clients."""
from __future__ import annotations

import argparse
import math
import sys

from deepflight.autopilot_bridge.scene import load_scene
from deepflight.cli.options import add_forest_option, add_looks_option, add_sensor_option
from deepflight.common.ports import CAMERA_PORT, GROUND_STATION_PORT, OFFBOARD_API_PORT, SCAN_PORT, VEHICLE_PORT


def _hostport(text: str):
    from deepflight.autopilot_bridge.udp import parse_hostport

    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _start(text: str):
    try:
        x, y, yaw_deg = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--start {text!r}: expected X,Y,HEADING_DEG") from None
    if not all(math.isfinite(v) for v in (x, y, yaw_deg)):
        raise argparse.ArgumentTypeError(f"--start {text!r}: values must be finite")
    return x, y, yaw_deg


def configure(parser: argparse.ArgumentParser) -> None:
    from deepflight.autopilot_bridge.personality import PERSONALITIES

    parser.add_argument("--autopilot", choices=tuple(PERSONALITIES), default="px4",
                        help="personality: PX4 (default) or ArduCopter")
    parser.add_argument("--seed", type=int, default=0, help="random forest seed (default 0): the forest of "
                        "`ForestEnv.reset(seed=S)` in the same --forest")
    add_forest_option(parser)
    add_looks_option(parser)  # drawn from --seed, as ForestEnv.reset(seed) draws it
    add_sensor_option(parser)  # its error model and noise drawn from --seed, as ForestEnv.reset(seed) draws them
    parser.add_argument("--obstacles", metavar="FILE.json",
                        help='scripted scene: [[x, y, radius], ...] or {"obstacles": [...], "start": [x, y, heading_deg]}')
    parser.add_argument("--start", type=_start, metavar="X,Y,HEADING_DEG",
                        help="start pose: ENU metres and compass heading (default 0,0,0: forest centre, north)")
    parser.add_argument("--speed", type=float, default=None, help="real-time factor F (default 1; 0: unpaced)")
    parser.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    parser.add_argument("--listen", type=_hostport, default=("0.0.0.0", VEHICLE_PORT), metavar="[HOST:]PORT",
                        help="local UDP address the vehicle binds (default 0.0.0.0:%d)" % VEHICLE_PORT)
    parser.add_argument("--target", type=_hostport, action="append", metavar="[HOST:]PORT",
                        help="where telemetry goes, repeatable (default 127.0.0.1:%d and 127.0.0.1:%d)"
                             % (OFFBOARD_API_PORT, GROUND_STATION_PORT))
    parser.add_argument("--camera-target", type=_hostport, action="append", metavar="[HOST:]PORT",
                        help="where camera frames (with --sensor depth: 16-bit depth images, mm) go, repeatable "
                             "(default 127.0.0.1:%d)" % CAMERA_PORT)
    parser.add_argument("--scan-target", type=_hostport, action="append", metavar="[HOST:]PORT",
                        help="with --sensor laser: where the scans go (uint16 mm per beam, the camera stream's "
                             "format SCAN16), repeatable (default 127.0.0.1:%d); OBSTACLE_DISTANCE goes on the "
                             "MAVLink links" % SCAN_PORT)
    parser.add_argument("--camera-rate", type=float, default=None, help="camera frames per simulated second "
                        "(default 30, with --lockstep 10: one per policy decision; 0: off)")
    parser.add_argument("--log", metavar="FILE", help="run log, JSON lines (time, pose, mode, setpoints, collisions)")
    parser.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    parser.add_argument("--lockstep", action="store_true",
                        help="hold simulated time at each camera frame until the runner's setpoint for it "
                             "(time_boot_ms = the frame's capture time) has arrived; otherwise run as fast as "
                             "the CPU allows. Deterministic: the same flight whatever the machine's load")
    parser.add_argument("--lockstep-timeout", type=float, default=30.0, metavar="SECONDS",
                        help="with --lockstep: wall seconds a frame waits for its answer before the run ends "
                             "with an error (default 30)")
    parser.add_argument("--in-flight", action="store_true",
                        help="spawn in flight where the env's episode starts: at the start pose, 2.0 m up, "
                             "1.0 m/s forward, armed (PX4 Hold, ArduCopter GUIDED)")
    parser.add_argument("--exit-on-collision", action="store_true",
                        help="end the run at the first collision, as an env episode ends")
    parser.add_argument("--linger", type=float, default=0.0, metavar="SECONDS",
                        help="after a run that ends by itself (--duration, --exit-on-collision): keep answering "
                             "the link for up to SECONDS of wall time with simulated time stopped and the log "
                             "closed, so a companion's last commands get their ACKs (SIGTERM ends it; default 0)")
    parser.add_argument("--episodes-from-stdin", action="store_true",
                        help="with --in-flight: after each run that ends by itself, wait (answering "
                             "the link, time stopped) for a line `next SEED` on stdin and fly the forest of SEED "
                             "next, on the same link, as ForestEnv.reset(SEED) starts it; EOF ends. Events go "
                             "to stdout as JSON lines; --log FILE names each episode's log with {seed} in FILE")
    parser.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing (SPEC §5): FILE holds the 32-byte secret as 64 hex characters, "
                             "mode 0600; sign everything sent, drop what is unsigned, wrongly signed or replayed")


def _check_args(args) -> None:
    """The checks argparse's types do not make; ValueError (one line, naming the option)."""
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed}: must be >= 0 (numpy's generators take non-negative seeds)")
    if args.lockstep and args.speed is not None:
        raise ValueError("--speed has no meaning with --lockstep: simulated time follows the runner's answers")
    if args.speed is not None and (not math.isfinite(args.speed) or not (args.speed == 0 or 0.01 <= args.speed <= 1000)):
        raise ValueError(f"--speed {args.speed:g}: must be 0 (unpaced) or in [0.01, 1000]")
    if args.camera_rate is not None and (not math.isfinite(args.camera_rate) or not 0 <= args.camera_rate <= 240):
        raise ValueError(f"--camera-rate {args.camera_rate:g}: must be in [0, 240] (0: off)")
    if not (math.isfinite(args.lockstep_timeout) and 0.1 <= args.lockstep_timeout <= 3600):
        raise ValueError(f"--lockstep-timeout {args.lockstep_timeout:g}: must be in [0.1, 3600] wall seconds")
    if not 1 <= args.sysid <= 255:
        raise ValueError(f"--sysid {args.sysid}: must be in [1, 255]")
    if not (math.isfinite(args.linger) and 0 <= args.linger <= 60):
        raise ValueError(f"--linger {args.linger:g}: must be 0 to 60 wall seconds")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration:g}: must be a positive number of simulated seconds")
    if args.episodes_from_stdin:
        if not args.in_flight or args.obstacles or args.start:
            raise ValueError("--episodes-from-stdin flies seeded forests one after another from their starts: it "
                             "needs --in-flight, and neither --obstacles nor --start")
        if args.log is not None and SEED_FIELD not in args.log:
            raise ValueError(f"--log {args.log}: with --episodes-from-stdin it names each episode's log: put "
                             f"{SEED_FIELD} in it (e.g. vehicle-{SEED_FIELD}.jsonl)")


SEED_FIELD = "{seed}"
MAX_SEED = 2 ** 63 - 1


def episode_log(template, seed):
    return None if template is None else template.replace(SEED_FIELD, str(seed))


def parse_request(line: str) -> int:
    """The seed of a request line ``next SEED``; ValueError saying what is wrong."""
    words = line.split()
    if len(words) != 2 or words[0] != "next" or not words[1].isdigit() or int(words[1]) > MAX_SEED:
        raise ValueError(f"expected `next SEED` (SEED an integer 0..{MAX_SEED}), got {line[:80]!r}")
    return int(words[1])


def _event(**fields) -> None:
    import json

    print(json.dumps(fields), flush=True)


def main(args) -> int:
    import signal

    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.sim.config import EnvConfig, forest_config

    # Every bad argument is one line and exit 2 (argparse's usage code, as eval, train and
    # fly give), before a socket is opened: never a traceback.
    def error(text: str) -> int:
        print(f"deepflight sitl: error: {text}", file=sys.stderr)
        return 2

    try:
        _check_args(args)
        env = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain", sensor=args.sensor or "rgb")
        obstacles, start = load_scene(args.obstacles) if args.obstacles else (None, None)
        if args.start is not None:
            start = args.start
        signing_key = None
        if args.signing_key is not None:
            from deepflight.link.signing import load_key

            signing_key = load_key(args.signing_key)  # SigningKeyError is a ValueError: one line, exit 2
        if start is not None:
            x, y, heading = (float(v) for v in start)
            start = (x, y, math.radians(90.0 - heading))
        cfg = SitlConfig(autopilot=args.autopilot, sysid=args.sysid, listen_host=args.listen[0],
                         listen_port=args.listen[1],
                         targets=tuple(args.target or SitlConfig.targets),
                         camera_targets=tuple(args.camera_target or SitlConfig.camera_targets),
                         scan_targets=tuple(args.scan_target or SitlConfig.scan_targets),
                         camera_rate_hz=(args.camera_rate if args.camera_rate is not None else
                                         env.policy_hz if args.lockstep else 30.0),
                         speed=args.speed if args.speed is not None else 1.0, seed=args.seed, obstacles=obstacles,
                         log_path=episode_log(args.log, args.seed), env=env, signing_key=signing_key, lockstep=args.lockstep,
                         lockstep_timeout_s=args.lockstep_timeout, in_flight=args.in_flight,
                         exit_on_collision=args.exit_on_collision,
                         **({"start": start} if start is not None else {}))
    except ValueError as e:
        return error(str(e))
    try:
        sitl = Sitl(cfg)
    except ValueError as e:  # a scene the forest builder refuses (it names the bad obstacle)
        return error(f"--obstacles {args.obstacles}: {e}" if args.obstacles else str(e))
    except OSError as e:  # an address in use or not this machine's, an unwritable --log
        print(f"deepflight sitl: cannot start: {e}", file=sys.stderr)
        return 1

    def _term(signum, frame):
        sitl.stop()

    signal.signal(signal.SIGTERM, _term)
    print(f"deepflight sitl: {cfg.autopilot} sysid {cfg.sysid} on udp {cfg.listen_host}:{sitl.port}, "
          f"telemetry to {', '.join(f'{h}:{p}' for h, p in cfg.targets)}, "
          f"camera to {', '.join(f'{h}:{p}' for h, p in cfg.camera_targets)} at {cfg.camera_rate_hz:g} Hz, "
          f"{'lockstep' if cfg.lockstep else f'speed {cfg.speed:g}x'}{', in flight' if cfg.in_flight else ''}"
          f"{', MAVLink 2 signing on' if cfg.signing_key else ''}", flush=True)
    try:
        summary = _fly(sitl, args, cfg)
    except KeyboardInterrupt:
        sitl.stop()
        summary = None
    finally:
        sitl.close()
    if summary is not None:
        print(f"deepflight sitl: {summary['sim_s']:.1f} s simulated in {summary['wall_s']:.1f} s "
              f"({summary['speed_held']:.2f}x), {summary['collisions']} collision(s), "
              f"{summary['lag_events']} lag event(s)", file=sys.stderr)
        if summary["counters"]["stale_setpoints"]:
            print(f"deepflight sitl: {summary['counters']['stale_setpoints']} stale setpoint(s) dropped (stamped "
                  "earlier than one already taken: duplicated or reordered on the link)", file=sys.stderr)
        if summary["lockstep_timeouts"]:
            return 1  # the runner stopped answering: said on stderr and in the run log
        if summary["signing_drops"] is not None:
            print("deepflight sitl: signing drops: " + ", ".join(f"{k} {v}" for k, v in summary["signing_drops"].items()),
                  file=sys.stderr)
    return 0


def _fly(sitl, args, cfg) -> dict:
    """The run, and with --episodes-from-stdin the runs that follow it on request; the last one's summary."""
    from deepflight.autopilot_bridge.sitl import LineReader

    requests = LineReader(sys.stdin.fileno()) if args.episodes_from_stdin else None
    seed, episodes = args.seed, 1
    while True:
        summary = sitl.run(args.duration)
        by_itself = not sitl.stop_requested and not summary["lockstep_timeouts"]
        why = ("collision" if cfg.exit_on_collision and summary["collisions"] else f"{summary['sim_s']:.1f} s flown")
        if requests is not None:
            sitl.log.close()  # whole on disk before the harness, told it ended, reads it
            _event(event="ended", seed=seed, episode=episodes, why=why if by_itself else
                   "lockstep timeout" if summary["lockstep_timeouts"] else "stopped",
                   log=episode_log(args.log, seed), sim_s=summary["sim_s"], wall_s=summary["wall_s"])
        if not by_itself:
            return summary
        if requests is None:
            if args.linger > 0:
                sitl.linger(args.linger, why)
            return summary
        announce = True
        while True:
            line = sitl.linger(math.inf, why, requests, announce)
            if line is None:  # EOF on stdin, or SIGTERM
                return summary
            try:
                seed = parse_request(line)
                break
            except ValueError as e:
                _event(event="refused", error=str(e))
                announce = False
        try:
            sitl.next_episode(seed, episode_log(args.log, seed))
        except OSError as e:  # an unwritable log: the run cannot be kept
            _event(event="refused", error=f"--log {episode_log(args.log, seed)}: {e}")
            return summary
        episodes += 1
        _event(event="started", seed=seed, episode=episodes, log=episode_log(args.log, seed))
