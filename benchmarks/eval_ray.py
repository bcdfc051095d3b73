"""Evaluation episodes per second, in process and on Ray, and what Ray costs per episode (issue 15).

Runs the same ``--episodes`` evaluation (``deepflight eval``'s episodes: forests ``--seed`` on)
with each of ``--workers`` in process (``eval --workers N``: a process pool) and on a local Ray
(``eval --ray --workers N``: N episodes in flight as Ray tasks), checks that every run gives
the same episodes, and prints episodes/s for each and Ray's overhead per episode: the wall-time
difference against the process pool with as many workers, divided by the episodes. Worker
start-up (a ForestEnv and the model, once per process) counts on both sides; Ray's own start
(``ray.init``) is printed apart, and so is the round trip of an empty Ray task, the floor of
the per-episode cost.

    python benchmarks/eval_ray.py [--policy models/dqn.ts] [--episodes 20] [--workers 1 2 4]
"""
from __future__ import annotations

import argparse
import functools
import os
import time


def _fields(results) -> list:
    return [(r.seed, r.steps, r.distance_m, r.crashed, r.obstacles_encountered, r.episode_return) for r in results]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="models/dqn.ts", help="a baseline's name or a model file")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, nargs="+", default=None,
                    help="default: 1, 2, 4, ... up to the machine's cores")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    workers = args.workers or [w for w in (1, 2, 4, 8, 16, 32, 64) if w <= max(cores, 2)]

    from deepflight.policy.baselines import make_policy
    from deepflight.policy.evaluate import evaluate
    from deepflight.scale.cluster import LOCAL, ray_session
    from deepflight.sim.config import EnvConfig

    config = EnvConfig()
    local, on_ray, reference = {}, {}, None
    for w in workers:
        t0 = time.perf_counter()
        res = evaluate(functools.partial(make_policy, args.policy), args.episodes, args.seed, config, workers=w,
                       progress=False)
        local[w] = time.perf_counter() - t0
        assert reference is None or _fields(res) == _fields(reference), "the process pool's episodes differ"
        reference = reference or res
    t0 = time.perf_counter()
    with ray_session(LOCAL, num_cpus=max(max(workers), cores)):
        import ray

        from deepflight.scale.eval import ShippedPolicy, evaluate as evaluate_on_ray

        start_s = time.perf_counter() - t0

        @ray.remote
        def nothing():
            return None

        ray.get([nothing.remote() for _ in range(20)])  # workers up
        t0 = time.perf_counter()
        for _ in range(200):
            ray.get(nothing.remote())
        empty_ms = (time.perf_counter() - t0) / 200 * 1e3
        for w in workers:
            t0 = time.perf_counter()
            res = evaluate_on_ray(ShippedPolicy(args.policy), args.episodes, args.seed, config, workers=w,
                                  progress=False)
            on_ray[w] = time.perf_counter() - t0
            assert _fields(res) == _fields(reference), "Ray's episodes differ from the process pool's"
    steps = sum(r.steps for r in reference)
    print(f"{args.episodes} episodes of {args.policy} ({steps} env steps), {cores} cores; "
          f"load average {os.getloadavg()[0]:.2f}; every run gave the same episodes")
    print(f"Ray start {start_s:.1f} s (not counted below); an empty task's round trip {empty_ms:.2f} ms")
    print(f"{'workers':>7} {'in process ep/s':>16} {'on Ray ep/s':>12} {'Ray overhead per episode':>25}")
    for w in workers:
        print(f"{w:>7} {args.episodes / local[w]:>16.2f} {args.episodes / on_ray[w]:>12.2f} "
              f"{(on_ray[w] - local[w]) / args.episodes * 1e3:>22.0f} ms")


if __name__ == "__main__":
    main()
