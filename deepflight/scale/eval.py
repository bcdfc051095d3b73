"""``deepflight eval --ray``: every episode a Ray task.

The same episodes as :func:`deepflight.policy.evaluate.evaluate`: episode ``i`` flies forest
``seed + i`` through :func:`~deepflight.policy.evaluate.run_episode`, and an episode depends on
its seed alone (the env is deterministic, a policy is reset with the seed), so which worker
flies it, in what order, and whether it is flown again changes nothing.

A worker process keeps its environment and policy between the tasks of one evaluation (a
ForestEnv and a loaded model cost more than a short episode), keyed by the evaluation; the
specification (policy factory and EnvConfig, a model file's bytes inside it) is in the object
store once and fetched only by a worker that has not built it yet. A task whose worker dies
mid-episode (killed, out of memory, its node lost) is run again by Ray on another worker, up
to :data:`EPISODE_RETRIES` times; a Python error in an episode is not retried, it is the
evaluation's error.
"""
from __future__ import annotations

import uuid

import ray

from deepflight.scale.cluster import ShippedFile, cluster_cpus

EPISODE_RETRIES = 3

_built: dict = {}  # in a worker process: {evaluation key: (env, policy)}, the latest evaluation only


class ShippedPolicy:
    """A ``make_policy`` factory that carries a model file's bytes to the worker (baselines: the name)."""

    def __init__(self, name: str, goal_weight: float | None = None):
        from deepflight.policy.baselines import is_model_path

        self.name, self.goal_weight = name, goal_weight
        self.file = ShippedFile(name) if is_model_path(name) else None

    def __call__(self):
        from deepflight.policy.baselines import make_policy

        return make_policy(self.file.path() if self.file else self.name, self.goal_weight)


@ray.remote(max_retries=EPISODE_RETRIES, num_cpus=1)
def _episode(spec: list, key: str, seed: int, keep_path: bool):
    """One episode; ``spec`` is ``[ObjectRef of (policy factory, EnvConfig)]`` (a list, so Ray
    leaves it unfetched until a worker needs to build)."""
    from deepflight.policy.evaluate import run_episode

    if key not in _built:
        from deepflight.sim.env import ForestEnv

        for env, _ in _built.values():
            env.close()
        _built.clear()
        factory, config = ray.get(spec[0])
        _built[key] = (ForestEnv(config), factory())
    env, policy = _built[key]
    return run_episode(env, policy, seed, keep_path)


def evaluate(policy_factory, episodes: int, seed: int, config=None, workers: int | None = None,
             progress: bool = True, keep_paths: int = 0, label: str = "") -> list:
    """:func:`deepflight.policy.evaluate.evaluate` on Ray: the same EpisodeResults, in seed order.

    At most ``workers`` episodes are in flight (default: the cluster's CPUs); the progress bar
    advances as episodes finish, in whatever order they do.
    """
    from deepflight.policy.evaluate import advance_progress, progress_bar
    from deepflight.sim.config import EnvConfig

    if episodes < 1:
        raise ValueError(f"episodes={episodes} must be >= 1")
    workers = workers or cluster_cpus()
    spec = [ray.put((policy_factory, config or EnvConfig()))]
    key = uuid.uuid4().hex
    jobs = iter(range(episodes))
    pending, done = {}, {}
    bar = progress_bar(episodes, label, progress)
    try:
        while len(done) < episodes:
            for i in jobs:
                pending[_episode.remote(spec, key, seed + i, i < keep_paths)] = i
                if len(pending) >= workers:
                    break
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                done[pending.pop(ref)] = ray.get(ref)
                advance_progress(bar, list(done.values()))
    finally:
        if bar is not None:
            bar.close()
        for ref in pending:
            ray.cancel(ref, force=True)
    return [done[i] for i in range(episodes)]
