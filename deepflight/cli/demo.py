"""``deepflight demo``: the shipped model flies one forest through the whole stack.

Starts ``deepflight sitl`` and ``deepflight fly`` as separate processes (MAVLink and the
camera stream over loopback), flies about a minute, prints a summary and writes a
top-down plot of the flight and its video (``deepflight replay`` of the flight's logs, the
runner keeping its policy frames).

With ``--mission`` the harness, as a ground station, uploads a three-waypoint mission through
the forest (legs of 20 m from the start heading, ``harness/ground_station.py``
``forest_mission``) before the runner starts; the runner flies it (``fly --mission``) and hands
the landing back after the last waypoint. The plot and the video draw the waypoints, their
acceptance circles and the planned legs; the mission is kept as a QGroundControl plan file
(``mission.plan`` in the workdir) for ``deepflight view --mission``.
"""
import math
import os
import sys

from deepflight.cli.options import add_forest_option, add_looks_option, add_sensor_option
from deepflight.common.goal import DEFAULT_WEIGHT
from deepflight.common.modelfile import EXPORTED, FILE_NAMES, TS
from deepflight.common.seeds import EVAL_SEED_BASE
from deepflight.onboard.config import DEFAULT_MODEL
from deepflight.onboard.inference import AUTO

# The shipped model of each sensor (docs/sensors.md).
SENSOR_MODELS = {"rgb": DEFAULT_MODEL, "depth": "models/depth/" + FILE_NAMES[TS], "laser": "models/laser/" + FILE_NAMES[TS]}
MISSION_LEG_M = 20.0  # each of the demo mission's three legs
MISSION_TURNS_RAD = (0.0, 0.5, -1.0)  # each leg's turn from the one before (the first: the start heading)


def configure(parser):
    parser.add_argument("--model", default=None,
                        help="exported model (default: the shipped model of --sensor: %s for rgb, %s for depth, "
                             "%s for laser)" % (DEFAULT_MODEL, SENSOR_MODELS["depth"], SENSOR_MODELS["laser"]))
    add_sensor_option(parser)
    parser.add_argument("--backend", choices=(AUTO,) + EXPORTED, default=AUTO)
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                        help="forest seed, as `deepflight eval` (default %d)" % EVAL_SEED_BASE)
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of flight under the policy (default 60; with --mission twice the planned path)")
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
    g = parser.add_argument_group("a mission (docs/missions.md)")
    g.add_argument("--mission", action="store_true",
                   help="upload a three-waypoint mission through the forest (legs of %g m) and let the runner fly "
                        "it (`fly --mission`); --duration defaults to twice the planned path" % MISSION_LEG_M)
    g.add_argument("--goal-weight", type=float, default=None, metavar="W",
                   help="with --mission: the goal rule's weight (`fly --mission-weight`, default %g)" % DEFAULT_WEIGHT)


