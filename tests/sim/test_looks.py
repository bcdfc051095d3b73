"""Looks (SPEC §1, deepflight.sim.looks): seeded, pixels only, held-out ranges, every parameter reaches the frame."""
import dataclasses
import math

import numpy as np
import pytest

from deepflight.sim.camera_effects import CameraEffects
from deepflight.sim.config import FORESTS, EnvConfig
from deepflight.sim.env import ForestEnv
from deepflight.sim.forest import random_forest, start_yaw_and_forest
from deepflight.sim.looks import (PLAIN, RANDOMIZED_FAMILIES, RANGES, UNSEEN_FAMILIES, CameraLook, Look,
                                  check_looks, draw_look, drawn_scalars)
from deepflight.sim.world import ForestWorld


def _inside(value, intervals):
    return any(lo <= value < hi for lo, hi in intervals)


def test_a_look_is_drawn_from_its_seed_alone():
    a, b, c = draw_look("randomized", 7), draw_look("randomized", 7), draw_look("randomized", 8)
    assert a == b and a != c
    assert draw_look("plain", 7) is PLAIN and draw_look("plain", None) is PLAIN
    assert Look.from_json(a.to_json()) == a
    with pytest.raises(ValueError, match="episode seed"):
        draw_look("randomized", None)
    with pytest.raises(ValueError, match="unknown looks 'shiny'.*plain, randomized, unseen"):
        check_looks("shiny")


@pytest.mark.parametrize("name", ["randomized", "unseen"])
def test_every_drawn_scalar_lies_in_its_looks_ranges_and_never_in_the_others(name):
    other = "unseen" if name == "randomized" else "randomized"
    families = RANDOMIZED_FAMILIES if name == "randomized" else UNSEEN_FAMILIES
    seen = {k: set() for k in families}
    for seed in range(400):
        look = draw_look(name, seed)
        for key, values in drawn_scalars(look).items():
            for v in values:
                assert _inside(v, RANGES[name][key]), (seed, key, v)
                assert not _inside(v, RANGES[other][key]), (seed, key, v)
        for surface in families:
            seen[surface].add(getattr(look, surface).family)
    assert all(seen[k] == set(families[k]) for k in families)  # every family is drawn


def test_unseen_shares_no_texture_family_and_no_interval_with_training():
    training = set().union(*RANDOMIZED_FAMILIES.values()) | {PLAIN.cylinder.family}
    assert not training & set().union(*UNSEEN_FAMILIES.values())
    assert set(RANGES["randomized"]) == set(RANGES["unseen"])
    for key in RANGES["unseen"]:
        for lo, hi in RANGES["unseen"][key]:
            for lo2, hi2 in RANGES["randomized"][key]:
                assert hi <= lo2 or hi2 <= lo, key


def test_the_forest_of_a_seed_is_the_same_in_every_look_and_only_pixels_change():
    runs = {}
    for looks in ("plain", "randomized", "unseen"):
        env = ForestEnv(EnvConfig(looks=looks))
        obs, info = env.reset(seed=1234)
        trace, frames = [info["pose"]], [obs]
        for a in [8, 8, 4, 0, 0, 4] * 5:
            obs, r, term, trunc, info = env.step(a)
            trace.append((info["pose"], r, info["d_obs_m"], info["obstacles_encountered"]))
            frames.append(obs)
        assert info["looks"] == looks and env.look.name == looks
        runs[looks] = (env.forest, trace, frames)
        env.close()
    (f0, t0, p0), (f1, t1, p1), (f2, t2, p2) = runs["plain"], runs["randomized"], runs["unseen"]
    assert np.array_equal(f0.x, f1.x) and np.array_equal(f0.x, f2.x)
    assert t0 == t1 == t2
    assert not np.array_equal(p0[-1], p1[-1]) and not np.array_equal(p1[-1], p2[-1])


def test_same_seed_same_frames_in_a_drawn_look():
    def roll():
        env = ForestEnv(EnvConfig(looks="unseen"))
        obs, _ = env.reset(seed=99)
        out = [obs]
        for a in [8, 0, 4] * 6:
            out.append(env.step(a)[0])
        env.close()
        return out
    assert all(np.array_equal(x, y) for x, y in zip(roll(), roll()))


def test_plain_share_flies_that_share_of_seeds_plain():
    plain = sum(draw_look("randomized", s, plain_share=0.25).plain for s in range(400))
    assert 70 <= plain <= 130
    assert not any(draw_look("randomized", s).plain for s in range(50))
    with pytest.raises(ValueError, match="plain_share"):
        EnvConfig(looks="plain", plain_share=0.5)
    with pytest.raises(ValueError, match="looks='glossy' is out of range"):
        EnvConfig(looks="glossy")


@pytest.fixture(scope="module")
def scene():
    world = ForestWorld()
    rng = np.random.default_rng(3)
    forest = random_forest(FORESTS["paper"], rng)
    yield world, forest
    world.close()


def _frame(world, forest, look, yaw_rate=0.0, frames=1):
    world.reset(forest, 0.3, 0.2, 2.0, 0.7, 1.0, look=look)
    world.quad.reset(0.3, 0.2, 2.0, 0.7)
    s = dataclasses.replace(world.state(), yaw_rate=yaw_rate)
    img = None
    for i in range(frames):
        img = world.render(dataclasses.replace(s, t_s=0.1 * i))
    return img


