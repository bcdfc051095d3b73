"""Lockstep full-stack episodes against real time (issues 13 and 31).

``--back-to-back N``: N evaluation forests as ``sitl-eval --lockstep`` flies them now, on
``--workers`` pairs of one vehicle and one runner each, kept across their episodes (issue 31);
prints the wall time of all N (from the first process start to the last episode's end),
episodes/s and the speed-up over real time, and with ``--check`` how many are identical to
the in-process evaluation (run afterwards, not timed).

    python benchmarks/lockstep.py --back-to-back 100 [--workers 2] [--check]

Without it (issue 13's measurement): flies ``--episodes`` evaluation forests of the shipped model through the whole stack in
lockstep (``sitl --lockstep --in-flight`` and ``fly`` as two processes over MAVLink and the
frame stream, as ``sitl-eval --lockstep`` does) and prints, per episode and in all:
simulated seconds flown, wall seconds taken (process start-up included, and without it:
from the runner's first decision to the vehicle's exit), and the speed-up over real time.
A real-time episode takes its simulated length in wall time by definition (1x); the
``sitl-eval`` default of ``--speed 1`` makes a 100-episode comparison take as long as the
episodes are. Each lockstep episode is also checked against the in-process env episode.

    python benchmarks/lockstep.py [--episodes 5] [--seed 1000000] [--forest paper]
"""
from __future__ import annotations

import argparse
import json
import tempfile

from deepflight.cli.options import add_forest_option
from deepflight.common.seeds import EVAL_SEED_BASE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    ap.add_argument("--model", default="models/dqn.ts")
    add_forest_option(ap)
    ap.add_argument("--back-to-back", type=int, default=None, metavar="N",
                    help="N episodes back to back on --workers pairs (issue 31)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--check", action="store_true", help="with --back-to-back: compare with the in-process episodes")
    args = ap.parse_args()
    if args.back_to_back is not None:
        back_to_back(args)
        return

    from deepflight.harness.sitl_eval import episode_result, fly_episode, scene_for_seed
    from deepflight.policy.baselines import make_policy
    from deepflight.policy.evaluate import run_episode
    from deepflight.sim.config import EnvConfig, forest_config
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(forest=forest_config(args.forest))
    env = ForestEnv(config)
    policy = make_policy(args.model)
    work = tempfile.mkdtemp(prefix="lockstep-bench-")
    total_sim = total_wall = total_flight_wall = 0.0
    identical = 0
    print(f"{'seed':>8} {'sim s':>7} {'wall s':>7} {'flight wall s':>13} {'x real time':>11} {'x (flight)':>10}  equal")
    for i in range(args.episodes):
        seed = args.seed + i
        forest, start = scene_for_seed(env, seed)
        run = fly_episode(args.model, forest, start, f"{work}/ep{i:04d}", lockstep=(seed, config.forest.name))
        r = episode_result(seed, run, forest, config)
        ref = run_episode(env, policy, seed)
        same = (r.steps, r.crashed, r.obstacles_encountered, r.distance_m) == \
            (ref.steps, ref.crashed, ref.obstacles_encountered, ref.distance_m)
        identical += same
        sim_s = r.steps / config.policy_hz
        records = [json.loads(line) for line in open(run.vehicle_log)]
        walls = [x["wall_s"] for x in records if x["type"] == "state"]
        flight_wall = walls[-1] - walls[0] if len(walls) > 1 else float("nan")
        total_sim, total_wall, total_flight_wall = total_sim + sim_s, total_wall + run.wall_s, \
            total_flight_wall + flight_wall
        print(f"{seed:>8} {sim_s:>7.1f} {run.wall_s:>7.1f} {flight_wall:>13.1f} {sim_s / run.wall_s:>11.1f} "
              f"{sim_s / flight_wall:>10.1f}  {'yes' if same else 'NO'}", flush=True)
    env.close()
    print(f"\n{args.episodes} lockstep episodes ({config.forest.name}): {total_sim:.0f} s simulated in "
          f"{total_wall:.0f} s wall: {args.episodes / total_wall:.3f} episodes/s, {total_sim / total_wall:.1f}x real "
          f"time with process start-up, {total_sim / total_flight_wall:.1f}x in flight; real time: "
          f"{args.episodes / total_sim:.3f} episodes/s (1.0x). Identical to the env: {identical} of {args.episodes}")


def back_to_back(args) -> None:
    import functools
    import time

    from deepflight.harness.sitl_eval import episode_identity, fly_back_to_back, format_identity
    from deepflight.policy import evaluate as ev
    from deepflight.policy.baselines import make_policy
    from deepflight.sim.config import EnvConfig, forest_config

    config = EnvConfig(forest=forest_config(args.forest))
    work = tempfile.mkdtemp(prefix="lockstep-bench-")
    n = args.back_to_back
    t0 = time.monotonic()
    outcomes = []
    for o in fly_back_to_back([(i, args.seed + i) for i in range(n)], args.model, config, work, workers=args.workers):
        if o.error is not None:
            raise SystemExit(f"episode {o.index} (seed {o.seed}): {o.error}")
        outcomes.append(o)
        print(f"{len(outcomes):>4}/{n} seed {o.seed}: {o.result.steps / config.policy_hz:6.1f} s simulated in "
              f"{o.wall_s:5.1f} s wall", flush=True)
    wall = time.monotonic() - t0
    sim = sum(o.result.steps for o in outcomes) / config.policy_hz
    print(f"\n{n} lockstep episodes back to back on {args.workers} worker(s) ({config.forest.name}): {sim:.0f} s "
          f"simulated in {wall:.0f} s wall, process start-ups included: {n / wall:.3f} episodes/s, {sim / wall:.1f}x "
          f"real time; {sum(o.result.steps for o in outcomes) / wall:.0f} env steps/s")
    if args.check:
        outcomes.sort(key=lambda o: o.index)
        inproc = ev.evaluate(functools.partial(make_policy, args.model), n, args.seed, config, progress=False,
                             keep_paths=n)
        print(format_identity(episode_identity([o.result for o in outcomes], inproc)))


if __name__ == "__main__":
    main()
