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

With a goal (the goal task, SPEC §1: ``act(goal=)``, or an env with a goal in ``act_in``) a
plan that arrives within the arrival radius before its first hit counts as surviving the whole
horizon (arrival ends the episode), clearance weighs half as much (``GOAL_CLEARANCE_WEIGHT``),
and the progress term is how much nearer the goal a plan comes before its first hit, over the
horizon's length, times ``goal_weight`` (0.7: with the clearance's 0.25 still less than one
step of survival, so the goal never outranks a longer collision-free look-ahead). Nearer is
measured along the way round the trees (:mod:`deepflight.sim.route`, keeping the margin from
every surface) when the planner knows the whole map, so it does not steer into a pocket that
is nearer the goal as the crow flies; with ``seen_frames`` it is the straight line.
"""
from __future__ import annotations

import math

import numpy as np

from deepflight.sim.config import EnvConfig, GoalConfig
from deepflight.sim.route import RouteField
from deepflight.common.angles import wrap_pi


# With a goal, clearance counts for less than without (0.5): passing a tree at 1 m rather than
# 2 m is safe (the margin is 0.9 m) and shortens a mission; with the goal's weight (at most
# 0.74) and the gentle turn's 0.004 it stays below one step of survival.
GOAL_CLEARANCE_WEIGHT = 0.25


class PrivilegedPlanner:
    def __init__(self, config: EnvConfig | None = None, horizon_steps: int = 30, hold_steps: int = 5,
                 margin_m: float = 0.9, seen_frames: int = 0, goal_weight: float = 0.7):
        cfg = config if config is not None else EnvConfig()
        if seen_frames < 0:
            raise ValueError(f"seen_frames={seen_frames} must be >= 0 (0: the whole map)")
        if not 1 <= hold_steps <= horizon_steps:
            raise ValueError(f"hold_steps={hold_steps} must be in 1..horizon_steps ({horizon_steps})")
        if margin_m < cfg.reward.crash_distance_m:
            raise ValueError(f"margin_m={margin_m} is below the crash distance ({cfg.reward.crash_distance_m} m)")
        if not 0 <= goal_weight <= 0.74:  # with GOAL_CLEARANCE_WEIGHT and the gentle turn's 0.004: below one step
            raise ValueError(f"goal_weight={goal_weight} must be in [0, 0.74] (above, progress outweighs a step of survival)")
        self.horizon, self.margin_m, self.seen_frames = horizon_steps, margin_m, seen_frames
        self.goal_weight = goal_weight
        self._route_cache = None  # (forest, (goal, arrival_m), RouteField) of the latest goal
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

    def act(self, x: float, y: float, yaw: float, forest, origin=None, idx=None, goal=None,
            arrival_m: float | None = None) -> int:
        """The action (index) to fly now from pose (x, y, yaw) in ``forest``; with ``origin``
        (x, y), plans that end farther from it are preferred among equally safe ones, with
        ``goal`` (x, y) plans that come nearer it or arrive within ``arrival_m`` (default: the
        goal task's 2 m; ``origin`` is then ignored). ``idx`` limits the cylinders it knows of."""
        if arrival_m is None:
            arrival_m = GoalConfig().arrival_radius_m
        near = forest.near(x, y, self._reach_m)
        known_all = idx is None
        idx = near if idx is None else np.intersect1d(near, idx)
        if idx.size == 0 and origin is None and goal is None:
            return self.straight
        cx, cy, cr = forest.x[idx], forest.y[idx], forest.radius[idx]
        heading = yaw + np.cumsum(self._rates, axis=1) * self.dt_s  # (plans, horizon)
        px = x + np.cumsum(np.cos(heading), axis=1) * self.step_m
        py = y + np.cumsum(np.sin(heading), axis=1) * self.step_m
        clear = np.full(self._rates.shape, np.inf)
        if idx.size:  # (plans, horizon, cylinders) at once: the same numbers as step by step, faster
            dx, dy = cx - px[:, :, None], cy - py[:, :, None]
            d = np.hypot(dx, dy) - cr
            rel = wrap_pi(np.arctan2(dy, dx) - heading[:, :, None])
            clear = np.where(np.abs(rel) <= self.half_fov, d, np.inf).min(axis=2)
        hit = clear < self.margin_m
        survive = np.where(hit.any(axis=1), hit.argmax(axis=1), self.horizon)
        before = np.where(np.arange(self.horizon)[None, :] < survive[:, None], clear, np.inf).min(axis=1)
        gentle = 1e-3 * np.abs(self.first - self.straight)  # ties (nothing in reach) go to the gentlest turn
        if goal is not None:
            # the whole map: progress along the way round; a partial one (seen_frames): straight-line
            dist = self._route(forest, goal, (x, y), arrival_m) if known_all else None
            return int(self.first[int(np.argmax(self._goal_score(x, y, px, py, survive, before, goal, arrival_m, dist)
                                                 - gentle))])
        # Survival steps first: clearance adds at most 0.5 and progress +-0.2, less than a step.
        score = survive + 0.5 * np.minimum(before, self.safe_m) / self.safe_m - gentle
        if origin is not None:
            gain = np.hypot(px[:, -1] - origin[0], py[:, -1] - origin[1]) - math.hypot(x - origin[0], y - origin[1])
            score = score + 0.2 * gain / (self.horizon * self.step_m)
        return int(self.first[int(np.argmax(score))])

    def _route(self, forest, goal, start, arrival_m) -> RouteField:
        """The way-round distances to ``goal`` in ``forest`` (one per goal and forest, kept)."""
        key = (tuple(goal), arrival_m)
        c = self._route_cache
        if c is None or c[0] is not forest or c[1] != key or not c[2].covers(*start, self._reach_m):
            self._route_cache = (forest, key, RouteField(forest, goal, start, self.margin_m, arrival_m))
        return self._route_cache[2]

    def _goal_score(self, x, y, px, py, survive, before, goal, arrival_m, dist=None):
        """Each plan's score with a goal: survival steps (a plan that arrives before its first hit
        survives: arrival ends the episode), then clearance (at most GOAL_CLEARANCE_WEIGHT), then
        the progress toward the goal before the first hit (at most ``goal_weight``), on ``dist``
        (a RouteField; None: the straight-line distance)."""
        d_line = np.hypot(px - goal[0], py - goal[1])  # (plans, horizon)
        d_now = float(dist(x, y)) if dist is not None else math.inf
        if not math.isfinite(d_now):  # no route field, or a UAV off it (a pocket no way leaves): the straight line
            dist, d_now, d_goal = None, math.hypot(x - goal[0], y - goal[1]), d_line
        else:
            d_goal = dist(px, py)
        flown = np.arange(self.horizon)[None, :] < survive[:, None]
        arrives = ((d_line <= arrival_m) & flown).any(axis=1)
        closest = np.minimum(np.where(flown, d_goal, np.inf).min(axis=1), d_now)
        # in [0, horizon length] (the route's distance shrinks by at most a metre a metre): arrivals tie
        gain = np.clip(d_now - np.maximum(closest, arrival_m if dist is None else 0.0), 0.0, self.horizon * self.step_m)
        return (np.where(arrives, self.horizon, survive)
                + GOAL_CLEARANCE_WEIGHT * np.minimum(before, self.safe_m) / self.safe_m
                + self.goal_weight * gain / (self.horizon * self.step_m))

    def act_in(self, env) -> int:
        """The action for a :class:`~deepflight.sim.env.ForestEnv` mid-episode: toward its goal
        when it has one, else away from its start."""
        e = env.unwrapped
        s = e.world.state()
        known = None
        if self.seen_frames:
            known = self.seen(e.forest, e.trajectory[-self.seen_frames:])
        goal = getattr(e, "goal", None)
        arrival_m = e.config.goal.arrival_radius_m if goal is not None else None
        return self.act(s.x, s.y, s.yaw, e.forest, origin=e.trajectory[0][:2], idx=known, goal=goal,
                        arrival_m=arrival_m)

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