# one changed field at a time, from a look with a perfect camera and no shadows
_SURFACE_CHANGES = {"family": "checker", "color": (40, 160, 90), "contrast": 0.45, "scale_m": 0.5}
_LIGHT_CHANGES = {"azimuth_deg": 150.0, "elevation_deg": 40.0, "warmth": 0.09, "ambient": 0.5, "diffuse": 0.5,
                  "specular": 0.19, "shadow_strength": 0.5}
_CAMERA_CHANGES = {"exposure": 1.3, "gamma": 1.2, "noise_sigma": 5.0, "exposure_time_s": 0.02, "jpeg_quality": 60,
                   "tilt_deg": 2.5, "hfov_error_deg": 1.5, "auto_exposure": True}


def _base():
    base = draw_look("randomized", 5)
    return dataclasses.replace(base, camera=CameraLook(),
                               light=dataclasses.replace(base.light, shadow_strength=0.0),
                               cylinder=dataclasses.replace(base.cylinder, family="noise", contrast=0.3),
                               ground=dataclasses.replace(base.ground, family="noise", contrast=0.3),
                               sky=dataclasses.replace(base.sky, family="clouds", contrast=0.3))


@pytest.mark.parametrize("part,field", [(p, f) for p in ("cylinder", "ground", "sky") for f in _SURFACE_CHANGES]
                         + [("light", f) for f in _LIGHT_CHANGES] + [("camera", f) for f in _CAMERA_CHANGES])
def test_every_look_parameter_reaches_the_frame(scene, part, field):
    world, forest = scene
    base = _base()
    changes = _SURFACE_CHANGES if part in ("cylinder", "ground", "sky") else (
        _LIGHT_CHANGES if part == "light" else _CAMERA_CHANGES)
    changed = dataclasses.replace(base, **{part: dataclasses.replace(getattr(base, part), **{field: changes[field]})})
    yaw_rate = 0.8 if field == "exposure_time_s" else 0.0
    a, b = _frame(world, forest, base, yaw_rate), _frame(world, forest, changed, yaw_rate)
    assert a.shape == b.shape == (84, 84, 3)
    assert np.abs(a.astype(int) - b.astype(int)).sum() > 0, (part, field)


def test_latency_shows_an_older_frame_and_a_drop_repeats_the_last_one_shown():
    frames = [np.full((4, 4, 3), v, np.uint8) for v in (10, 20, 30, 40)]
    late = CameraEffects(CameraLook(latency_s=0.1), seed=0, pixel_angle_rad=0.01)
    shown = [late.apply(f, 0.1 * i, 0.0)[0, 0, 0] for i, f in enumerate(frames)]
    assert shown == [10, 10, 20, 30]
    lossy = CameraEffects(CameraLook(drop_chance=0.999), seed=0, pixel_angle_rad=0.01)
    shown = [lossy.apply(f, 0.1 * i, 0.0)[0, 0, 0] for i, f in enumerate(frames)]
    assert shown == [10, 10, 10, 10]


def test_auto_exposure_meters_a_dark_world_to_a_picture(scene):
    world, forest = scene
    dark = dataclasses.replace(_base(), camera=CameraLook(exposure=0.3))
    metered = dataclasses.replace(dark, camera=CameraLook(exposure=1.0, auto_exposure=True))
    biased = dataclasses.replace(dark, camera=CameraLook(exposure=0.5, auto_exposure=True))
    a, b, c = (_frame(world, forest, look) for look in (dark, metered, biased))
    assert a.mean() < 40 and 80 < b.mean() < 140
    assert c.mean() == pytest.approx(0.5 * b.mean(), rel=0.05)  # the look's exposure: a bias on the metered frame
    assert all(draw_look("unseen", s).camera.auto_exposure for s in range(20))
    assert not any(draw_look("randomized", s).camera.auto_exposure for s in range(20))


def test_motion_blur_grows_with_the_yaw_rate(scene):
    world, forest = scene
    look = dataclasses.replace(_base(), camera=CameraLook(exposure_time_s=0.03))
    still, slow, fast = (_frame(world, forest, look, w) for w in (0.0, 0.3, 0.8))
    sharp = _frame(world, forest, _base(), 0.0)
    assert np.array_equal(still, sharp)
    # blur takes the edges' contrast away along the sweep: sideways gradients fall with the rate
    edges = [np.abs(np.diff(x.astype(int), axis=1)).sum() for x in (sharp, slow, fast)]
    assert edges[0] > edges[1] > edges[2]


@pytest.mark.parametrize("name", ["randomized", "unseen"])
def test_culled_scene_renders_exactly_what_the_full_scene_renders_in_drawn_looks(name):
    culled, full = ForestWorld(), ForestWorld(full_scene=True)
    rng = np.random.default_rng(11)
    frames = 0
    try:
        for seed in range(8):
            look = draw_look(name, seed)
            look = dataclasses.replace(look, camera=dataclasses.replace(look.camera, noise_sigma=0.0, jpeg_quality=0,
                                                                        latency_s=0.0, drop_chance=0.0))
            _, forest = start_yaw_and_forest(FORESTS["paper" if seed % 2 else "dense"], np.random.default_rng(seed))
            for w in (culled, full):
                w.reset(forest, 0, 0, 2.0, 0.0, look=look)
            for _ in range(6):
                x, y = rng.uniform(-20, 20, 2)
                yaw = rng.uniform(0, 2 * math.pi)
                if forest.surface_distance(x, y).min() < 0.75:
                    continue
                for w in (culled, full):
                    w.quad.reset(x, y, 2.0, yaw)
                a, b = culled.render(culled.state()), full.render(full.state())
                assert np.array_equal(a, b), (name, seed, look.camera.tilt_deg)
                frames += 1
    finally:
        culled.close(), full.close()
    assert frames > 30
