"""Looks: how the world and the camera appear, as a named, seeded part of the world (SPEC §1).

A look changes pixels only: never the layout, the physics, the reward or the metrics. Three
named looks:

* ``plain`` (the default, the paper's): grey cylinders (100) on a lighter ground (170)
  under a grey sky (230), pybullet's one default light, a perfect level camera. Its frames
  are bit for bit those of the code before looks existed, so Table I stays reproducible.
* ``randomized`` (training, as CAD2RL randomized textures and lighting): every episode draws,
  from its seed, a texture for the cylinders, the ground and the sky (procedural families
  and photographs that scikit-image ships), their colours and brightness, the light's
  direction, colour and ambient / diffuse / specular shares, ground shadows on or off and how
  dark, and a camera: exposure and gamma, sensor noise, motion blur at the flight's yaw rate,
  JPEG compression, a mount tilt, a field-of-view error, frame latency and frame drops.
  Its camera keeps a fixed exposure.
* ``unseen`` (evaluation only): the same parameters drawn from ranges and texture families
  that ``randomized`` never draws (:data:`RANGES`; ``tests/sim/test_looks.py`` checks every
  scalar and every family), so its score measures generalization, not memory. Its camera
  meters each frame (auto exposure) before its exposure bias and gamma, as most cameras do,
  so a dark world with a dark exposure is still a picture.

How a drawn look is held: :class:`Look` is frozen and JSON-able (:meth:`Look.to_json`), so
an eval JSON, a run log and a checkpoint record exactly what the camera was. The draw uses
its own random stream, ``np.random.default_rng([seed, LOOKS_STREAM])``, never the forest's
``default_rng(seed)``: the same seed gives the same forest in every look, and the same look
in the env and in the SITL vehicle.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from deepflight.common.looks import DEFAULT_LOOKS, LOOKS, TRAINING_LOOKS  # noqa: F401 (re-exported)

LOOKS_STREAM = 0x100C5  # second word of the look's seed sequence: a stream apart from the forest's

# Texture families. Training (plain and randomized) and unseen share none (SPEC §1).
RANDOMIZED_FAMILIES = {
    "cylinder": ("flat", "noise", "bark", "checker", "gradient", "photo:brick"),
    "ground": ("flat", "noise", "checker", "gradient", "photo:grass"),
    "sky": ("flat", "gradient", "clouds"),
}
UNSEEN_FAMILIES = {
    "cylinder": ("cells", "waves", "photo:gravel"),
    "ground": ("cells", "waves", "photo:gravel"),
    "sky": ("bands",),
}


def _bands(lo: float, hi: float, n: int, even: bool) -> tuple:
    """Every other one of ``n`` equal bands over [lo, hi): the even-numbered ones or the odd."""
    w = (hi - lo) / n
    return tuple((lo + i * w, lo + (i + 1) * w) for i in range(n) if (i % 2 == 0) == even)


# Where each look draws each scalar: a union of half-open intervals [lo, hi). Drawn uniformly
# over the union (each interval weighted by its width). Randomized and unseen never overlap:
# where a parameter's plausible span has one sensible end for each, unseen takes the outer or
# the rarer part (a low sun, a dull sensor, a long exposure); where both ends matter (hue,
# brightness) the span is cut into interleaved bands and each look takes every other one.
RANGES = {
    "randomized": {
        "hue_deg": _bands(0.0, 360.0, 6, even=True),  # 0-60, 120-180, 240-300 degrees
        "saturation": ((0.0, 0.5),),
        "value": _bands(0.1, 1.0, 9, even=True),  # brightness 0.1-0.2, 0.3-0.4, ... 0.9-1.0
        "contrast": ((0.1, 0.5),),  # the texture's swing around its colour, share of the colour
        "scale_m": ((0.4, 1.6),),  # the texture's period on the surface
        "light_azimuth_deg": ((0.0, 180.0),),  # world frame (ENU, from +x counter-clockwise)
        "light_elevation_deg": ((35.0, 85.0),),
        "light_warmth": ((-0.1, 0.1),),  # light colour (1 + w, 1, 1 - w), scaled to a peak of 1
        "ambient": ((0.45, 0.75),),
        "diffuse": ((0.25, 0.55),),
        "specular": ((0.0, 0.2),),
        "shadow_strength": ((0.3, 0.6),),  # share of the direct light a shadow takes away
        "exposure": ((0.75, 1.35),),  # gain on linear intensity
        "gamma": ((0.8, 1.25),),
        "noise_sigma": ((0.0, 6.0),),  # grey levels, Gaussian per pixel and channel
        "exposure_time_s": ((0.0, 0.02),),  # motion blur: the image sweeps yaw_rate * this
        "jpeg_quality": ((55.0, 101.0),),  # 101 and above: no compression
        "tilt_deg": ((-3.0, 3.0),),  # mount pitch, > 0 looks up
        "hfov_error_deg": ((-2.0, 2.0),),
        "latency_s": ((0.0, 0.1),),  # a frame is shown this long after its exposure
        "drop_chance": ((0.0, 0.05),),  # a frame lost and the one before shown again
    },
    "unseen": {
        "hue_deg": _bands(0.0, 360.0, 6, even=False),  # 60-120, 180-240, 300-360 degrees
        "saturation": ((0.5, 0.8),),
        "value": _bands(0.1, 1.0, 9, even=False),  # 0.2-0.3, 0.4-0.5, 0.6-0.7, 0.8-0.9
        "contrast": ((0.5, 0.7),),
        "scale_m": ((1.6, 3.0),),
        "light_azimuth_deg": ((180.0, 360.0),),
        "light_elevation_deg": ((15.0, 35.0),),  # a low sun: long shadows, dim ground
        "light_warmth": ((-0.25, -0.1), (0.1, 0.25)),
        "ambient": ((0.3, 0.45),),
        "diffuse": ((0.55, 0.75),),
        "specular": ((0.2, 0.4),),
        "shadow_strength": ((0.6, 0.8),),
        "exposure": ((0.55, 0.75), (1.35, 1.6)),
        "gamma": ((0.65, 0.8), (1.25, 1.45)),
        "noise_sigma": ((6.0, 10.0),),
        "exposure_time_s": ((0.02, 0.035),),
        "jpeg_quality": ((30.0, 55.0),),
        "tilt_deg": ((-5.0, -3.0), (3.0, 5.0)),
        "hfov_error_deg": ((-3.5, -2.0), (2.0, 3.5)),
        "latency_s": ((0.1, 0.15),),
        "drop_chance": ((0.05, 0.08),),
    },
}
# The chance that an episode's ground shows the cylinders' shadows (strength drawn as above).
SHADOW_CHANCE = {"randomized": 0.5, "unseen": 1.0}
SURFACE_SCALARS = ("hue_deg", "saturation", "value", "contrast", "scale_m")


@dataclass(frozen=True)
class Surface:
    """One surface's appearance: a texture family over a base colour (RGB, 0-255)."""

    family: str = "flat"
    color: tuple = (100, 100, 100)
    contrast: float = 0.0  # the pattern's swing around ``color``, as a share of it
    scale_m: float = 1.0  # the pattern's period on the surface (metres; sky: per radian)
    pattern_seed: int = 0  # the procedural pattern's own seed
    # what the colour was drawn from (HSV), kept for the record and the range tests
    hue_deg: float = 0.0
    saturation: float = 0.0
    value: float = 0.0


