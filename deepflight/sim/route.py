"""Distance to a goal through a forest: the privileged planner's map of the way round.

The planner (:mod:`deepflight.sim.expert`) looks 3 s ahead; steering by the straight-line
distance to a goal it can follow a row of trees into a pocket whose way out lies behind it,
which a dense forest has plenty of. A :class:`RouteField` holds the length of the shortest
way to the goal from every point of a grid (``CELL_M``) over the box around start and goal,
keeping ``clearance_m`` from every cylinder surface: the planner's progress is measured on it,
so what counts as nearer is nearer along a way that exists.

The distances are those of the 16-neighbour grid (steps of 1, √2 and √5 cells: up to 2.7 %
above the Euclidean length in any direction), found by relaxing every cell against its
neighbours until nothing changes (numpy over the whole grid: 0.3 s for a goal 100 m away on the
loaded 2-core machine, once per mission). Cells inside the clearance get the distance of the
free cells beside them plus the way in at four times its length (so a value never leaks
through a thin row of trees from its far side), so a plan that grazes the clearance still has
one; points outside the box get their straight-line distance (the planner builds a new field
around a UAV about to leave the box).
"""
from __future__ import annotations

import math

import numpy as np

CELL_M = 0.5  # grid spacing
BOX_MARGIN_M = 15.0  # the box reaches this far beyond the start and the goal
CLEARANCE_STEP_COST = 4.0  # a step inside the clearance counts this many times its length
# 16 neighbours: the 8 around and the knight's moves. A way along any direction is then at most
# 2.7 % above its Euclidean length (8 neighbours: 8 %, and a planner following that field
# zigzags between the axes and the diagonals). A knight's move spans 1.1 m, less than the
# narrowest blocked patch (a cylinder's 0.5 m plus the clearance, twice), so none jumps a tree.
_STEPS = [(di, dj, math.hypot(di, dj)) for di in range(-2, 3) for dj in range(-2, 3)
          if (di or dj) and abs(di) + abs(dj) <= 3 and not (abs(di) == 2 and dj == 0) and not (abs(dj) == 2 and di == 0)]


class RouteField:
    """The way-round distance (m) to ``goal`` from any point, in ``forest`` around ``start``."""

    def __init__(self, forest, goal, start, clearance_m: float, arrival_m: float):
        gx, gy = float(goal[0]), float(goal[1])
        self.goal = (gx, gy)
        lo = np.minimum([gx, gy], start[:2]) - BOX_MARGIN_M
        hi = np.maximum([gx, gy], start[:2]) + BOX_MARGIN_M
        self.origin = lo
        n = np.ceil((hi - lo) / CELL_M).astype(int) + 1
        xs, ys = lo[0] + CELL_M * np.arange(n[0]), lo[1] + CELL_M * np.arange(n[1])
        cx, cy = np.meshgrid(xs, ys, indexing="ij")
        blocked = np.zeros(cx.shape, bool)
        reach = forest.radius + clearance_m
        inside = ((forest.x > lo[0] - reach) & (forest.x < hi[0] + reach)
                  & (forest.y > lo[1] - reach) & (forest.y < hi[1] + reach))
        for x, y, r in zip(forest.x[inside], forest.y[inside], reach[inside]):
            i0, i1 = np.clip(np.floor((np.array([x - r, x + r]) - lo[0]) / CELL_M).astype(int) + [0, 2], 0, n[0])
            j0, j1 = np.clip(np.floor((np.array([y - r, y + r]) - lo[1]) / CELL_M).astype(int) + [0, 2], 0, n[1])
            win = (cx[i0:i1, j0:j1] - x) ** 2 + (cy[i0:i1, j0:j1] - y) ** 2 <= r * r
            blocked[i0:i1, j0:j1] |= win
        to_goal = np.where(blocked, np.inf, np.hypot(cx - gx, cy - gy))
        # the free cells of the arrival circle; with none (the circle inside the clearance), the nearest free ones
        d = np.where(to_goal <= max(arrival_m, to_goal.min() + CELL_M), 0.0, np.inf)
        _relax(d, ~blocked)
        # into the clearance from the free cells beside it, each step inside dearer: it never leaks through
        _relax(d, blocked, sweeps=4, cost=CLEARANCE_STEP_COST)
        self.distance_m = d

    def covers(self, x: float, y: float, reach_m: float) -> bool:
        """Whether every point within ``reach_m`` of (x, y) lies inside the grid."""
        hi = self.origin + CELL_M * (np.array(self.distance_m.shape) - 1)
        return bool(self.origin[0] + reach_m <= x <= hi[0] - reach_m and self.origin[1] + reach_m <= y <= hi[1] - reach_m)

    def __call__(self, x, y):
        """The way-round distance (m) from points (x, y) (arrays), bilinear between cells."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        fx, fy = (x - self.origin[0]) / CELL_M, (y - self.origin[1]) / CELL_M
        n = self.distance_m.shape
        i, j = np.floor(fx).astype(int), np.floor(fy).astype(int)
        ok = (i >= 0) & (j >= 0) & (i < n[0] - 1) & (j < n[1] - 1)
        i, j = np.where(ok, i, 0), np.where(ok, j, 0)
        ax, ay = fx - i, fy - j
        d = self.distance_m
        with np.errstate(invalid="ignore"):
            v = ((1 - ax) * (1 - ay) * d[i, j] + ax * (1 - ay) * d[i + 1, j]
                 + (1 - ax) * ay * d[i, j + 1] + ax * ay * d[i + 1, j + 1])
        v = np.where(np.isnan(v), np.inf, v)
        return np.where(ok, v, np.hypot(x - self.goal[0], y - self.goal[1]))


def _relax(d: np.ndarray, update: np.ndarray, sweeps: int | None = None, cost: float = 1.0) -> None:
    """Lower each cell of ``d`` where ``update`` is set to its neighbours' values plus the step
    (times ``cost``), in place, until nothing changes (or ``sweeps`` times)."""
    k = 0
    while sweeps is None or k < sweeps:
        k += 1
        before = d.copy()
        for di, dj, step in _STEPS:
            src = d[max(0, -di):d.shape[0] - max(0, di), max(0, -dj):d.shape[1] - max(0, dj)]
            dst = (slice(max(0, di), d.shape[0] - max(0, -di)), slice(max(0, dj), d.shape[1] - max(0, -dj)))
            cand = src + step * CELL_M * cost
            np.minimum(d[dst], np.where(update[dst], cand, np.inf), out=d[dst])
        if np.array_equal(before, d):
            break
