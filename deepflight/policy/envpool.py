"""The trainer's environments: in this process, or spread over worker processes.

Both pools have the same small surface — ``reset(lane, seed)``, ``refly(lane, seed,
actions)``, ``step(actions)`` (one action per lane, all lanes at once),
``expert_actions(lanes)`` (the privileged planner's choice, for demonstrations) and
``close()`` — and
give identical results, since every lane is its own deterministic environment: worker
processes only change how many cores step the simulators. On a many-core machine (a GPU
box has 16) the environments stop being the bottleneck.
"""
from __future__ import annotations

import multiprocessing as mp
import signal


def _small(info: dict) -> dict:
    return {"crashed": bool(info["crashed"]), "obstacles_encountered": int(info["obstacles_encountered"]),
            "displacement_m": float(info["displacement_m"])}


class _Lanes:
    """Environments for some lanes (``{lane: EnvConfig}``), stepped in this process."""

    def __init__(self, configs: dict):
        from deepflight.sim.env import ForestEnv

        self.envs = {lane: ForestEnv(config) for lane, config in configs.items()}
        self._config = next(iter(configs.values()))  # the planner needs only the flight and reward settings
        self._planners = {}

    def reset(self, lane: int, seed: int):
        return self.envs[lane].reset(seed=seed)[0]

    def refly(self, lane: int, seed: int, actions: list):
        obs = self.reset(lane, seed)
        for a in actions:
            obs = self.envs[lane].step(a)[0]
        return obs

    def step(self, lane_actions: list) -> list:
        out = []
        for lane, a in lane_actions:
            obs, r, term, trunc, info = self.envs[lane].step(a)
            out.append((obs, float(r), bool(term), bool(trunc), _small(info)))
        return out

    def expert_actions(self, lanes: list, seen_frames: int = 0) -> list:
        """The privileged planner's action (:mod:`deepflight.sim.expert`) for each lane, now."""
        if seen_frames not in self._planners:
            from deepflight.sim.expert import PrivilegedPlanner

            self._planners[seen_frames] = PrivilegedPlanner(self._config, seen_frames=seen_frames)
        planner = self._planners[seen_frames]
        return [planner.act_in(self.envs[lane]) for lane in lanes]

    def close(self) -> None:
        for e in self.envs.values():
            e.close()


class LocalPool:
    def __init__(self, configs: list):
        self.n = len(configs)
        self._lanes = _Lanes(dict(enumerate(configs)))

    def reset(self, lane, seed):
        return self._lanes.reset(lane, seed)

    def refly(self, lane, seed, actions):
        return self._lanes.refly(lane, seed, actions)

    def step(self, actions: list) -> list:
        return self._lanes.step(list(enumerate(actions)))

    def expert_actions(self, lanes: list, seen_frames: int = 0) -> list:
        return self._lanes.expert_actions(lanes, seen_frames)

    def close(self) -> None:
        self._lanes.close()


def _worker(conn, configs: dict) -> None:
    import torch

    # Ctrl-C reaches the whole process group; the trainer finishes its round and closes the
    # pool, so a worker must not die first. It still ends when the trainer's end of the pipe does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    envs = _Lanes(configs)
    try:
        while True:
            cmd, *args = conn.recv()
            if cmd == "close":
                break
            conn.send(getattr(envs, cmd)(*args))
    except EOFError:
        pass
    finally:
        envs.close()
        conn.close()


class ProcessPool:
    """Lane ``l`` lives in worker ``l % workers``."""

    def __init__(self, configs: list, workers: int):
        n_lanes = len(configs)
        if not 1 <= workers <= n_lanes:
            raise ValueError(f"env workers={workers} must be in 1..envs ({n_lanes})")
        ctx = mp.get_context("spawn")
        self.n, self.workers = n_lanes, workers
        self._conns, self._procs = [], []
        for w in range(workers):
            parent, child = ctx.Pipe()
            mine = {lane: configs[lane] for lane in range(w, n_lanes, workers)}
            p = ctx.Process(target=_worker, args=(child, mine), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)

    def _call(self, lane: int, *msg):
        conn = self._conns[lane % self.workers]
        conn.send(msg)
        return conn.recv()

    def reset(self, lane, seed):
        return self._call(lane, "reset", lane, seed)

    def refly(self, lane, seed, actions):
        return self._call(lane, "refly", lane, seed, actions)

    def step(self, actions: list) -> list:
        for w, conn in enumerate(self._conns):
            conn.send(("step", [(lane, actions[lane]) for lane in range(w, self.n, self.workers)]))
        per_worker = [conn.recv() for conn in self._conns]
        out = [None] * self.n
        for w, results in enumerate(per_worker):
            for lane, res in zip(range(w, self.n, self.workers), results):
                out[lane] = res
        return out

    def expert_actions(self, lanes: list, seen_frames: int = 0) -> list:
        asked = [w for w in range(self.workers) if any(lane % self.workers == w for lane in lanes)]
        for w in asked:
            self._conns[w].send(("expert_actions", [lane for lane in lanes if lane % self.workers == w],
                                 seen_frames))
        answers = {w: iter(self._conns[w].recv()) for w in asked}
        return [next(answers[lane % self.workers]) for lane in lanes]

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(("close",))
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()


def make_pool(configs: list, workers: int = 0):
    """One lane per EnvConfig in ``configs`` (each may fly another forest); ``workers`` 0:
    every lane in this process; otherwise that many worker processes."""
    return LocalPool(configs) if workers == 0 else ProcessPool(configs, workers)