@dataclass(frozen=True)
class Lighting:
    """The one directional light and how surfaces take it (pybullet TinyRenderer's model)."""

    azimuth_deg: float = math.degrees(math.atan2(0.3, 0.4))  # plain: pybullet light (0.4, 0.3, 1.0)
    elevation_deg: float = math.degrees(math.atan2(1.0, 0.5))
    warmth: float = 0.0
    ambient: float = 0.6  # pybullet's TinyRenderer defaults (plain)
    diffuse: float = 0.35
    specular: float = 0.05
    shadow_strength: float = 0.0  # 0: no ground shadows

    @property
    def direction(self) -> tuple:
        """Unit vector towards the light, ENU."""
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))

    @property
    def color(self) -> tuple:
        c = (1.0 + self.warmth, 1.0, 1.0 - self.warmth)
        peak = max(c)
        return tuple(v / peak for v in c)


@dataclass(frozen=True)
class CameraLook:
    """The camera's own effects, applied to the rendered image in this order: motion blur,
    exposure and gamma, noise, JPEG; then latency and drops decide which image is shown."""

    exposure: float = 1.0
    gamma: float = 1.0
    noise_sigma: float = 0.0
    exposure_time_s: float = 0.0
    jpeg_quality: int = 0  # 0: none
    tilt_deg: float = 0.0
    hfov_error_deg: float = 0.0
    latency_s: float = 0.0
    drop_chance: float = 0.0
    # Meter every frame and scale it to a mean of AUTO_EXPOSURE_TARGET before ``exposure``
    # (then an exposure bias) and gamma, as a camera's auto exposure does: unseen's cameras do,
    # randomized's keep a fixed exposure, so unseen's exposure and gamma are errors on top of a
    # metered frame and never bury a dark world in black.
    auto_exposure: bool = False

    @property
    def perfect(self) -> bool:
        return self == CameraLook()


@dataclass(frozen=True)
class Look:
    """One episode's look: drawn by :func:`draw_look` from a look name and the episode seed."""

    name: str = "plain"
    seed: int | None = None
    cylinder: Surface = Surface(color=(100, 100, 100), value=100 / 255)
    ground: Surface = Surface(color=(170, 170, 170), value=170 / 255)
    sky: Surface = Surface(color=(230, 230, 230), value=230 / 255)
    light: Lighting = Lighting()
    camera: CameraLook = CameraLook()

    @property
    def plain(self) -> bool:
        return self.name == "plain"

    def to_json(self) -> dict:
        d = asdict(self)
        for key in ("cylinder", "ground", "sky"):
            d[key]["color"] = list(d[key]["color"])
        return d

    @classmethod
    def from_json(cls, d: dict) -> "Look":
        """The look a :meth:`to_json` record describes (a run log's, an eval JSON's)."""
        try:
            surfaces = {k: Surface(**{**d[k], "color": tuple(d[k]["color"])}) for k in ("cylinder", "ground", "sky")}
            return cls(name=str(d["name"]), seed=d["seed"], light=Lighting(**d["light"]),
                       camera=CameraLook(**d["camera"]), **surfaces)
        except (KeyError, TypeError) as e:
            raise ValueError(f"not a look record ({e})") from None


