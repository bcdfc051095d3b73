"""``deepflight demo``: the shipped model flies one forest through the whole stack.

Starts ``deepflight sitl`` and ``deepflight fly`` as separate processes (MAVLink and the
camera stream over loopback), flies about a minute, prints a summary and writes a
top-down plot of the flight and its video (``deepflight replay`` of the flight's logs, the
runner keeping its policy frames).
"""
import os
import sys

from deepflight.cli.options import add_forest_option, add_looks_option
from deepflight.common.modelfile import EXPORTED
from deepflight.common.seeds import EVAL_SEED_BASE
from deepflight.onboard.config import DEFAULT_MODEL
from deepflight.onboard.inference import AUTO


def configure(parser):
    parser.add_argument("--model", default=DEFAULT_MODEL, help="exported model (default: the shipped %s)" % DEFAULT_MODEL)
    parser.add_argument("--backend", choices=(AUTO,) + EXPORTED, default=AUTO)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                        help="forest seed, as `deepflight eval` (default %d)" % EVAL_SEED_BASE)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of flight under the policy (default 60)")
    parser.add_argument("--speed", type=float, default=None, help="the vehicle's real-time factor (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="fly in lockstep from the env's start pose (`sitl --lockstep --in-flight`): as fast as "
                             "the CPU allows, and the very flight `deepflight eval` flies in this forest")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    add_forest_option(parser)
    add_looks_option(parser)
    parser.add_argument("--plot", default="demo.png", metavar="OUT.png", help="top-down plot (default demo.png)")
    parser.add_argument("--video", metavar="OUT.mp4",
                        help="the flight's video, as `deepflight replay` draws it (default: beside the plot, "
                             "demo.mp4)")
    parser.add_argument("--workdir", metavar="DIR", help="keep the vehicle's and runner's logs here")


def main(args):
    import tempfile

    from deepflight.onboard.inference import ModelRefused, Policy

    try:
        policy = Policy(args.model, args.backend, warmup=1)
    except ModelRefused as e:
        print("deepflight demo: error: %s" % e, file=sys.stderr)
        if not os.path.exists(args.model):
            print("  (the shipped model lands in models/; or pass --model DIR/dqn.ts from `deepflight export`)",
                  file=sys.stderr)
        return 2
    if args.lockstep and args.speed is not None:
        print("deepflight demo: error: --speed has no meaning with --lockstep (time follows the runner)", file=sys.stderr)
        return 2
    speed = 1.0 if args.speed is None else args.speed
    if not 1.0 <= args.duration <= 100.0 or not 0.1 <= speed <= 20:
        print("deepflight demo: error: --duration must be in [1, 100] s and --speed in [0.1, 20]", file=sys.stderr)
        return 2
    from deepflight.harness.sitl_eval import episode_result, fly_episode, runner_summary, scene_for_seed
    from deepflight.sim.config import EnvConfig, forest_config
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain")  # both checked when parsed
    env = ForestEnv(config)
    forest, start = scene_for_seed(env, args.seed)
    env.close()
    workdir = args.workdir or tempfile.mkdtemp(prefix="deepflight-demo-")
    print("deepflight demo: %s flies %s forest %d in %s looks for %.0f s (%s); logs in %s"
          % (policy.describe(), config.forest.name, args.seed, config.looks, args.duration,
             "lockstep" if args.lockstep else "vehicle at %gx" % speed, workdir), flush=True)
    run = fly_episode(args.model, forest, start, workdir, speed=speed, max_s=args.duration,
                      backend=args.backend, autopilot=args.autopilot,
                      lockstep=(args.seed, config.forest.name) if args.lockstep else None,
                      record_frames=os.path.join(workdir, "frames"), looks=(config.looks, args.seed))
    try:
        r = episode_result(args.seed, run, forest, config, max_s=args.duration)
    except RuntimeError as e:
        print("deepflight demo: %s" % e, file=sys.stderr)
        return 1
    s = runner_summary(run) or {}
    passed = r.obstacles_encountered - (1 if r.crashed else 0)
    lat = ("p50 %.2f ms, p99 %.2f ms" % (s["latency_ms_p50"], s["latency_ms_p99"])
           if s.get("latency_ms_p50") is not None else "n/a")
    print("  flown:             %.1f s of vehicle time, %.1f m" % (r.steps / 10.0, r.distance_m))
    print("  obstacles passed:  %d (encountered %d)" % (passed, r.obstacles_encountered))
    print("  collisions:        %d" % (1 if r.crashed else 0))
    print("  setpoint rate:     %.1f Hz (wall clock), decisions %.1f Hz of vehicle time"
          % (s.get("setpoint_rate_hz", 0.0), s.get("decision_rate_camera_hz", 0.0)))
    print("  latency:           %s frame-to-setpoint (inference p50 %.2f ms)"
          % (lat, s.get("infer_ms_p50") or float("nan")))
    title = "%s forest %d: %.0f m, %s" % (config.forest.name, args.seed, r.distance_m,
                                          "collision" if r.crashed else "no collision")
    _plot(forest, r, args.plot, config.reward.safe_distance_m, title)
    print("wrote %s" % args.plot)
    video = args.video or os.path.splitext(args.plot)[0] + ".mp4"
    from deepflight.ground.flightlog import LogError, load_flight
    from deepflight.ground.replay import FlightRenderer, VideoError, write_video

    try:
        n = write_video(FlightRenderer(load_flight([run.vehicle_log, run.runner_log])), video)
    except (LogError, VideoError) as e:
        print("deepflight demo: no video: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s (%d frames at 10 Hz of vehicle time; deepflight replay %s %s -o FILE.mp4 draws it again)"
          % (video, n, run.vehicle_log, run.runner_log))
    return 0


def _plot(forest, result, path, zone_m, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deepflight.sim.topdown import draw_topdown

    fig, ax = plt.subplots(figsize=(6, 6))
    draw_topdown(ax, forest, [result.path], crashed=[result.crashed], zone_m=zone_m)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