def main(args):
    import tempfile

    from deepflight.onboard.inference import ModelRefused, Policy

    from deepflight.common import modelfile

    sensor = args.sensor
    if args.model is None:
        args.model = SENSOR_MODELS[sensor or "rgb"]
    elif sensor is None and os.path.isfile(args.model):
        try:  # the model's own sensor: the vehicle streams what it reads
            sensor = modelfile.file_sensor(args.model)
        except ValueError:
            pass  # the runner's check below says what is wrong with the file
    sensor = sensor or "rgb"
    try:
        policy = Policy(args.model, args.backend, warmup=1, sensor=sensor)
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
    if args.goal_weight is not None and not args.mission:
        print("deepflight demo: error: --goal-weight applies to a mission: add --mission", file=sys.stderr)
        return 2
    if args.goal_weight is not None and not (math.isfinite(args.goal_weight) and args.goal_weight >= 0):
        print("deepflight demo: error: --goal-weight %g: must be a finite number >= 0" % args.goal_weight,
              file=sys.stderr)
        return 2
    planned_s = 2 * MISSION_LEG_M * len(MISSION_TURNS_RAD)  # twice the planned path at 1 m/s, the goal task's limit
    duration = args.duration if args.duration is not None else (planned_s if args.mission else 60.0)
    top = 300.0 if args.mission else 100.0
    if not 1.0 <= duration <= top or not 0.1 <= speed <= 20:
        print("deepflight demo: error: --duration must be in [1, %g] s and --speed in [0.1, 20]" % top,
              file=sys.stderr)
        return 2
    from deepflight.harness.sitl_eval import episode_result, fly_episode, runner_summary, scene_for_seed
    from deepflight.sim.config import EnvConfig, forest_config
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain",  # both checked when parsed
                       sensor=sensor)
    env = ForestEnv(config)
    forest, start = scene_for_seed(env, args.seed)
    env.close()
    workdir = args.workdir or tempfile.mkdtemp(prefix="deepflight-demo-")
    mission = None
    if args.mission:
        from deepflight.harness.ground_station import forest_mission

        mission = forest_mission(start, (MISSION_LEG_M,) * len(MISSION_TURNS_RAD), MISSION_TURNS_RAD,
                                 alt_m=config.altitude_m)
    print("deepflight demo: %s flies %s forest %d in %s looks for %.0f s (%s)%s; logs in %s"
          % (policy.describe(), config.forest.name, args.seed, config.looks, duration,
             "lockstep" if args.lockstep else "vehicle at %gx" % speed,
             ", a mission of %d waypoints" % len(mission.waypoints) if mission else "", workdir), flush=True)
    run = fly_episode(args.model, forest, start, workdir, speed=speed, max_s=duration,
                      backend=args.backend, autopilot=args.autopilot,
                      lockstep=(args.seed, config.forest.name) if args.lockstep else None,
                      record_frames=os.path.join(workdir, "frames"), looks=(config.looks, args.seed),
                      mission=mission, mission_weight=args.goal_weight if mission else None, sensor=sensor)
    try:
        r = episode_result(args.seed, run, forest, config, max_s=duration,
                           goal=mission.waypoints[-1] if mission else None,
                           arrival_radius_m=mission.radius_m if mission else None)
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
    from deepflight.ground.flightlog import LogError, load_flight
    from deepflight.ground.replay import FlightRenderer, VideoError, write_video

    try:
        flight = load_flight([run.vehicle_log, run.runner_log])
    except LogError as e:
        print("deepflight demo: %s" % e, file=sys.stderr)
        return 1
    title = "%s forest %d: %.0f m, %s" % (config.forest.name, args.seed, r.distance_m,
                                          "collision" if r.crashed else "no collision")
    if mission:
        reached = _waypoints_reached(flight, run.land_seq)
        print("  mission:           %d of %d waypoints reached, %s; plan file %s (deepflight view --mission)"
              % (reached, len(flight.waypoints), "landing handed back" if r.mission["reached"] else run.ended,
                 os.path.join(workdir, "mission.plan")))
        title += ", %d of %d waypoints" % (reached, len(flight.waypoints))
    _plot(forest, r, args.plot, config.reward.safe_distance_m, title, flight.waypoints)
    print("wrote %s" % args.plot)
    video = args.video or os.path.splitext(args.plot)[0] + ".mp4"
    try:
        n = write_video(FlightRenderer(flight), video)
    except (LogError, VideoError) as e:
        print("deepflight demo: no video: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s (%d frames at 10 Hz of vehicle time; deepflight replay %s %s -o FILE.mp4 draws it again)"
          % (video, n, run.vehicle_log, run.runner_log))
    return 0


def _waypoints_reached(flight, land_seq):
    """How many waypoints the runner left behind: MISSION_CURRENT moved past them (it names the
    next item once one is reached)."""
    seqs = [w.seq for w in flight.waypoints]
    newest = max((seq for _, seq in flight.mission_current), default=None)
    if newest is None or not seqs:
        return 0
    return sum(seq < newest for seq in seqs) if newest != land_seq else len(seqs)


def _plot(forest, result, path, zone_m, title, waypoints=()):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from deepflight.ground.drawing import LEG, WAYPOINT
    from deepflight.sim.topdown import draw_topdown

    fig, ax = plt.subplots(figsize=(6, 6))
    draw_topdown(ax, forest, [result.path], crashed=[result.crashed], zone_m=zone_m)
    if waypoints:  # the planned legs from the start, each waypoint and its acceptance circle
        rgb = tuple(c / 255.0 for c in WAYPOINT[::-1])
        xs, ys = [result.path[0][0]] + [w.x for w in waypoints], [result.path[0][1]] + [w.y for w in waypoints]
        ax.plot(xs, ys, "--", color=tuple(c / 255.0 for c in LEG[::-1]), lw=1.5, label="planned legs", zorder=3)
        for w in waypoints:
            ax.add_patch(Circle((w.x, w.y), w.radius_m, fill=False, edgecolor=rgb, lw=1.2, zorder=3))
        ax.plot([w.x for w in waypoints], [w.y for w in waypoints], "o", color=rgb, ms=7, label="waypoints",
                zorder=4)
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        m = 4.0
        ax.set_xlim(min(x0, min(xs) - m), max(x1, max(xs) + m))
        ax.set_ylim(min(y0, min(ys) - m), max(y1, max(ys) + m))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
