"""Lockstep full-stack episodes against real time (issue 13).

Flies ``--episodes`` evaluation forests of the shipped model through the whole stack in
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

from deepflight.cli import add_forest_option
from deepflight.common.seeds import EVAL_SEED_BASE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    ap.add_argument("--model", default="models/dqn.ts")
    add_forest_option(ap)
    args = ap.parse_args()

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


if __name__ == "__main__":
    main()