PLAIN = Look()


def check_looks(name: str) -> str:
    """``name`` if it is one of :data:`LOOKS`; ValueError listing the choices otherwise."""
    if name not in LOOKS:
        raise ValueError(f"unknown looks {name!r}: choose one of {', '.join(LOOKS)}")
    return name


def _uniform_over(rng: np.random.Generator, intervals) -> float:
    widths = np.array([hi - lo for lo, hi in intervals])
    i = int(rng.choice(len(intervals), p=widths / widths.sum())) if len(intervals) > 1 else 0
    lo, hi = intervals[i]
    return float(lo + rng.random() * (hi - lo))


def _hsv_to_rgb(h_deg: float, s: float, v: float) -> tuple:
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((h_deg % 360.0) / 360.0, s, v)
    return tuple(int(round(255 * c)) for c in (r, g, b))


def _draw_surface(rng: np.random.Generator, ranges: dict, families: tuple) -> Surface:
    family = families[int(rng.integers(len(families)))]
    h, s, v, contrast, scale = (_uniform_over(rng, ranges[k]) for k in SURFACE_SCALARS)
    return Surface(family=family, color=_hsv_to_rgb(h, s, v), contrast=contrast, scale_m=scale,
                   pattern_seed=int(rng.integers(2 ** 31)), hue_deg=h, saturation=s, value=v)


def draw_look(name: str, seed: int | None, plain_share: float = 0.0) -> Look:
    """The look ``name`` of the episode with ``seed``: :data:`PLAIN` for ``plain``, else drawn
    from :data:`RANGES` on the look's own stream; with ``plain_share`` (randomized only) that
    share of seeds gets :data:`PLAIN`. ``seed`` may be None only for ``plain``."""
    check_looks(name)
    if name == "plain":
        return PLAIN
    if seed is None:
        raise ValueError(f"looks {name!r} are drawn from the episode seed: give one")
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed={seed} must be >= 0")
    rng = np.random.default_rng([seed, LOOKS_STREAM])
    if plain_share > 0 and rng.random() < plain_share:
        return PLAIN
    ranges = RANGES[name]
    families = RANDOMIZED_FAMILIES if name == "randomized" else UNSEEN_FAMILIES
    surfaces = {k: _draw_surface(rng, ranges, families[k]) for k in ("cylinder", "ground", "sky")}
    u = {k: _uniform_over(rng, ranges[k]) for k in ranges if k not in SURFACE_SCALARS}
    shadows = rng.random() < SHADOW_CHANCE[name]
    light = Lighting(azimuth_deg=u["light_azimuth_deg"], elevation_deg=u["light_elevation_deg"],
                     warmth=u["light_warmth"], ambient=u["ambient"], diffuse=u["diffuse"], specular=u["specular"],
                     shadow_strength=u["shadow_strength"] if shadows else 0.0)
    quality = int(u["jpeg_quality"])
    camera = CameraLook(exposure=u["exposure"], gamma=u["gamma"], noise_sigma=u["noise_sigma"],
                        exposure_time_s=u["exposure_time_s"], jpeg_quality=0 if quality > 100 else quality,
                        tilt_deg=u["tilt_deg"], hfov_error_deg=u["hfov_error_deg"], latency_s=u["latency_s"],
                        drop_chance=u["drop_chance"], auto_exposure=name == "unseen")
    return Look(name=name, seed=seed, light=light, camera=camera, **surfaces)


def drawn_scalars(look: Look) -> dict:
    """Every scalar a drawn look took from :data:`RANGES`, by range name (a list for the
    per-surface ones), for the range tests and the record."""
    out = {k: [getattr(getattr(look, s), k) for s in ("cylinder", "ground", "sky")] for k in SURFACE_SCALARS}
    li, cam = look.light, look.camera
    out.update(light_azimuth_deg=[li.azimuth_deg], light_elevation_deg=[li.elevation_deg],
               light_warmth=[li.warmth], ambient=[li.ambient], diffuse=[li.diffuse], specular=[li.specular],
               exposure=[cam.exposure], gamma=[cam.gamma], noise_sigma=[cam.noise_sigma],
               exposure_time_s=[cam.exposure_time_s], tilt_deg=[cam.tilt_deg],
               hfov_error_deg=[cam.hfov_error_deg], latency_s=[cam.latency_s], drop_chance=[cam.drop_chance])
    if li.shadow_strength > 0:
        out["shadow_strength"] = [li.shadow_strength]
    if cam.jpeg_quality:
        out["jpeg_quality"] = [float(cam.jpeg_quality)]
    return out
