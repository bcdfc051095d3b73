"""Top-down views of a forest and the paths flown through it (paper Fig. 9)."""
from __future__ import annotations

import numpy as np
from matplotlib.patches import Circle

from deepflight.sim.forest import Forest


def draw_topdown(ax, forest: Forest, paths, margin_m: float = 8.0, crashed=None, labels=None,
                 zone_m: float | None = None, goal=None, arrival_radius_m: float = 0.0) -> None:
    """Draw the cylinders around ``paths`` (each an (N, 2+) array of x, y) on ``ax``.

    Only cylinders within the paths' bounding box plus ``margin_m`` are drawn, so the
    plot stays readable in a 270 m wide forest. A crash is marked with a red cross.
    ``zone_m`` (the reward's safe distance, 2.0 m) draws the negative-reward zone around
    each cylinder's surface as a ring, as the paper's Fig. 9 does. ``goal`` (x, y), the goal
    task's (SPEC §1), is drawn as a star inside its ``arrival_radius_m`` circle, and the view
    takes it in.
    """
    paths = [np.asarray(pth, dtype=float)[:, :2] for pth in paths]
    pts = np.concatenate(paths) if paths else np.zeros((1, 2))
    if goal is not None:
        pts = np.concatenate([pts, np.asarray(goal, dtype=float).reshape(1, 2)])
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    sel = (forest.x > lo[0]) & (forest.x < hi[0]) & (forest.y > lo[1]) & (forest.y < hi[1])
    for k, (x, y, r) in enumerate(zip(forest.x[sel], forest.y[sel], forest.radius[sel])):
        if zone_m:
            ax.add_patch(Circle((x, y), r + zone_m, facecolor=(1.0, 0.55, 0.45, 0.18), edgecolor=(0.85, 0.3, 0.2, 0.6),
                                lw=0.6, label=f"reward zone ({zone_m:g} m)" if k == 0 else None))
        ax.add_patch(Circle((x, y), r, color="0.45", lw=0))
    for i, pth in enumerate(paths):
        label = labels[i] if labels is not None else None
        (line,) = ax.plot(pth[:, 0], pth[:, 1], lw=1.4, label=label)
        ax.plot(pth[0, 0], pth[0, 1], "o", color=line.get_color(), ms=4)
        if crashed is not None and crashed[i]:
            ax.plot(pth[-1, 0], pth[-1, 1], "x", color="red", ms=8, mew=2)
    if goal is not None:
        if arrival_radius_m > 0:
            ax.add_patch(Circle(tuple(goal), arrival_radius_m, fill=False, edgecolor="green", lw=1.0))
        ax.plot(goal[0], goal[1], "*", color="green", ms=10, label="goal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
