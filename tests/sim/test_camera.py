import math

import numpy as np
import pytest

from deepflight.sim.config import FORESTS
from deepflight.sim.forest import random_forest, scripted_forest
from deepflight.sim.world import ForestWorld


@pytest.fixture(scope="module")
def worlds():
    culled, full = ForestWorld(), ForestWorld(full_scene=True)
    yield culled, full
    culled.close(), full.close()


@pytest.mark.parametrize("forest", sorted(FORESTS))
def test_culled_scene_renders_exactly_what_the_full_scene_renders(worlds, forest):
    culled, full = worlds
    rng = np.random.default_rng(42)
    frames = 0
    for _ in range(6):
        f = random_forest(FORESTS[forest], rng)
        for w in worlds:
            w.reset(f, 0, 0, 2.0, 0.0)
        for _ in range(10):
            x, y = rng.uniform(-20, 20, 2)
            yaw = rng.uniform(0, 2 * np.pi)
            if f.surface_distance(x, y).min() < 0.75:
                continue
            for w in worlds:
                w.quad.reset(x, y, 2.0, yaw)
            a, b = culled.render(culled.state()), full.render(full.state())
            assert np.array_equal(a, b)
            assert culled.camera.visible_count < full.camera.visible_count
            frames += 1
    assert frames > 40


def test_image_geometry_left_is_left_and_ground_is_below(worlds):
    w = worlds[0]
    # a cylinder 5 m ahead and 20° to the left (FLU: +y)
    b = math.radians(20)
    w.reset(scripted_forest([(5 * math.cos(b), 5 * math.sin(b), 0.5)], 6.0), 0, 0, 2.0, 0.0)
    img = w.render(w.state())
    assert img.shape == (84, 84, 3) and img.dtype == np.uint8
    dark_cols = np.flatnonzero(img[42, :, 0] < 140)
    assert dark_cols.size > 0 and dark_cols.max() < 42  # left half of the image
    cfg = w.camera_cfg
    assert img[83, 83, 0] == cfg.ground_gray and img[0, 83, 0] == cfg.sky_gray


def test_empty_forest_is_sky_over_ground(worlds):
    w = worlds[0]
    w.reset(scripted_forest([], 6.0), 0, 0, 2.0, 1.0)
    img = w.render(w.state())[:, :, 0]
    assert np.all(img[:42] == w.camera_cfg.sky_gray) and np.all(img[43:] == w.camera_cfg.ground_gray)
