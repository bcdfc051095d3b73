"""Evaluation throughput (issue 31 part 2): ``deepflight eval``'s machinery
(:func:`deepflight.policy.evaluate.evaluate`) flying a model over the evaluation forests.

Prints, in one run:
* where one evaluation step's time goes, measured in this process over the first
  ``--breakdown-episodes`` forests by timing the parts from outside (the benchmark wraps the
  env's and the policy's methods; nothing in the library keeps timers): physics (the 24
  controller/physics ticks), render (the camera: scene sync, the TinyRenderer call,
  compositing; and the call alone), the frame's conversion to 84x84 gray, the reward's laser,
  the network, and the rest (frame stack, metrics, info, Python);
* for each ``--workers`` count and ``--envs-per-worker`` K: the wall time of ``--episodes``
  episodes (seeds 1 000 000 on, as ``deepflight eval``), episodes/s and env steps/s, and
  whether every EpisodeResult (path included for the first three) is identical to the first
  row's. K > 1 flies K forests side by side in each worker with one batched forward pass per
  step (``deepflight eval --envs-per-worker K``). The forests are flown in ``--rounds``
  slices, every K flying each slice in turn, so that other jobs on the machine weigh on
  every K alike (a slice's last episodes fly in smaller batches: a K > 1 row is, if
  anything, slower than one run of all the forests). Beside the wall time, the CPU seconds
  the evaluation's processes used and env steps per CPU second: less moved by other jobs
  than the wall time is.

    python benchmarks/eval_speed.py [--model models/dqn.ts] [--episodes 200] [--workers 1 2]
                                    [--envs-per-worker 1 8] [--rounds 4] [--breakdown-episodes 16]

Pin it for a one-worker figure (``taskset -c 0``); two workers need both cores.
"""
from __future__ import annotations

import argparse
import functools
import os
import resource
import time
from collections import defaultdict
from dataclasses import asdict

import numpy as np

from deepflight.cli.options import add_forest_option
from deepflight.common.seeds import EVAL_SEED_BASE
from deepflight.policy import evaluate as ev
from deepflight.policy.baselines import make_policy
from deepflight.sim.config import EnvConfig, forest_config

PARTS = ("physics", "render", "  of which the TinyRenderer call", "to 84x84 gray", "reward laser", "network")


class Timers:
    """Seconds per part, summed over every wrapped call."""

    def __init__(self):
        self.s = defaultdict(float)
        self.calls = defaultdict(int)

    def timed(self, part: str, fn):
        """``fn``, adding each call's time to ``part``."""
        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.s[part] += time.perf_counter() - t0
                self.calls[part] += 1

        return timed

    def wrap(self, obj, name: str, part: str) -> None:
        setattr(obj, name, self.timed(part, getattr(obj, name)))


def breakdown(model: str, config: EnvConfig, episodes: int, k: int) -> None:
    """One process, ``k`` envs side by side: the step's time by part."""
    import deepflight.sim.env as env_module
    from deepflight.sim.env import ForestEnv

    timers = Timers()
    policy = make_policy(model)
    envs = [ForestEnv(config) for _ in range(k)]
    for env in envs:
        timers.wrap(env.world, "step", "physics")
        timers.wrap(env.world, "render", "render")
        timers.wrap(env.world.camera, "render_bare", "  of which the TinyRenderer call")
        timers.wrap(env.world, "laser_min_ranges", "reward laser")
    timers.wrap(policy, "_run", "network")
    to_gray = env_module.to_policy_frame
    env_module.to_policy_frame = timers.timed("to 84x84 gray", to_gray)  # env.py calls it by this name
    try:
        ev.run_episodes(envs, policy, [(EVAL_SEED_BASE, False)])  # warm-up: the network's first calls
        timers.s.clear()
        timers.calls.clear()
        t0 = time.perf_counter()
        results = ev.run_episodes(envs, policy, [(EVAL_SEED_BASE + i, False) for i in range(episodes)])
        wall = time.perf_counter() - t0
        rss_mb = _rss_mb()
    finally:
        env_module.to_policy_frame = to_gray
        for env in envs:
            env.close()
    steps = sum(r.steps for r in results)
    resets = len(results)
    print(f"-- one evaluation step, {k} env(s) in one process: {episodes} episodes, {steps} steps "
          f"({steps / wall:.0f} env steps/s, network calls of {timers.calls['network'] and steps / timers.calls['network']:.1f} "
          f"observations on average; this process's memory {rss_mb:.0f} MB)")
    print(f"{'part':<34}{'ms/step':>9}{'share':>8}")
    accounted = 0.0
    for part in PARTS:
        ms = 1e3 * timers.s[part] / steps
        if not part.startswith(" "):
            accounted += ms
        print(f"{part:<34}{ms:>9.3f}{ms / (1e3 * wall / steps):>8.1%}")
    rest = 1e3 * wall / steps - accounted
    print(f"{'the rest':<34}{rest:>9.3f}{rest / (1e3 * wall / steps):>8.1%}")
    print(f"{'step (resets included: ' + str(resets) + ')':<34}{1e3 * wall / steps:>9.3f}{1:>8.1%}")


