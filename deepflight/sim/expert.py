"""A privileged planner: knows every cylinder of the forest and picks the yaw-rate action
whose short look-ahead stays clear longest.

It is not a policy a real UAV could run (it reads the map, not the camera): it gives an
upper bound on what the geometry of a forest allows, and demonstrations for training
(:mod:`deepflight.policy.train`, ``expert_fraction``). With ``seen_frames=k`` it knows only
the cylinders the camera's field of view covered in the last ``k`` frames — what the
policy's 4-frame observation could show, with perfect depth — which bounds what a camera
policy can do.

Each step it rolls out every two-segment plan — action ``a`` for ``hold_steps`` policy
steps, then action ``b`` until ``horizon_steps`` — on a unicycle at the env's forward speed
(the yaw-rate loop settles in well under a policy step, so the unicycle is close to the
PID vehicle), and scores a plan by how long it stays farther than ``margin_m`` from every
cylinder surface inside the laser's field of view, then by its smallest clearance up to
the reward's safe distance, then (given the episode's start) by how far the plan ends from
the start — without it a planner learns to circle in a clearing, where nothing is ever
hit — and then by the gentlest first turn. It returns the first action of the best plan.
"""
from __future__ import annotations

import math

import numpy as np

from deepflight.sim.config import EnvConfig
from deepflight.common.angles import wrap_pi


class PrivilegedPlanner:
    def __init__(self, config: EnvConfig | None = None, horizon_steps: int = 30, hold_steps: int = 5,
                 margin_m: float = 0.9, seen_frames: int = 0):
        cfg = config if config is not None else EnvConfig()
        if seen_frames < 0:
            raise ValueError(f"seen_frames={seen_frames} must be >= 0 (0: the whole map)")
        if not 1 <= hold_steps <= horizon_steps:
            raise ValueError(f"hold_steps={hold_steps} must be in 1..horizon_steps ({horizon_steps})")
        if margin_m < cfg.reward.crash_distance_m:
            raise ValueError(f"margin_m={margin_m} is below the crash distance ({cfg.reward.crash_distance_m} m)")
        self.horizon, self.margin_m, self.seen_frames = horizon_steps, margin_m, seen_frames
        self.half_hfov = math.radians(cfg.camera.hfov_deg) / 2
        self.camera_range_m = cfg.camera.range_m
        self.dt_s = 1.0 / cfg.policy_hz
        self.step_m = cfg.forward_speed_m_s * self.dt_s
        self.safe_m = cfg.reward.safe_distance_m
        self.half_fov = math.radians(cfg.laser.fov_deg) / 2
        n = cfg.n_actions
        self.straight = n // 2
        self.first = np.repeat(np.arange(n), n)  # plan p: action first[p], then second[p]
        rates = np.array([cfg.yaw_rate_of(a) for a in range(n)])
        second = np.tile(np.arange(n), n)
        t = np.arange(horizon_steps)[None, :]
        self._rates = np.where(t < hold_steps, rates[self.first][:, None], rates[second][:, None])
        self._reach_m = horizon_steps * self.step_m + margin_m + 1.0

    def act(self, x: float, y: float, yaw: float, forest, origin=None, idx=None) -> int:
        """The action (index) to fly now from pose (x, y, yaw) in ``forest``; with ``origin``
        (x, y), plans that end farther from it are preferred among equally safe ones. ``idx``
        limits the cylinders it knows of."""
        near = forest.near(x, y, self._reach_m)
        idx = near if idx is None else np.intersect1d(near, idx)
        if idx.size == 0 and origin is None:
            return self.straight
        cx, cy, cr = forest.x[idx][None], forest.y[idx][None], forest.radius[idx][None]
        heading = yaw + np.cumsum(self._rates, axis=1) * self.dt_s  # (plans, horizon)
        px = x + np.cumsum(np.cos(heading), axis=1) * self.step_m
        py = y + np.cumsum(np.sin(heading), axis=1) * self.step_m
        clear = np.full(self._rates.shape, np.inf)
        for t in range(self.horizon if idx.size else 0):
            dx, dy = cx - px[:, t:t + 1], cy - py[:, t:t + 1]
            d = np.hypot(dx, dy) - cr
            rel = wrap_pi(np.arctan2(dy, dx) - heading[:, t:t + 1])
            clear[:, t] = np.where(np.abs(rel) <= self.half_fov, d, np.inf).min(axis=1)
        hit = clear < self.margin_m
        survive = np.where(hit.any(axis=1), hit.argmax(axis=1), self.horizon)
        before = np.where(np.arange(self.horizon)[None, :] < survive[:, None], clear, np.inf).min(axis=1)
        # Ties (nothing in reach of several plans) go to the gentlest turn.
        # Survival steps first: clearance adds at most 0.5 and progress +-0.25, less than a step.
        score = (survive + 0.5 * np.minimum(before, self.safe_m) / self.safe_m
                 - 1e-3 * np.abs(self.first - self.straight))
        if origin is not None:
            gain = np.hypot(px[:, -1] - origin[0], py[:, -1] - origin[1]) - math.hypot(x - origin[0], y - origin[1])
            score = score + 0.2 * gain / (self.horizon * self.step_m)
        return int(self.first[int(np.argmax(score))])

    def act_in(self, env) -> int:
        """The action for a :class:`~deepflight.sim.env.ForestEnv` mid-episode: away from its start."""
        e = env.unwrapped
        s = e.world.state()
        known = None
        if self.seen_frames:
            known = self.seen(e.forest, e.trajectory[-self.seen_frames:])
        return self.act(s.x, s.y, s.yaw, e.forest, origin=e.trajectory[0][:2], idx=known)

    def seen(self, forest, poses) -> np.ndarray:
        """Indices of the cylinders some part of which lay inside the camera's horizontal field
        of view and range from any of ``poses`` [(x, y, yaw)] (occlusion ignored: generous)."""
        out = []
        for x, y, yaw in poses:
            idx = forest.near(x, y, self.camera_range_m)
            dx, dy = forest.x[idx] - x, forest.y[idx] - y
            dist = np.maximum(np.hypot(dx, dy), 1e-6)
            half_width = np.arcsin(np.minimum(1.0, forest.radius[idx] / dist))
            rel = wrap_pi(np.arctan2(dy, dx) - yaw)
            out.append(idx[np.abs(rel) <= self.half_hfov + half_width])
        return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)
