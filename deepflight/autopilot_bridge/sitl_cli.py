"""``deepflight sitl``: the simulated MAVLink vehicle, as PX4 SITL (or ArduCopter) towards clients."""
from __future__ import annotations

import argparse
import math
import sys

from deepflight.cli import add_forest_option


def _hostport(text: str):
    from deepflight.autopilot_bridge.link import parse_hostport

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
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="personality: PX4 (default) or ArduCopter")
    parser.add_argument("--seed", type=int, default=0, help="random forest seed (default 0): the forest of "
                        "`ForestEnv.reset(seed=S)` in the same --forest")
    add_forest_option(parser)
    parser.add_argument("--obstacles", metavar="FILE.json",
                        help='scripted scene: [[x, y, radius], ...] or {"obstacles": [...], "start": [x, y, heading_deg]}')
    parser.add_argument("--start", type=_start, metavar="X,Y,HEADING_DEG",
                        help="start pose: ENU metres and compass heading (default 0,0,0: forest centre, north)")
    parser.add_argument("--speed", type=float, default=1.0, help="real-time factor F (default 1; 0: unpaced)")
    parser.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    parser.add_argument("--listen", type=_hostport, default=("0.0.0.0", 14580), metavar="[HOST:]PORT",
                        help="local UDP address the vehicle binds (default 0.0.0.0:14580)")
    parser.add_argument("--target", type=_hostport, action="append", metavar="[HOST:]PORT",
                        help="where telemetry goes, repeatable (default 127.0.0.1:14540 and 127.0.0.1:14550)")
    parser.add_argument("--camera-target", type=_hostport, action="append", metavar="[HOST:]PORT",
                        help="where camera frames go, repeatable (default 127.0.0.1:5600)")
    parser.add_argument("--camera-rate", type=float, default=30.0, help="camera frames per simulated second "
                        "(default 30; 0: off)")
    parser.add_argument("--log", metavar="FILE", help="run log, JSON lines (time, pose, mode, setpoints, collisions)")
    parser.add_argument("--duration", type=float, help="stop after this many simulated seconds")


def main(args) -> int:
    import json
    import signal

    from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
    from deepflight.sim.config import EnvConfig, forest_config

    try:
        env = EnvConfig(forest=forest_config(args.forest))
    except ValueError as e:
        print(f"deepflight sitl: error: {e}", file=sys.stderr)
        return 2
    obstacles, start = None, None
    if args.obstacles:
        with open(args.obstacles) as f:
            scene = json.load(f)
        if isinstance(scene, dict):
            obstacles = scene.get("obstacles", [])
            start = scene.get("start")
        else:
            obstacles = scene
        obstacles = tuple(tuple(o) for o in obstacles)
    if args.start is not None:
        start = args.start
    if start is not None:
        x, y, heading = (float(v) for v in start)
        start = (x, y, math.radians(90.0 - heading))
    cfg = SitlConfig(autopilot=args.autopilot, sysid=args.sysid, listen_host=args.listen[0],
                     listen_port=args.listen[1],
                     targets=tuple(args.target or (("127.0.0.1", 14540), ("127.0.0.1", 14550))),
                     camera_targets=tuple(args.camera_target or (("127.0.0.1", 5600),)),
                     camera_rate_hz=args.camera_rate, speed=args.speed, seed=args.seed, obstacles=obstacles,
                     log_path=args.log, env=env, **({"start": start} if start is not None else {}))
    sitl = Sitl(cfg)

    def _term(signum, frame):
        sitl.stop()

    signal.signal(signal.SIGTERM, _term)
    print(f"deepflight sitl: {cfg.autopilot} sysid {cfg.sysid} on udp {cfg.listen_host}:{sitl.port}, "
          f"telemetry to {', '.join(f'{h}:{p}' for h, p in cfg.targets)}, "
          f"camera to {', '.join(f'{h}:{p}' for h, p in cfg.camera_targets)} at {cfg.camera_rate_hz:g} Hz, "
          f"speed {cfg.speed:g}x", flush=True)
    try:
        summary = sitl.run(args.duration)
    except KeyboardInterrupt:
        sitl.stop()
        summary = None
    finally:
        sitl.close()
    if summary is not None:
        print(f"deepflight sitl: {summary['sim_s']:.1f} s simulated in {summary['wall_s']:.1f} s "
              f"({summary['speed_held']:.2f}x), {summary['collisions']} collision(s), "
              f"{summary['lag_events']} lag event(s)", file=sys.stderr)
    return 0
