import numpy as np
import pytest

from deepflight.sim.config import EnvConfig, ForestConfig
from deepflight.sim.forest import random_forest, scripted_forest


def test_same_seed_same_forest_other_seed_other_forest():
    a = random_forest(ForestConfig(), np.random.default_rng(7))
    b = random_forest(ForestConfig(), np.random.default_rng(7))
    c = random_forest(ForestConfig(), np.random.default_rng(8))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y)
    assert len(a) != len(c) or not np.array_equal(a.x, c.x)


def test_start_is_clear_and_cylinders_have_spec_size():
    cfg = ForestConfig()
    for seed in range(20):
        f = random_forest(cfg, np.random.default_rng(seed))
        assert f.surface_distance(0.0, 0.0).min() >= cfg.clear_radius_m
        assert np.all(f.radius == 0.5) and f.height_m == 6.0


def test_forest_reaches_100_m_in_every_direction_at_uniform_density():
    cfg = ForestConfig()
    f = random_forest(cfg, np.random.default_rng(3))
    # 100 m of flight plus the 30 m sensor range fits inside in every direction
    assert cfg.half_extent_m >= 130
    # density is uniform: compare 16 equal squares against the Poisson expectation
    edges = np.linspace(-120, 120, 5)
    counts = np.histogram2d(f.x, f.y, bins=[edges, edges])[0].ravel()
    expected = cfg.density_per_m2 * (240 / 4) ** 2
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


def test_scripted_forest_validation_names_the_bad_entry():
    f = scripted_forest([(1, 2, 0.5), [3.0, 4.0, 1.0]], 6.0)
    assert f.as_list() == [(1.0, 2.0, 0.5), (3.0, 4.0, 1.0)]
    with pytest.raises(ValueError, match=r"obstacles\[1\]"):
        scripted_forest([(1, 2, 0.5), (1, 2)], 6.0)
    with pytest.raises(ValueError, match="radius"):
        scripted_forest([(1, 2, -0.5)], 6.0)
    with pytest.raises(ValueError, match="non-finite"):
        scripted_forest([(np.nan, 2, 0.5)], 6.0)
    with pytest.raises(ValueError, match="sequence"):
        scripted_forest(5, 6.0)


@pytest.mark.parametrize("field, value", [
    ("density_per_m2", -0.1), ("cylinder_radius_m", 0.0), ("half_extent_m", 1.0),
    ("density_per_m2", float("nan")),
])
def test_forest_config_out_of_range_is_an_error(field, value):
    with pytest.raises(ValueError, match=field):
        ForestConfig(**{field: value})


@pytest.mark.parametrize("field, value", [("altitude_m", 7.0), ("max_steps", 0), ("n_actions", 8),
                                          ("policy_hz", 0.0)])
def test_env_config_out_of_range_is_an_error(field, value):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**{field: value})
