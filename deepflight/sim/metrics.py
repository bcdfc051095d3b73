"""The paper's metrics (paper III-E, IV-B; SPEC §1): obstacle encounters, avoidance rate,
and the Kaplan–Meier collision-free probability against distance flown.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

# An obstacle that entered the 2.0 m zone must leave it by this much more before another
# approach counts, so a UAV skimming the boundary is not counted twice per pass.
ENCOUNTER_HYSTERESIS_M = 0.25


class EncounterTracker:
    """Counts approaches: an obstacle is encountered when its laser range drops to
    ``safe_distance_m`` or below (the negative-reward zone); each approach counts once."""

    def __init__(self, safe_distance_m: float = 2.0, hysteresis_m: float = ENCOUNTER_HYSTERESIS_M):
        self.safe_distance_m = safe_distance_m
        self.release_m = safe_distance_m + hysteresis_m
        self.count = 0
        self._inside: set = set()

    def reset(self) -> None:
        self.count = 0
        self._inside = set()

    def update(self, idx: np.ndarray, ranges: np.ndarray) -> int:
        """Feed the per-cylinder laser ranges of one step; returns new encounters this step."""
        near = ranges <= self.release_m
        still = set(idx[near].tolist())
        entering = set(idx[ranges <= self.safe_distance_m].tolist()) - self._inside
        self._inside = (self._inside & still) | entering
        self.count += len(entering)
        return len(entering)


def kaplan_meier(distances: Sequence[float], crashed: Sequence[bool], at: Iterable[float]) -> dict:
    """Collision-free probability S(x) at each x in ``at``.

    ``distances[i]`` is how far episode i flew; ``crashed[i]`` whether it ended in a crash
    (an event) or was truncated (censored at that distance). S(x) is the product over crash
    distances t <= x of (1 - crashes at t / episodes still flying at t).
    """
    d = np.asarray(distances, dtype=float)
    e = np.asarray(crashed, dtype=bool)
    if d.shape != e.shape:
        raise ValueError("distances and crashed must have the same length")
    times = np.unique(d[e])
    surv, s = [], 1.0
    for t in times:
        at_risk = np.count_nonzero(d >= t)
        events = np.count_nonzero((d == t) & e)
        s *= 1.0 - events / at_risk
        surv.append(s)
    surv = np.asarray(surv)
    out = {}
    for x in at:
        k = np.searchsorted(times, x, side="right")
        out[x] = float(surv[k - 1]) if k > 0 else 1.0
    return out


def avoidance_rate(crashes: int, encountered: int) -> float:
    """1 - crashes / obstacles encountered; 1.0 when nothing was encountered."""
    if encountered <= 0:
        return 1.0
    return 1.0 - crashes / encountered
