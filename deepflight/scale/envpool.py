"""``deepflight train --ray``: the trainer's environment lanes stepped in Ray actors.

:class:`RayPool` has the surface of :mod:`deepflight.policy.envpool`'s pools (``reset``,
``refly``, ``step``, ``expert_actions``, ``close``) and gives the same results: each actor holds
the same ``_Lanes`` a worker process does (lane ``l`` in actor ``l % actors``), and every lane is
its own deterministic environment. The learner stays where the command runs (a GPU box), the
lanes go wherever the cluster has cores.

A lane can be rebuilt from its episode's seed and the actions flown since (the trainer's exact
``--resume`` uses the same fact), so the pool keeps both for every lane; when an actor dies (its
process killed, its node lost) a new one is started, its lanes are re-flown to where they were,
and the call that failed is made again — up to :data:`ACTOR_RESTARTS` times a run.
"""
from __future__ import annotations

import ray
from ray.exceptions import RayActorError

from deepflight.policy.envpool import _Lanes

ACTOR_RESTARTS = 5


class _LanesActor(_Lanes):
    def __init__(self, configs: dict):
        import torch

        torch.set_num_threads(1)  # as the worker processes do: the planner's and the env's numpy only
        super().__init__(configs)


_Actor = ray.remote(num_cpus=1)(_LanesActor)


class RayPool:
    """Lane ``l`` lives in actor ``l % actors`` (default: one actor per lane)."""

    def __init__(self, configs: list, actors: int | None = None):
        n_lanes = len(configs)
        actors = actors or n_lanes
        if not 1 <= actors <= n_lanes:
            raise ValueError(f"env workers={actors} must be in 1..envs ({n_lanes})")
        self.n, self.workers = n_lanes, actors
        self._configs = configs
        self._flown = {}  # lane -> (episode seed, actions since its reset)
        self.restarts = 0
        self._actors = [self._start(w) for w in range(actors)]

    def _lanes_of(self, w: int) -> list:
        return list(range(w, self.n, self.workers))

    def _start(self, w: int):
        return _Actor.remote({lane: self._configs[lane] for lane in self._lanes_of(w)})

    def _restart(self, w: int) -> None:
        if self.restarts >= ACTOR_RESTARTS:
            raise RuntimeError(f"env actor {w} died; {ACTOR_RESTARTS} actors were restarted already, giving up")
        self.restarts += 1
        ray.kill(self._actors[w], no_restart=True)
        self._actors[w] = self._start(w)
        ray.get([self._actors[w].refly.remote(lane, seed, actions) for lane, (seed, actions) in self._flown.items()
                 if lane % self.workers == w])

    def _get(self, calls: dict) -> dict:
        """``{w: (method, args)}`` -> ``{w: answer}``; an actor that died is restarted and asked again."""
        refs = {w: getattr(self._actors[w], method).remote(*args) for w, (method, args) in calls.items()}
        out = {}
        for w, ref in refs.items():
            while True:
                try:
                    out[w] = ray.get(ref)
                    break
                except RayActorError:
                    self._restart(w)
                    method, args = calls[w]
                    ref = getattr(self._actors[w], method).remote(*args)
        return out

    def reset(self, lane: int, seed: int):
        obs = self._get({lane % self.workers: ("reset", (lane, seed))})[lane % self.workers]
        self._flown[lane] = (seed, [])
        return obs

    def refly(self, lane: int, seed: int, actions: list):
        obs = self._get({lane % self.workers: ("refly", (lane, seed, list(actions)))})[lane % self.workers]
        self._flown[lane] = (seed, list(actions))
        return obs

    def step(self, actions: list) -> list:
        answers = self._get({w: ("step", ([(lane, actions[lane]) for lane in self._lanes_of(w)],))
                             for w in range(self.workers)})
        out = [None] * self.n
        for w, results in answers.items():
            for lane, res in zip(self._lanes_of(w), results):
                out[lane] = res
                if lane in self._flown:
                    self._flown[lane][1].append(actions[lane])
        return out

    def expert_actions(self, lanes: list, seen_frames: int = 0) -> list:
        asked = {w: ("expert_actions", ([lane for lane in lanes if lane % self.workers == w], seen_frames))
                 for w in range(self.workers) if any(lane % self.workers == w for lane in lanes)}
        answers = {w: iter(a) for w, a in self._get(asked).items()}
        return [next(answers[lane % self.workers]) for lane in lanes]

    def close(self) -> None:
        for actor in self._actors:
            ray.kill(actor, no_restart=True)