def _rss_mb() -> float:
    """This process's resident memory now (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def throughput(model: str, config: EnvConfig, episodes: int, workers: int, ks: list, rounds: int) -> dict:
    """{K: (wall s, EpisodeResults)} of ``episodes`` forests on ``workers``, the forests in
    ``rounds`` slices and every K flying each slice in turn: a change in the machine's load
    lands on every K alike."""
    out = {k: (0.0, 0.0, []) for k in ks}
    bounds = np.linspace(0, episodes, rounds + 1).round().astype(int)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        for k in ks:
            t0, c0 = time.perf_counter(), _cpu_s()
            res = ev.evaluate(functools.partial(make_policy, model), int(hi - lo), EVAL_SEED_BASE + int(lo), config,
                              workers=workers, progress=False, keep_paths=3 if lo == 0 else 0, envs_per_worker=k)
            wall, cpu, results = out[k]
            out[k] = (wall + time.perf_counter() - t0, cpu + _cpu_s() - c0, results + res)
    return out


def _cpu_s() -> float:
    """CPU seconds of this process and of its ended children (the workers, once their pool has closed)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="models/dqn.ts")
    ap.add_argument("--episodes", type=int, default=200, help="evaluation forests per row (default: 200)")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2], help="worker processes per row (none: the breakdown alone)")
    ap.add_argument("--envs-per-worker", type=int, nargs="+", default=[1, 8], metavar="K")
    ap.add_argument("--rounds", type=int, default=4,
                    help="slices of the forests, each flown by every K in turn (default: 4)")
    ap.add_argument("--breakdown-episodes", type=int, default=16, help="forests of the breakdown (0: none)")
    add_forest_option(ap)
    args = ap.parse_args()
    import torch

    config = EnvConfig(forest=forest_config(args.forest))
    print(f"model {args.model}, forest {config.forest.name!r}, torch {torch.__version__}, one intra-op thread "
          f"per process, {os.cpu_count()} CPUs")
    if args.breakdown_episodes:
        for k in args.envs_per_worker:
            breakdown(args.model, config, args.breakdown_episodes, k)
    print(f"-- {args.episodes} episodes from seed {EVAL_SEED_BASE}")
    print(f"{'workers':>7}{'envs/worker':>12}{'wall s':>9}{'episodes/s':>12}{'env steps/s':>13}{'CPU s':>8}"
          f"{'steps/CPU s':>13}  results")
    first = None
    for workers in args.workers:
        rows = throughput(args.model, config, args.episodes, workers, args.envs_per_worker, args.rounds)
        for k, (wall, cpu, results) in rows.items():
            steps = sum(r.steps for r in results)
            detail = [asdict(r) for r in results]
            same = "the first row's" if first is None else ("identical" if detail == first else "DIFFERENT")
            first = detail if first is None else first
            print(f"{workers:>7}{k:>12}{wall:>9.1f}{args.episodes / wall:>12.3f}{steps / wall:>13.0f}{cpu:>8.1f}"
                  f"{steps / cpu:>13.0f}  {same}", flush=True)
    if first is None:
        return
    crashes = sum(r["crashed"] for r in first)
    print(f"({sum(r['steps'] for r in first)} env steps, {crashes} crashes, "
          f"{np.mean([r['distance_m'] for r in first]):.1f} m mean distance)")


if __name__ == "__main__":
    main()
