"""The depth and laser sensors (SPEC §1 "sensor"): their truth from the world, their error
models against the figures they cite, the observation's encoding, and the env that feeds them."""
import math

import numpy as np
import pytest

from deepflight.common.sensors import (DEPTH_RANGE_M, decode_depth, decode_scan, encode_depth, encode_scan,
                                       observation_shape)
from deepflight.sim.config import EnvConfig
from deepflight.sim.env import ForestEnv
from deepflight.sim.sensors import DepthModel, LaserModel, model_for

ONE_TREE = {"obstacles": [(6.0, 0.0, 0.5)], "start": (0.0, 0.0, 0.0)}


def test_the_fast_scan_is_the_reference_scan():
    env = ForestEnv()
    rng = np.random.default_rng(0)
    try:
        for k in range(25):
            env.reset(seed=2000 + k)
            for _ in range(int(rng.integers(0, 30))):
                _, _, done, trunc, _ = env.step(int(rng.integers(9)))
                if done or trunc:
                    break
            s = env.world.state()
            assert np.allclose(env.world.laser_scan_fast(s), env.world.laser_scan(s), atol=1e-9, rtol=0)
    finally:
        env.close()


def test_the_laser_model_has_the_datasheets_noise_and_its_dropouts():
    m, rng = LaserModel(), np.random.default_rng(1)
    near, far = m.read(np.full(200_000, 5.0), rng, 30.0), m.read(np.full(200_000, 20.0), rng, 30.0)
    kept_near, kept_far = near[near < 30.0], far[far < 30.0]
    assert abs(kept_near.std() - 0.03) < 0.002 and abs(kept_far.std() - 0.05) < 0.002
    assert abs(kept_near.mean() - 5.0) < 0.001
    assert abs((near == 30.0).mean() - 0.01) < 0.002  # a dropped beam reads the range
    assert np.all(m.read(np.array([0.05, 30.0]), rng, 30.0) == 30.0)  # below 0.1 m, and nothing hit: no echo


def test_the_depth_error_grows_with_the_square_of_the_range():
    m, rng = DepthModel(edge_hole_prob=0.0, thin_px=0), np.random.default_rng(2)
    for z in (1.0, 2.0, 4.0):
        got = m.read(np.full((300, 300), z), rng)
        want = z * z * 0.08 / (446.8 * 0.050)  # 1.4 cm at 2 m
        assert abs(np.nanstd(got) - want) < 0.05 * want
    far = m.read(np.array([[0.2, 12.0, np.inf]]), rng)
    assert np.isnan(far).all()  # nearer than 0.3 m, beyond 10 m, the sky: no depth


def test_depth_holes_sit_at_edges_and_on_thin_surfaces():
    m, rng = DepthModel(edge_hole_prob=1.0, subpixel_px=0.0), np.random.default_rng(3)
    z = np.full((10, 20), 8.0)
    z[:, 8:12] = 3.0  # a 4-pixel-wide near surface
    z[:, 15] = 2.0  # a 1-pixel-wide one
    got = m.read(z, rng)
    assert np.isnan(got[:, 7]).all() and np.isnan(got[:, 8]).all() and np.isnan(got[:, 11]).all()
    assert np.allclose(got[:, 9:11], 3.0) and np.allclose(got[:, 2:6], 8.0)
    assert np.isnan(got[:, 15]).all()


def test_the_world_renders_metric_depth():
    env = ForestEnv()
    try:
        env.reset(options=ONE_TREE)
        s = env.world.state()
        z = env.world.render_depth(s)
        lens_to_surface = 6.0 - 0.5 - env.config.camera.forward_offset_m
        assert abs(z[42, 42] - lens_to_surface) < 0.05  # the tree ahead, along the optical axis
        assert np.isinf(z[0, 0])  # the sky
        tan_v = math.tan(math.radians(env.config.camera.vfov_deg) / 2)
        down = -(1 - 2 * 83 / 84) * tan_v  # the bottom row's ray (camera.py: rows sampled at i, not i + 0.5)
        assert abs(z[83, 5] - s.z / down) < 0.02  # the ground at the bottom edge
    finally:
        env.close()


def test_the_encodings_round_trip():
    z = np.array([0.5, 2.0, 9.5])
    assert np.allclose(decode_depth(encode_depth(z)), z, atol=DEPTH_RANGE_M / 255)
    assert encode_depth(np.array([np.nan, np.inf, 11.0, -1.0])).tolist() == [0, 0, 0, 0]
    assert encode_depth(np.array([DEPTH_RANGE_M])).tolist() == [1]  # valid, however far: never "no depth"
    d = np.array([0.5, 1.0, 10.0, 29.0])
    assert np.all(np.abs(decode_scan(encode_scan(d)) - d) < np.array([0.03, 0.05, 0.13, 0.22]))
    assert encode_scan(np.array([np.inf, 40.0])).tolist() == [255, 255]


@pytest.mark.parametrize("sensor", ["laser", "depth"])
def test_the_env_feeds_the_sensor_the_same_by_seed(sensor):
    a, b = ForestEnv(sensor=sensor), ForestEnv(EnvConfig(sensor=sensor))
    try:
        assert a.observation_space.shape == observation_shape(sensor)
        oa, _ = a.reset(seed=1_000_003)
        ob, _ = b.reset(seed=1_000_003)
        assert oa.shape == observation_shape(sensor) and oa.dtype == np.uint8 and np.array_equal(oa, ob)
        for _ in range(5):
            oa, *_ = a.step(4)
            ob, *_ = b.step(4)
        assert np.array_equal(oa, ob) and not np.array_equal(oa[0], oa[-1])  # frames move on
    finally:
        a.close()
        b.close()


def test_the_laser_observation_shows_the_tree_ahead():
    env = ForestEnv(sensor="laser")
    try:
        obs, info = env.reset(seed=7, options=ONE_TREE)
        ranges = decode_scan(obs[-1])
        assert abs(ranges[540] - 5.5) < 0.3  # the middle beam looks straight ahead at the tree
        assert ranges[:100].min() > 25.0  # the right flank is clear
    finally:
        env.close()


def test_looks_perturb_the_error_models_within_disjoint_ranges():
    r = [model_for("laser", "randomized", s).sigma_near_m / 0.03 for s in range(200)]
    u = [model_for("laser", "unseen", s).sigma_near_m / 0.03 for s in range(200)]
    assert 0.5 <= min(r) and max(r) <= 2.0 and 2.0 <= min(u) and max(u) <= 3.0
    assert model_for("depth", "plain", 5) == DepthModel()


def test_a_sensor_not_in_spec_is_refused():
    with pytest.raises(ValueError, match="sensor"):
        EnvConfig(sensor="sonar")
