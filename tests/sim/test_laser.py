import math
from dataclasses import replace

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deepflight.sim import laser
from deepflight.sim.config import FORESTS, LaserConfig
from deepflight.sim.forest import random_forest

CFG = LaserConfig()


def raycast_scan(x, y, z, yaw, cx, cy, cr, height=6.0):
    """The same scan with pybullet's ray casting against real cylinder collision shapes."""
    c = p.connect(p.DIRECT)
    try:
        for a, b, r in zip(cx, cy, cr):
            shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=height, physicsClientId=c)
            p.createMultiBody(0, shape, -1, [a, b, height / 2], physicsClientId=c)
        ang = laser.beam_angles(CFG) + yaw
        start = [[x, y, z]] * len(ang)
        end = [[x + CFG.range_m * math.cos(t), y + CFG.range_m * math.sin(t), z] for t in ang]
        out = np.empty(len(ang))
        for i in range(0, len(ang), 256):  # rayTestBatch takes a bounded batch
            hits = p.rayTestBatch(start[i:i + 256], end[i:i + 256], physicsClientId=c)
            out[i:i + len(hits)] = [h[2] * CFG.range_m if h[0] >= 0 else CFG.range_m for h in hits]
        return out
    finally:
        p.disconnect(c)


@pytest.mark.parametrize("forest", sorted(FORESTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scan_matches_pybullet_ray_casting_to_1cm(seed, forest):
    rng = np.random.default_rng(seed)
    f = random_forest(replace(FORESTS[forest], half_extent_m=35.0), rng)
    yaw = rng.uniform(0, 2 * np.pi)
    near = f.near(0, 0, CFG.range_m)
    cx, cy, cr = f.x[near], f.y[near], f.radius[near]
    ours = laser.scan(CFG, 0.0, 0.0, yaw, cx, cy, cr)
    ref = raycast_scan(0.0, 0.0, 2.0, yaw, cx, cy, cr)
    # Every ray-cast range lies within what our scan gives for cylinders 1 cm thicker or
    # thinner: agreement to 1 cm on the surface, grazing beams included (where a 1 cm
    # change of radius turns a hit into a miss, ranges alone cannot be compared).
    thicker = laser.scan(CFG, 0.0, 0.0, yaw, cx, cy, cr + 0.01)
    thinner = laser.scan(CFG, 0.0, 0.0, yaw, cx, cy, cr - 0.01)
    assert np.all(ref >= thicker - 1e-6) and np.all(ref <= thinner + 1e-6)
    assert np.mean(np.abs(ours - ref) < 0.01) > 0.99
    assert np.count_nonzero(ours < CFG.range_m) > 100  # the scene really has returns


def test_scan_geometry_and_blind_spot():
    # one cylinder ahead at 5 m (surface at 4.5 m), one straight behind in the 90° blind spot
    r = laser.scan(CFG, 0, 0, 0, [5.0, -3.0], [0.0, 0.0], [0.5, 0.5])
    assert r[CFG.beams // 2] == pytest.approx(4.5)
    assert r.min() == pytest.approx(4.5)
    per = laser.per_cylinder_min_range(CFG, 0, 0, 0, [5.0, -3.0], [0.0, 0.0], [0.5, 0.5])
    assert per[0] == pytest.approx(4.5) and per[1] == np.inf


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0, 2 * math.pi))
def test_per_cylinder_minimum_equals_scan_minimum(seed, yaw):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    cx, cy = rng.uniform(-25, 25, n), rng.uniform(-25, 25, n)
    cr = rng.uniform(0.2, 1.5, n)
    keep = np.hypot(cx, cy) > cr + 0.1
    cx, cy, cr = cx[keep], cy[keep], cr[keep]
    full = laser.scan(CFG, 0, 0, yaw, cx, cy, cr)
    per = laser.per_cylinder_min_range(CFG, 0, 0, yaw, cx, cy, cr)
    assert laser.min_range(CFG, per) == pytest.approx(full.min(), abs=1e-9)
