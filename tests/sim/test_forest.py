import numpy as np
import pytest

from deepflight.sim.config import DEFAULT_FOREST, FORESTS, EnvConfig, ForestConfig, forest_config
from deepflight.sim.forest import random_forest, scripted_forest


@pytest.mark.parametrize("name", sorted(FORESTS))
def test_same_seed_same_forest_other_seed_other_forest(name):
    cfg = FORESTS[name]
    a = random_forest(cfg, np.random.default_rng(7))
    b = random_forest(cfg, np.random.default_rng(7))
    c = random_forest(cfg, np.random.default_rng(8))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y)
    assert len(a) != len(c) or not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("name", sorted(FORESTS))
def test_start_is_clear_and_cylinders_have_spec_size(name):
    cfg = FORESTS[name]
    for seed in range(20):
        f = random_forest(cfg, np.random.default_rng(seed), (3.0, -4.0))
        assert f.surface_distance(3.0, -4.0).min() >= cfg.clear_radius_m
        assert np.all(f.radius == 0.5) and f.height_m == 6.0


def test_dense_forest_reaches_100_m_in_every_direction_at_uniform_density():
    cfg = FORESTS["dense"]
    f = random_forest(cfg, np.random.default_rng(3))
    # 100 m of flight plus the 30 m sensor range fits inside in every direction
    assert cfg.half_extent_m >= 130
    # density is uniform: compare 16 equal squares against the Poisson expectation
    edges = np.linspace(-120, 120, 5)
    counts = np.histogram2d(f.x, f.y, bins=[edges, edges])[0].ravel()
    expected = cfg.density_per_m2 * (240 / 4) ** 2
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


def _cells(cfg, seed):
    """The forest of ``seed`` and, for each cylinder, its grid cell and offset from the cell
    centre. The grid's phase is the generator's first two draws (x, then y)."""
    f = random_forest(cfg, np.random.default_rng(seed))
    rng = np.random.default_rng(seed)
    px, py = rng.uniform(0, cfg.row_spacing_x_m), rng.uniform(0, cfg.row_spacing_y_m)
    i = np.round((f.x - px) / cfg.row_spacing_x_m)
    j = np.round((f.y - py) / cfg.row_spacing_y_m)
    return f, (px, py), i, j, f.x - (px + i * cfg.row_spacing_x_m), f.y - (py + j * cfg.row_spacing_y_m)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_paper_forest_is_one_jittered_cylinder_per_grid_cell(seed):
    cfg = FORESTS["paper"]
    assert (cfg.layout, cfg.row_spacing_x_m, cfg.row_spacing_y_m, cfg.jitter_x_m, cfg.jitter_y_m) == \
        ("grid", 6.0, 5.0, 1.0, 2.5)
    f, (px, py), i, j, dx, dy = _cells(cfg, seed)
    # jitter within the bounds, and used: the offsets fill them
    assert np.abs(dx).max() <= 1.0 and np.abs(dy).max() <= 2.5
    assert np.abs(dx).max() > 0.95 and np.abs(dy).max() > 2.4
    assert abs(np.mean(np.abs(dx)) - 0.5) < 0.05 and abs(np.mean(np.abs(dy)) - 1.25) < 0.1
    # one cylinder per cell: no cell twice, and every cell of the forest that the start's
    # clearing left alone is there
    cells = set(zip(i.tolist(), j.tolist()))
    assert len(cells) == len(f)
    ci, cj = np.meshgrid(np.arange(-25, 26), np.arange(-30, 31), indexing="ij")
    cx, cy = px + 6.0 * ci, py + 5.0 * cj
    inside = (np.abs(cx) < 130) & (np.abs(cy) < 130)
    far = np.hypot(cx, cy) > cfg.clear_radius_m + cfg.cylinder_radius_m + np.hypot(1.0, 2.5)
    assert all((a, b) in cells for a, b in zip(ci[inside & far].tolist(), cj[inside & far].tolist()))
    # 100 m of flight plus the 30 m sensor range in every direction, at one per 30 m²
    assert f.x.min() < -130 and f.x.max() > 130 and f.y.min() < -130 and f.y.max() > 130
    box = (np.abs(f.x) < 120) & (np.abs(f.y) < 120)
    assert abs(box.sum() / 240 ** 2 - 1 / 30) < 0.001
    assert cfg.mean_density_per_m2 == pytest.approx(1 / 30)


def test_paper_forest_grid_phase_is_new_every_episode_and_grid_axes_are_world_x_y():
    phases = [_cells(FORESTS["paper"], seed)[1] for seed in range(20)]
    assert len({round(p[0], 6) for p in phases}) == 20
    assert min(p[0] for p in phases) < 1.5 and max(p[0] for p in phases) > 4.5


def test_forests_by_name_and_unknown_name_lists_the_choices():
    assert forest_config() is FORESTS[DEFAULT_FOREST] and DEFAULT_FOREST == "paper"
    assert forest_config("dense").layout == "poisson" and forest_config("dense").density_per_m2 == 0.066
    with pytest.raises(ValueError, match="unknown forest 'jungle': choose one of paper, dense"):
        forest_config("jungle")
    with pytest.raises(ValueError, match="layout"):
        ForestConfig(layout="hexagonal")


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
    ("density_per_m2", float("nan")), ("row_spacing_x_m", 0.1), ("jitter_y_m", -1.0),
])
def test_forest_config_out_of_range_is_an_error(field, value):
    with pytest.raises(ValueError, match=field):
        ForestConfig(**{field: value})


@pytest.mark.parametrize("field, value", [("altitude_m", 7.0), ("max_steps", 0), ("n_actions", 8),
                                          ("policy_hz", 0.0)])
def test_env_config_out_of_range_is_an_error(field, value):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**{field: value})
