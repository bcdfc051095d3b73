"""``deepflight sitl-eval``: evaluate a model end to end, vehicle and runner as separate processes.

Writes the same table and JSON as ``deepflight eval`` (episode i: the forest of seed S+i).
"""
import argparse
import os
import sys

from deepflight.cli import add_forest_option

from deepflight.common.seeds import EVAL_SEED_BASE


def configure(parser):
    parser.add_argument("--model", default="models/dqn.ts", help="exported model (default models/dqn.ts)")
    parser.add_argument("--backend", choices=("auto", "ts", "int8", "onnx"), default="auto")
    parser.add_argument("--episodes", type=int, default=10, help="episodes (default 10)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                        help="episode i flies forest seed+i, as `deepflight eval` (default %d)" % EVAL_SEED_BASE)
    parser.add_argument("--speed", type=float, default=None, help="the vehicle's real-time factor F (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="fly each episode in lockstep (`sitl --lockstep --in-flight`): from the env's start "
                             "pose, as fast as the CPU allows, deterministic; with --compare, count the episodes "
                             "identical to `deepflight eval`'s")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    add_forest_option(parser)
    parser.add_argument("--json", metavar="OUT.json", help="write the results as `deepflight eval --json` does")
    parser.add_argument("--plot", metavar="OUT.png", help="the collision-free curve (paper Fig. 8)")
    parser.add_argument("--workdir", metavar="DIR", help="keep every episode's logs here (default: a temp dir)")
    parser.add_argument("--compare", action="store_true",
                        help="also evaluate the model in process (`deepflight eval`) on the same forests and "
                             "test the two avoidance rates for equality (two-proportion z-test, 95 %%)")


def main(args):
    import tempfile

    from deepflight.onboard.inference import ModelRefused, Policy

    if args.lockstep and args.speed is not None:
        print("deepflight sitl-eval: error: --speed has no meaning with --lockstep (time follows the runner)",
              file=sys.stderr)
        return 2
    speed = 1.0 if args.speed is None else args.speed
    if args.episodes < 1 or args.seed < 0 or not 0.1 <= speed <= 20:
        print("deepflight sitl-eval: error: need --episodes >= 1, --seed >= 0, --speed in [0.1, 20]", file=sys.stderr)
        return 2
    try:
        Policy(args.model, args.backend, warmup=1)  # refuse here, not in every episode
    except ModelRefused as e:
        print("deepflight sitl-eval: error: %s" % e, file=sys.stderr)
        return 2
    from deepflight.harness.sitl_eval import (episode_identity, episode_result, fly_episode, format_identity,
                                              runner_summary, scene_for_seed, two_proportion_test)
    from deepflight.policy import evaluate as ev
    from deepflight.sim.config import EnvConfig, forest_config
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=forest_config(args.forest))  # --forest was checked when it was parsed
    env = ForestEnv(config)
    workdir = args.workdir or tempfile.mkdtemp(prefix="sitl-eval-")
    results, latencies, walls = [], [], []
    for i in range(args.episodes):
        seed = args.seed + i
        forest, start = scene_for_seed(env, seed)
        run = fly_episode(args.model, forest, start, os.path.join(workdir, "ep%04d" % i), speed=speed,
                          backend=args.backend, autopilot=args.autopilot,
                          lockstep=(seed, config.forest.name) if args.lockstep else None)
        try:
            r = episode_result(seed, run, forest, config)
        except RuntimeError as e:
            print("deepflight sitl-eval: episode %d (seed %d): %s" % (i, seed, e), file=sys.stderr)
            env.close()
            return 1
        results.append(r)
        walls.append(run.wall_s)
        s = runner_summary(run)
        if s and s.get("latency_ms_p50") is not None:
            latencies.append((s["latency_ms_p50"], s["latency_ms_p99"], s["setpoint_rate_hz"]))
        print("episode %d/%d seed %d: %.1f m, %d encountered, %s (%s, %.0f s wall)"
              % (i + 1, args.episodes, seed, r.distance_m, r.obstacles_encountered,
                 "crash" if r.crashed else "no crash", run.ended, run.wall_s), file=sys.stderr, flush=True)
    env.close()
    summary = ev.summarize("dqn-sitl", results, args.seed, config)
    summary["paper"] = ev._paper_row("dqn")  # a trained model sits beside the paper's DQN
    summary["model_path"] = os.path.abspath(args.model)
    summary["full_stack"] = {"speed": None if args.lockstep else speed, "lockstep": args.lockstep,
                             "autopilot": args.autopilot, "backend": args.backend, "workdir": workdir,
                             "wall_s": sum(w for w in walls)}
    if latencies:
        lat = list(zip(*latencies))
        summary["full_stack"].update({"runner_latency_ms_p50_median": sorted(lat[0])[len(lat[0]) // 2],
                                      "runner_latency_ms_p99_max": max(lat[1]),
                                      "setpoint_rate_hz_min": min(lat[2])})
    table = [summary]
    if args.compare:
        import functools

        from deepflight.policy.baselines import make_policy

        inproc_results = ev.evaluate(functools.partial(make_policy, args.model), args.episodes, args.seed, config,
                                     progress=False, keep_paths=args.episodes if args.lockstep else 0)
        inproc = ev.summarize("dqn", inproc_results, args.seed, config)
        z, same = two_proportion_test(summary["crashes"], summary["obstacles_encountered"], inproc["crashes"],
                                      inproc["obstacles_encountered"])
        summary["in_process"] = {k: inproc[k] for k in ("obstacles_encountered", "crashes", "avoidance_rate",
                                                        "mean_distance_m", "collision_free")}
        summary["in_process"]["episodes_detail"] = inproc["episodes_detail"]
        summary["two_proportion_test"] = {"z": z, "equal_at_95": same}
        if args.lockstep:
            summary["lockstep"] = episode_identity(results, inproc_results)
        table.append(inproc)
    print(ev.format_table(table))
    if args.compare:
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
