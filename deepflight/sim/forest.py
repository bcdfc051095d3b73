"""Cylinder forests: random layouts reproducible from a seed, or scripted ones.

A forest is three arrays (x, y, radius) in the ENU world frame, metres. Random forests
cover a square of half-width ``ForestConfig.half_extent_m`` around the start, laid out as
the config says (SPEC §1): ``grid``, the authors' released generator — one cylinder per
cell of a jittered grid on the world axes, tiled around the start with a random phase —
or ``poisson``, uniform density. Either way every cylinder whose surface lies within
``clear_radius_m`` of the start is then cleared. The full forest lives only in numpy; the world puts
into pybullet just the part its sensors can reach (see :mod:`deepflight.sim.camera`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deepflight.sim.config import ForestConfig


@dataclass(frozen=True)
class Forest:
    """Vertical cylinders standing on the ground plane."""

    x: np.ndarray
    y: np.ndarray
    radius: np.ndarray
    height_m: float

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def near(self, px: float, py: float, reach_m: float) -> np.ndarray:
        """Indices of cylinders whose surface is within ``reach_m`` of (px, py)."""
        d2 = (self.x - px) ** 2 + (self.y - py) ** 2
        lim = reach_m + self.radius
        return np.flatnonzero(d2 <= lim * lim)

    def surface_distance(self, px: float, py: float, idx: np.ndarray | None = None) -> np.ndarray:
        """Distance (m) from (px, py) to each cylinder's surface, negative inside."""
        if idx is None:
            return np.hypot(self.x - px, self.y - py) - self.radius
        return np.hypot(self.x[idx] - px, self.y[idx] - py) - self.radius[idx]

    def as_list(self) -> list:
        return [(float(a), float(b), float(r)) for a, b, r in zip(self.x, self.y, self.radius)]


def random_forest(cfg: ForestConfig, rng: np.random.Generator, start_xy=(0.0, 0.0)) -> Forest:
    """A random forest of ``cfg``'s layout around ``start_xy`` drawn from ``rng``."""
    x, y = (_grid if cfg.layout == "grid" else _poisson)(cfg, rng)
    x, y = x + start_xy[0], y + start_xy[1]
    keep = np.hypot(x - start_xy[0], y - start_xy[1]) >= cfg.clear_radius_m + cfg.cylinder_radius_m
    x, y = x[keep], y[keep]
    return Forest(x=x, y=y, radius=np.full(x.shape, cfg.cylinder_radius_m), height_m=cfg.cylinder_height_m)


def start_yaw_and_forest(cfg: ForestConfig, rng: np.random.Generator, start_xy=(0.0, 0.0)):
    """(start yaw, forest) drawn in the env's order: ``ForestEnv.reset(seed=s)`` and a SITL
    vehicle started with seed ``s`` both call this on ``np.random.default_rng(s)`` (which is
    what gymnasium seeds ``np_random`` with), so the same seed gives the same forest in both."""
    yaw = float(rng.uniform(0.0, 2 * math.pi))
    return yaw, random_forest(cfg, rng, start_xy)


def _poisson(cfg: ForestConfig, rng: np.random.Generator):
    side = 2.0 * cfg.half_extent_m
    n = int(rng.poisson(cfg.density_per_m2 * side * side))
    return rng.uniform(-cfg.half_extent_m, cfg.half_extent_m, n), rng.uniform(-cfg.half_extent_m, cfg.half_extent_m, n)


def _grid(cfg: ForestConfig, rng: np.random.Generator):
    """Cell centres at ``phase + k * spacing`` on each world axis (phase uniform over one cell),
    covering the square, each cylinder displaced uniformly within the jitter bounds."""
    axes = []
    for spacing in (cfg.row_spacing_x_m, cfg.row_spacing_y_m):
        phase = rng.uniform(0.0, spacing)
        k = np.arange(math.floor((-cfg.half_extent_m - phase) / spacing),
                      math.ceil((cfg.half_extent_m - phase) / spacing) + 1)
        axes.append(phase + k * spacing)
    cx, cy = (a.ravel() for a in np.meshgrid(axes[0], axes[1], indexing="ij"))
    x = cx + rng.uniform(-cfg.jitter_x_m, cfg.jitter_x_m, cx.shape)
    y = cy + rng.uniform(-cfg.jitter_y_m, cfg.jitter_y_m, cy.shape)
    return x, y


def scripted_forest(obstacles, height_m: float) -> Forest:
    """A forest from ``[(x, y, radius), ...]`` (metres, ENU); raises ValueError naming the bad entry."""
    if isinstance(obstacles, np.ndarray):
        obstacles = obstacles.tolist()
    try:
        items = list(obstacles)
    except TypeError:
        raise ValueError(f"obstacles must be a sequence of (x, y, radius), got {type(obstacles).__name__}") from None
    xs, ys, rs = [], [], []
    for i, ob in enumerate(items):
        try:
            x, y, r = (float(v) for v in ob)
        except (TypeError, ValueError):
            raise ValueError(f"obstacles[{i}]={ob!r} must be a triple (x, y, radius) of numbers") from None
        if not all(math.isfinite(v) for v in (x, y, r)):
            raise ValueError(f"obstacles[{i}]={ob!r} has a non-finite value")
        if r <= 0:
            raise ValueError(f"obstacles[{i}]={ob!r}: radius must be > 0")
        xs.append(x), ys.append(y), rs.append(r)
    return Forest(x=np.array(xs, dtype=float), y=np.array(ys, dtype=float),
                  radius=np.array(rs, dtype=float), height_m=height_m)
