"""``deepflight sitl-eval``: evaluate a model end to end, vehicle and runner as separate processes.

Writes the same table and JSON as ``deepflight eval`` (episode i: the forest of seed S+i). With
``--mission`` every episode is the env's mission of its seed (``deepflight eval --goal``'s):
its goal uploaded to the vehicle as a mission by a ground station's client, flown by the
runner (``fly --mission``), scored in the mission table; in lockstep compared with the env's
episode of the same seed, episode by episode.

In lockstep (without --mission or --ray) ``--workers`` pairs of processes (default 2) fly the
episodes back to back, each pair one vehicle and one runner for all its episodes
(:func:`~deepflight.harness.sitl_eval.fly_back_to_back`); otherwise each episode starts its own pair.
"""
import contextlib
import os
import sys
import time

from deepflight.cli.options import add_forest_option, add_looks_option, add_ray_option

from deepflight.common.goal import DEFAULT_WEIGHT
from deepflight.common.modelfile import EXPORTED
from deepflight.common.seeds import EVAL_SEED_BASE
from deepflight.onboard.config import DEFAULT_MODEL
from deepflight.onboard.inference import AUTO


def configure(parser):
    parser.add_argument("--model", default=DEFAULT_MODEL, help="exported model (default %s)" % DEFAULT_MODEL)
    parser.add_argument("--backend", choices=(AUTO,) + EXPORTED, default=AUTO)
    parser.add_argument("--episodes", type=int, default=10, help="episodes (default 10)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                        help="episode i flies forest seed+i, as `deepflight eval` (default %d)" % EVAL_SEED_BASE)
    parser.add_argument("--speed", type=float, default=None, help="the vehicle's real-time factor F (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="fly each episode in lockstep (`sitl --lockstep --in-flight`): from the env's start "
                             "pose, as fast as the CPU allows, deterministic; with --compare, count the episodes "
                             "identical to `deepflight eval`'s")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="with --lockstep: N vehicle-and-runner pairs at once, each flying its episodes back "
                             "to back (one vehicle and one runner kept across them: `sitl --episodes-from-stdin`); "
                             "default 2. Missions and --ray start a pair per episode")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    add_forest_option(parser)
    add_looks_option(parser)
    parser.add_argument("--json", metavar="OUT.json", help="write the results as `deepflight eval --json` does")
    parser.add_argument("--plot", metavar="OUT.png", help="the collision-free curve (paper Fig. 8)")
    parser.add_argument("--workdir", metavar="DIR", help="keep every episode's logs here (default: a temp dir)")
    parser.add_argument("--compare", action="store_true",
                        help="also evaluate the model in process (`deepflight eval`) on the same forests and "
                             "test the two avoidance rates for equality (two-proportion z-test, 95 %%)")
    g = parser.add_argument_group("missions (the goal task, SPEC §1; docs/missions.md)")
    g.add_argument("--mission", type=float, nargs="?", const=100.0, default=None, metavar="DISTANCE_M",
                   help="every episode the env's mission of its seed (`deepflight eval --goal DISTANCE_M`, alone: "
                        "100 m): the goal uploaded as a waypoint and a LAND, flown by `fly --mission`; the mission "
                        "table; in lockstep compared with the env's episodes one by one")
    g.add_argument("--goal-weight", type=float, default=None, metavar="W",
                   help="the goal rule's weight (`fly --mission-weight`, `eval --goal-weight`; default %g)"
                        % DEFAULT_WEIGHT)
    add_ray_option(parser, "every episode as a Ray task: its vehicle and runner processes on one worker")
    parser.add_argument("--parallel", type=int, default=None, metavar="N",
                        help="with --ray: N episodes at once (default: 1; see the README for how many pairs a "
                             "machine holds without lag)")


def _workdir(args):
    """The folder for every episode's logs: --workdir, or a new temporary one."""
    import tempfile

    return os.path.abspath(args.workdir or tempfile.mkdtemp(prefix="sitl-eval-"))


