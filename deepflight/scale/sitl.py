"""``deepflight sitl-eval --ray [--parallel N]``: every full-stack episode a Ray task.

A task is :func:`deepflight.harness.sitl_eval.fly_seed` on one worker: it starts that
episode's vehicle process and runner process on free loopback ports of the worker's node,
watches them as the local command does, and returns the episode's outcome (its logs stay on
that node, under the same ``--workdir`` path). At most ``parallel`` tasks are in flight; they
finish in any order, and the command sorts them back by episode.

What a task reserves from Ray's scheduler is what a pair needs, measured on the 2-core
machine (``benchmarks/sitl_pairs.py``, README "Scaling out on Ray"): a real-time pair at ``F``×
reserves ``PAIR_CPUS_AT_1X * F`` of a CPU (at most 1), a lockstep pair, which runs as fast as
the CPU allows, one CPU. So Ray places as many pairs on a node as it holds without lag, and
``--parallel`` beyond that waits for room instead of slowing every vehicle down.

A worker killed mid-episode takes its vehicle and runner with it (they are started with
PR_SET_PDEATHSIG) and Ray runs the episode again, from the start, on another worker.
"""
from __future__ import annotations

import os

import ray

from deepflight.scale.cluster import ShippedFile

EPISODE_RETRIES = 3
# Measured with benchmarks/sitl_pairs.py on the 2-core machine (README "Scaling out on Ray"): 5
# real-time pairs held 1x without a lag record (6 once did, once not), 2 held 3x (3 did not). So a
# pair reserves 0.4 of a CPU at 1x, five per two cores, and a whole one from 2.5x on: two at 3x.
PAIR_CPUS_AT_1X = 0.4


def pair_cpus(speed: float, lockstep: bool) -> float:
    """The CPUs one full-stack episode reserves on Ray."""
    return 1.0 if lockstep else min(1.0, PAIR_CPUS_AT_1X * speed)


@ray.remote(max_retries=EPISODE_RETRIES)
def _fly(index: int, seed: int, model: ShippedFile, workdir: str, flight: dict):
    from deepflight.harness.sitl_eval import fly_seed

    return fly_seed(index, seed, model.path(), workdir=workdir, **flight)


def fly_on_ray(episodes: int, seed: int, workdir: str, model: str, parallel: int = 1, **flight):
    """Yield the :class:`~deepflight.harness.sitl_eval.EpisodeOutcome` of episodes ``0 ..
    episodes - 1`` (forests ``seed + i``) as they finish, ``parallel`` at once; ``flight`` are
    :func:`~deepflight.harness.sitl_eval.fly_seed`'s options. Closing the generator early
    cancels the episodes still in flight."""
    from deepflight.onboard.inference import resolve

    path, _ = resolve(model, flight.get("backend", "auto"))  # the file the runner flies, shipped to the worker
    shipped = ray.put(ShippedFile(path))
    task = _fly.options(num_cpus=pair_cpus(flight.get("speed", 1.0), flight.get("lockstep", False)))
    jobs = iter(range(episodes))
    pending = {}
    try:
        while True:
            for i in jobs:
                pending[task.remote(i, seed + i, shipped, os.path.join(workdir, "ep%04d" % i), flight)] = i
                if len(pending) >= parallel:
                    break
            if not pending:
                return
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                del pending[ref]
                yield ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
