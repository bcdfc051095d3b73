"""Textures of the looks (:mod:`deepflight.sim.looks`): periodic patterns in metres, sampled per pixel.

A texture is a tile of RGB texels covering ``period_m`` (u, v) metres of a surface, periodic
in both axes, so any surface coordinate samples it (``u mod period``). Sampling picks a level
of a small mip pyramid by the pixel's footprint on the surface, so a fine pattern seen from
30 m averages to its colour instead of shimmering from frame to frame (a camera's lens and
pixel area do the same).

Families (their names are :data:`deepflight.sim.looks.RANDOMIZED_FAMILIES` and
``UNSEEN_FAMILIES``): ``flat``; ``noise`` (band-limited Gaussian noise, made periodic in the
Fourier domain); ``bark`` (the same, stretched along the trunk: vertical grooves); ``checker``;
``gradient`` (a ramp along v, periodic as a triangle wave); ``clouds`` (coarse noise);
``cells`` (Voronoi cells with dark seams); ``waves`` (two crossed sinusoids); ``bands``
(horizontal bands); ``photo:NAME``, a photograph that scikit-image ships (``grass``,
``brick``, ``gravel``: 512 × 512 grey images in ``skimage.data``, no download).
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

TEXELS_PER_M = 32.0  # a texel is 3 cm on a surface; the camera's pixel is 12.5 cm at 10 m
_MAX_TEXELS = 512


@functools.lru_cache(maxsize=None)
def _photo(name: str) -> np.ndarray:
    """A photograph scikit-image ships, as float32 in [-1, 1] around its mean (std 1/2.5)."""
    try:
        import skimage.data
    except ImportError as e:  # a dependency of deepflight: a broken install
        raise RuntimeError(f"the photo texture {name!r} needs scikit-image ({e})") from None
    img = getattr(skimage.data, name)().astype(np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    img = (img - img.mean()) / (2.5 * img.std() + 1e-6)
    return np.clip(img, -1.0, 1.0)


def _spectral_noise(rng, shape, cycles_v: float, cycles_u: float) -> np.ndarray:
    """Gaussian noise periodic on the tile, with features about 1/cycles of the tile long."""
    h, w = shape
    fv = np.fft.fftfreq(h)[:, None] * h / max(cycles_v, 0.5)
    fu = np.fft.fftfreq(w)[None, :] * w / max(cycles_u, 0.5)
    gain = np.exp(-(fv ** 2 + fu ** 2))
    spec = np.fft.fft2(rng.standard_normal(shape)) * gain
    n = np.real(np.fft.ifft2(spec))
    return n / (2.5 * n.std() + 1e-9)


def pattern(family: str, shape: tuple, period_m: tuple, scale_m: float, seed: int) -> np.ndarray:
    """The zero-mean modulation of ``family`` on a tile of ``shape`` texels that covers
    ``period_m`` (v, u) metres, with features ``scale_m`` across: float32 in [-1, 1]."""
    h, w = shape
    rng = np.random.default_rng(seed)
    cv, cu = max(1, round(period_m[0] / scale_m)), max(1, round(period_m[1] / scale_m))  # whole periods
    v = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / h
    u = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / w
    if family == "flat":
        out = np.zeros(shape, np.float32)
    elif family == "noise":
        out = _spectral_noise(rng, shape, 2 * cv, 2 * cu) + 0.5 * _spectral_noise(rng, shape, 6 * cv, 6 * cu)
    elif family == "bark":
        out = _spectral_noise(rng, shape, 0.5 * cv, 4 * cu) + 0.3 * _spectral_noise(rng, shape, 4 * cv, 12 * cu)
        out = np.sign(out) * np.abs(out) ** 0.7
    elif family == "clouds":
        out = _spectral_noise(rng, shape, 1.5 * cv, 1.5 * cu)
    elif family == "checker":
        out = np.sign(np.sin(2 * np.pi * cv * v + 1e-3) * np.sin(2 * np.pi * cu * u + 1e-3)) * np.ones(shape)
    elif family == "gradient":
        out = (1 - 4 * np.abs(((v * cv) % 1.0) - 0.5)) * np.ones(shape)
    elif family == "waves":
        a, b = rng.integers(1, 4, 2)
        out = 0.5 * (np.sin(2 * np.pi * (cv * v * a + cu * u)) + np.sin(2 * np.pi * (cv * v - cu * u * b)))
    elif family == "bands":
        out = np.sign(np.sin(2 * np.pi * cv * v)) * np.ones(shape)
    elif family == "cells":
        n = cv * cu
        pts = rng.random((n, 2)).astype(np.float32)
        dv = np.abs(v[..., None] - pts[:, 0])
        du = np.abs(u[..., None] - pts[:, 1])
        d = np.hypot(np.minimum(dv, 1 - dv) * period_m[0], np.minimum(du, 1 - du) * period_m[1])
        order = np.argsort(d, axis=-1)
        nearest = order[..., 0]
        d_sorted = np.take_along_axis(d, order[..., :2], axis=-1)
        shade = rng.uniform(-0.8, 0.8, n).astype(np.float32)[nearest]
        seam = np.clip((d_sorted[..., 1] - d_sorted[..., 0]) / (0.08 * scale_m), 0, 1)
        out = shade * seam - (1 - seam)
    elif family.startswith("photo:"):
        img = _photo(family.split(":", 1)[1])
        # one photograph per feature period: the tile holds cv x cu copies of it
        tile = cv2.resize(img, (max(1, w // cu), max(1, h // cv)), interpolation=cv2.INTER_AREA)
        out = np.tile(tile, (cv + 1, cu + 1))[:h, :w]
    else:
        raise ValueError(f"unknown texture family {family!r}")
    return np.clip(out, -1.0, 1.0).astype(np.float32)


class Texture:
    """An RGB tile periodic over ``period_m`` = (v, u) metres, with mip levels.

    The levels are kept at the tile's full size (each a pyrDown chain blown back up), stacked
    into one uint8 atlas, so a frame's lookups are one gather whatever level each pixel needs.
    """

    def __init__(self, rgb: np.ndarray, period_m: tuple):
        self.period_m = (float(period_m[0]), float(period_m[1]))
        h, w = rgb.shape[:2]
        level = np.ascontiguousarray(rgb, dtype=np.float32)
        levels = [level]
        while min(level.shape[:2]) > 4 and len(levels) < 6:
            level = cv2.pyrDown(level, borderType=cv2.BORDER_WRAP)
            levels.append(cv2.resize(level, (w, h), interpolation=cv2.INTER_LINEAR))
        self.mean = rgb.reshape(-1, 3).mean(axis=0).astype(np.float32)
        levels.append(np.broadcast_to(self.mean, (h, w, 3)))
        self.atlas = np.clip(np.stack(levels) + 0.5, 0, 255).astype(np.uint8)
        self._flat = self.atlas.reshape(-1, 3)  # one row per texel of every level: np.take gathers fastest
        self.texel_m = self.period_m[0] / h
        self._hw = (h, w)
        # level k serves footprints from 2^(k - 1/2) texels up to 2^(k + 1/2) (rounded log2)
        self._level_edges = self.texel_m * 2.0 ** (np.arange(len(self.atlas) - 1) + 0.5)

    @classmethod
    def of(cls, family: str, color, contrast: float, scale_m: float, seed: int, period_m: tuple) -> "Texture":
        h = int(min(_MAX_TEXELS, max(8, round(period_m[0] * TEXELS_PER_M))))
        w = int(min(_MAX_TEXELS, max(8, round(period_m[1] * TEXELS_PER_M))))
        mod = pattern(family, (h, w), period_m, scale_m, seed)
        rgb = np.asarray(color, np.float32)[None, None, :] * (1.0 + contrast * mod[..., None])
        return cls(np.clip(rgb, 0.0, 255.0), period_m)

    def sample(self, v_m: np.ndarray, u_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """RGB uint8 (N, 3) at surface coordinates (metres), at the mip level of each footprint."""
        h, w = self._hw
        level = np.searchsorted(self._level_edges, footprint_m)
        iv = (v_m * (h / self.period_m[0])).astype(np.intp) % h
        iu = (u_m * (w / self.period_m[1])).astype(np.intp) % w
        return np.take(self._flat, (level * h + iv) * w + iu, axis=0)