def main(args):
    from dataclasses import replace

    from deepflight.onboard.inference import ModelRefused, Policy

    if args.lockstep and args.speed is not None:
        print("deepflight sitl-eval: error: --speed has no meaning with --lockstep (time follows the runner)",
              file=sys.stderr)
        return 2
    speed = 1.0 if args.speed is None else args.speed
    if args.episodes < 1 or args.seed < 0 or not 0.1 <= speed <= 20:
        print("deepflight sitl-eval: error: need --episodes >= 1, --seed >= 0, --speed in [0.1, 20]", file=sys.stderr)
        return 2
    if args.workers is not None and (not args.lockstep or args.workers < 1 or args.ray is not None):
        print("deepflight sitl-eval: error: --workers %s: needs --lockstep, no --ray, and N >= 1 (real-time "
              "episodes fly one at a time; on Ray, --parallel)" % args.workers, file=sys.stderr)
        return 2
    if args.parallel is not None and (args.ray is None or args.parallel < 1):
        print("deepflight sitl-eval: error: --parallel %s: needs --ray and N >= 1" % args.parallel, file=sys.stderr)
        return 2
    try:
        config, weight = _config(args)
    except ValueError as e:
        print("deepflight sitl-eval: error: %s" % e, file=sys.stderr)
        return 2
    try:
        # the vehicle streams, and the runner reads, the sensor the model's record names
        config = replace(config, sensor=_model_sensor(args.model))
        Policy(args.model, args.backend, warmup=1, sensor=config.sensor)  # refuse here, not in every episode
    except ModelRefused as e:
        print("deepflight sitl-eval: error: %s" % e, file=sys.stderr)
        return 2
    from deepflight.harness.sitl_eval import episode_identity, fly_seed, format_identity, outcome, \
        two_proportion_test
    from deepflight.policy import evaluate as ev

    flight = dict(model=args.model, env_config=config, speed=speed, backend=args.backend, autopilot=args.autopilot,
                  lockstep=args.lockstep)
    if weight is not None:
        flight["mission_weight"] = weight
    back_to_back = args.lockstep and args.ray is None and weight is None
    workers = (args.workers or 2) if back_to_back else 1
    t_start = time.monotonic()
    with contextlib.ExitStack() as ray_up:
        if back_to_back:
            from deepflight.harness.sitl_eval import fly_back_to_back

            workdir = _workdir(args)
            outcomes = ray_up.enter_context(contextlib.closing(fly_back_to_back(
                [(i, args.seed + i) for i in range(args.episodes)], args.model, config, workdir, workers=workers,
                backend=args.backend, autopilot=args.autopilot,
                say=lambda text: print("deepflight sitl-eval: %s" % text, file=sys.stderr))))
        elif args.ray is None:
            workdir = _workdir(args)
            outcomes = (fly_seed(i, args.seed + i, workdir=os.path.join(workdir, "ep%04d" % i), **flight)
                        for i in range(args.episodes))
        else:
            from deepflight.scale.cluster import RayError, ray_session

            try:
                ray_up.enter_context(ray_session(args.ray, command="deepflight sitl-eval"))
            except RayError as e:
                print("deepflight sitl-eval: error: %s" % e, file=sys.stderr)
                return 2
            from deepflight.scale.sitl import fly_on_ray

            workdir = _workdir(args)  # made once Ray is up: a refused address leaves nothing behind
            outcomes = ray_up.enter_context(contextlib.closing(
                fly_on_ray(args.episodes, args.seed, workdir, parallel=args.parallel or 1, **flight)))
        done = {}
        for o in outcomes:
            if o.error is not None:
                print("deepflight sitl-eval: episode %d (seed %d): %s" % (o.index, o.seed, o.error), file=sys.stderr)
                return 1
            done[o.index] = o
            r = o.result
            what = ("%s in %.1f s" % (outcome(r), r.mission["time_s"]) if r.mission is not None
                    else "crash" if r.crashed else "no crash")
            print("episode %d/%d seed %d: %.1f m, %d encountered, %s (%s, %.0f s wall%s)"
                  % (o.index + 1, args.episodes, o.seed, r.distance_m, r.obstacles_encountered, what, o.ended,
                     o.wall_s, "" if args.ray is None else ", on %s" % o.host), file=sys.stderr, flush=True)
    ordered = [done[i] for i in range(args.episodes)]
    results, walls = [o.result for o in ordered], [o.wall_s for o in ordered]
    latencies = [(o.runner["latency_ms_p50"], o.runner["latency_ms_p99"], o.runner["setpoint_rate_hz"])
                 for o in ordered if o.runner and o.runner.get("latency_ms_p50") is not None]
    mission = weight is not None
    summary = ev.summarize("dqn-sitl" + (" w=%g" % weight if mission else ""), results, args.seed, config)
    if mission:
        summary["goal_weight"] = weight
        for d, o in zip(summary["episodes_detail"], ordered):  # the runner's own count, beside the steps
            d["runner_decisions"] = o.runner.get("decisions") if o.runner else None
    summary["paper"] = ev._paper_row("dqn")  # a trained model sits beside the paper's DQN
    summary["model_path"] = os.path.abspath(args.model)
    summary["full_stack"] = {"speed": None if args.lockstep else speed, "lockstep": args.lockstep,
                             "autopilot": args.autopilot, "backend": args.backend, "workdir": workdir,
                             "wall_s": sum(walls), "elapsed_s": time.monotonic() - t_start,
                             "back_to_back": back_to_back, "workers": workers if back_to_back else None}
    if args.ray is not None:
        summary["full_stack"].update({"ray": args.ray, "parallel": args.parallel or 1})
    if latencies:
        lat = list(zip(*latencies))
        summary["full_stack"].update({"runner_latency_ms_p50_median": sorted(lat[0])[len(lat[0]) // 2],
                                      "runner_latency_ms_p99_max": max(lat[1]),
                                      "setpoint_rate_hz_min": min(lat[2])})
    table = [summary]
    compare = args.compare or (mission and args.lockstep)  # a lockstep mission run is its comparison
    if compare:
        import functools

        from deepflight.policy.baselines import make_policy, policy_label

        inproc_results = ev.evaluate(functools.partial(make_policy, args.model, weight), args.episodes, args.seed,
                                     config, progress=False, keep_paths=args.episodes if args.lockstep else 0)
        inproc = ev.summarize(policy_label(args.model, weight) if mission else "dqn", inproc_results, args.seed,
                              config)
        z = same = None
        if not mission:  # missions are compared by their outcomes; few meet an obstacle before they end
            z, same = two_proportion_test(summary["crashes"], summary["obstacles_encountered"], inproc["crashes"],
                                          inproc["obstacles_encountered"])
            summary["two_proportion_test"] = {"z": z, "equal_at_95": same}
        summary["in_process"] = {k: inproc[k] for k in ("obstacles_encountered", "crashes", "avoidance_rate",
                                                        "mean_distance_m", "collision_free", "mission") if k in inproc}
        summary["in_process"]["episodes_detail"] = inproc["episodes_detail"]
        if args.lockstep:
            summary["lockstep"] = episode_identity(results, inproc_results)
        table.append(inproc)
    print(ev.format_mission_table(table) if mission else ev.format_table(table))
    if compare:
        if z is not None:
            print("full stack vs in process: z = %.2f, %s at 95 %%" % (z, "equal" if same else "DIFFERENT"))
        if args.lockstep:
            print(format_identity(summary["lockstep"]))
    if args.json:
        ev.write_json(summary, args.json)
        print("wrote %s" % args.json)
    if args.plot:
        ev.plot_collision_free([summary], args.plot)
        print("wrote %s" % args.plot)
    return 0


def _model_sensor(path):
    """The sensor the model's record names (rgb for a file without a record: the runner refuses it)."""
    from deepflight.common import modelfile

    try:
        return modelfile.file_sensor(path)
    except (OSError, ValueError):
        return "rgb"  # an unreadable file: the runner's own check says why


def _config(args):
    """(EnvConfig, goal weight or None without --mission); ValueError naming the option."""
    from dataclasses import replace

    from deepflight.common.goal import check_weight
    from deepflight.sim.config import EnvConfig, GoalConfig, forest_config

    config = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain")  # both checked when parsed
    if args.mission is None:
        if args.goal_weight is not None:
            raise ValueError("--goal-weight applies to missions: add --mission")
        return config, None
    if not args.mission > 0:
        raise ValueError("--mission %g: the goal's distance must be > 0 m" % args.mission)
    try:
        weight = check_weight(DEFAULT_WEIGHT if args.goal_weight is None else args.goal_weight)
    except ValueError as e:
        raise ValueError("--goal-weight: %s" % e) from None
    try:
        return replace(config, goal=GoalConfig(distance_m=args.mission)), weight
    except ValueError as e:
        raise ValueError("--mission %g: %s" % (args.mission, e)) from None

