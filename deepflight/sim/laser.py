"""The horizontal 2D laser, computed exactly from the cylinder geometry.

Cylinders are vertical and the scan plane is horizontal at flight altitude (below the
cylinder tops), so each beam's range is a ray-circle intersection. That is exactly what
pybullet's ray casting returns on the same scene (``tests/sim/test_laser.py`` checks it to
1 cm) at a fraction of the cost.

Entry points:
* :func:`scan` — all beams, every beam against every cylinder: the reference.
* :func:`fast_scan` — the same ranges, each cylinder tried only on the beams its silhouette
  spans (about 20x faster near a forest's hundred cylinders): what the ``laser`` sensor reads.
* :func:`per_cylinder_min_range` — for each cylinder, the smallest range any beam returns
  on it. The minimum over beams of the first hit equals the minimum over cylinders of
  their nearest beam, because occlusion only removes farther hits; so ``d_obs`` (SPEC §1)
  needs one nearest-beam computation per cylinder instead of beams x cylinders.

Angles are FLU body angles (0 ahead, > 0 to the left), beams evenly spaced across the
field of view, first beam on the right.
"""
from __future__ import annotations

import math

import numpy as np

from deepflight.common.angles import wrap_pi
from deepflight.sim.config import LaserConfig


def beam_angles(cfg: LaserConfig) -> np.ndarray:
    half = math.radians(cfg.fov_deg) / 2
    return np.linspace(-half, half, cfg.beams)


def scan(cfg: LaserConfig, x: float, y: float, yaw: float, cx, cy, cr) -> np.ndarray:
    """Ranges (m) of every beam from (x, y) heading ``yaw``; ``cfg.range_m`` where nothing is hit."""
    ang = beam_angles(cfg) + yaw
    ux, uy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    dx, dy = (np.asarray(cx) - x)[None, :], (np.asarray(cy) - y)[None, :]
    r = np.asarray(cr)[None, :]
    b = dx * ux + dy * uy
    c = dx * dx + dy * dy - r * r
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = b - np.sqrt(disc)
    hit = (disc >= 0) & (t >= 0)
    t = np.where(hit, t, np.inf)
    t = np.where(c <= 0, 0.0, t)  # laser origin inside a cylinder
    ranges = t.min(axis=1) if t.shape[1] else np.full(ang.shape, np.inf)
    return np.minimum(ranges, cfg.range_m)


def fast_scan(cfg: LaserConfig, x: float, y: float, yaw: float, cx, cy, cr) -> np.ndarray:
    """:func:`scan`'s ranges, computed only where a cylinder can be hit: the beams within
    its angular half-width ``asin(r / d)`` of its bearing."""
    half = math.radians(cfg.fov_deg) / 2
    if half > math.pi * 0.999:  # a full circle: the intervals may wrap; the reference is exact
        return scan(cfg, x, y, yaw, cx, cy, cr)
    cx, cy, cr = np.asarray(cx, float), np.asarray(cy, float), np.asarray(cr, float)
    out = np.full(cfg.beams, float(cfg.range_m))
    dx, dy = cx - x, cy - y
    dist = np.hypot(dx, dy)
    if np.any(dist <= cr):  # inside a cylinder: every beam starts on its surface
        return np.zeros(cfg.beams)
    near = dist - cr < cfg.range_m
    dx, dy, dist, cr = dx[near], dy[near], dist[near], cr[near]
    if dist.size == 0:
        return out
    step = 2 * half / (cfg.beams - 1)
    bearing = wrap_pi(np.arctan2(dy, dx) - yaw)
    width = np.arcsin(np.clip(cr / dist, 0.0, 1.0))
    lo = np.clip(np.ceil((bearing - width + half) / step), 0, cfg.beams)
    hi = np.clip(np.floor((bearing + width + half) / step), -1, cfg.beams - 1)
    n = np.maximum(hi - lo + 1, 0).astype(np.int64)
    if n.sum() == 0:
        return out
    owner = np.repeat(np.arange(dist.size), n)
    first = np.repeat(lo.astype(np.int64), n)
    offset = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    beam = first + offset
    ang = beam * step - half + yaw
    ux, uy = np.cos(ang), np.sin(ang)
    b = dx[owner] * ux + dy[owner] * uy
    c = dist[owner] ** 2 - cr[owner] ** 2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = b - np.sqrt(disc)
    t = np.where((disc >= 0) & (t >= 0), t, np.inf)
    np.minimum.at(out, beam, t)
    return out


def per_cylinder_min_range(cfg: LaserConfig, x: float, y: float, yaw: float, cx, cy, cr) -> np.ndarray:
    """For each cylinder, the smallest range any beam returns on it (``inf`` if no beam hits)."""
    cx, cy, cr = np.asarray(cx, float), np.asarray(cy, float), np.asarray(cr, float)
    dx, dy = cx - x, cy - y
    dist = np.hypot(dx, dy)
    bearing = wrap_pi(np.arctan2(dy, dx) - yaw)
    half = math.radians(cfg.fov_deg) / 2
    step = 2 * half / (cfg.beams - 1)
    k = np.clip(np.rint((bearing + half) / step), 0, cfg.beams - 1)
    off = wrap_pi(-half + k * step - bearing)  # nearest beam's angle from the centre bearing
    along = dist * np.cos(off)
    across2 = (dist * np.sin(off)) ** 2
    disc = cr * cr - across2
    with np.errstate(invalid="ignore"):
        t = along - np.sqrt(disc)
    hit = (disc >= 0) & (along > 0) & (t <= cfg.range_m)
    out = np.where(hit, t, np.inf)
    return np.where(dist <= cr, 0.0, out)


def min_range(cfg: LaserConfig, per_cylinder: np.ndarray) -> float:
    """The smallest laser range (``d_obs``), ``cfg.range_m`` when nothing is in range."""
    if per_cylinder.size == 0:
        return float(cfg.range_m)
    return float(min(per_cylinder.min(), cfg.range_m))
