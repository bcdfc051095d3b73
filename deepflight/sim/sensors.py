"""What the ``depth`` and ``laser`` sensors read (SPEC §1 "sensor"): the true geometry with
the errors of a real sensor, drawn from the episode's own stream.

The laser is a Hokuyo UTM-30LX: SPEC §1's laser (270°, 1081 beams, 30 m) is that scanner's
field of view, resolution and range. Its datasheet (Hokuyo UTM-30LX specification, "Accuracy")
gives ±30 mm from 0.1 to 10 m and ±50 mm from 10 to 30 m; taken here as the standard deviation
of a Gaussian range error. It reports no return for some beams (dark or glancing surfaces): a
beam drops out with ``dropout`` probability (our figure, 1 %: the datasheet gives none) and
reads the maximum range, as a driver's "no echo" does.

The depth camera is an Intel RealSense D435 in the manner of a stereo camera: its RMS depth
error grows with the square of the range, ``σ(z) = z² · s / (f · B)`` (Intel, "Tuning depth
cameras for best performance", Grunnet-Jepsen et al., the depth RMS error formula), with the
D435's baseline B = 50 mm, its focal length at 848 × 480 (87° horizontal: f = 424 / tan 43.5° =
446.8 px) and a sub-pixel matching error s = 0.08 px (that paper's typical figure); its range
is 0.3 to 10 m (datasheet: minimum depth distance at full resolution about 0.28 m; the far end
is ours: at 10 m σ is 36 cm). Stereo loses depth where the two views disagree: at a depth edge
(a jump of more than ``edge_jump_m`` between neighbouring pixels) a pixel becomes a hole with
``edge_hole_prob``, and a surface narrower than ``thin_px`` pixels in its row is lost whole.

``randomized`` and ``unseen`` looks perturb the error models as they perturb the pixels
(:func:`perturbed`): ``randomized`` scales the noise by 0.5–2 and the holes and dropouts by
0.5–3; ``unseen`` by 2–3 and 3–5, ranges that training never draws.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from deepflight.common.sensors import (DEPTH_RANGE_M, depth_frame_from_mm, depth_to_mm, scan_from_mm,
                                       scan_to_mm)

_SENSOR_STREAM = 0x5E45  # the episode seed's stream for the error models' draws and noise


@dataclass(frozen=True)
class LaserModel:
    sigma_near_m: float = 0.03  # UTM-30LX: ±30 mm, 0.1-10 m
    sigma_far_m: float = 0.05  # ±50 mm, 10-30 m
    near_limit_m: float = 10.0
    dropout: float = 0.01
    min_range_m: float = 0.1  # below: no echo

    def read(self, ranges: np.ndarray, rng: np.random.Generator, range_m: float) -> np.ndarray:
        """The scan a driver delivers, in metres."""
        d = np.asarray(ranges, dtype=np.float64)
        sigma = np.where(d <= self.near_limit_m, self.sigma_near_m, self.sigma_far_m)
        out = d + rng.standard_normal(d.shape) * sigma
        lost = (rng.random(d.shape) < self.dropout) | (d < self.min_range_m) | (d >= range_m)
        return np.where(lost, range_m, np.clip(out, 0.0, range_m))


@dataclass(frozen=True)
class DepthModel:
    min_range_m: float = 0.3
    max_range_m: float = DEPTH_RANGE_M
    baseline_m: float = 0.050
    focal_px: float = 446.8
    subpixel_px: float = 0.08
    edge_jump_m: float = 0.5
    edge_hole_prob: float = 0.5
    thin_px: int = 2

    def sigma_m(self, z: np.ndarray) -> np.ndarray:
        return z * z * self.subpixel_px / (self.focal_px * self.baseline_m)

    def read(self, z_true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Depth in metres with the camera's errors, NaN where it gives none."""
        z = np.asarray(z_true, dtype=np.float64)
        valid = np.isfinite(z) & (z >= self.min_range_m) & (z <= self.max_range_m)
        zf = np.where(valid, z, 0.0)
        noisy = zf + rng.standard_normal(z.shape) * self.sigma_m(zf)
        # depth edges: a neighbour (left/right/up/down) more than edge_jump_m away, or invalid
        zc = np.where(valid, z, np.inf)
        edge = np.zeros(z.shape, bool)
        for axis in (0, 1):
            with np.errstate(invalid="ignore"):  # inf - inf: both sides without depth, no edge
                d = np.diff(zc, axis=axis)
            jump = np.abs(d) > self.edge_jump_m  # an edge, or one side without depth (sky, range)
            if axis == 0:
                edge[1:, :] |= jump
                edge[:-1, :] |= jump
            else:
                edge[:, 1:] |= jump
                edge[:, :-1] |= jump
        holes = edge & (rng.random(z.shape) < self.edge_hole_prob)
        holes |= _thin(zc, self.edge_jump_m, self.thin_px)
        return np.where(valid & ~holes & (noisy > 0), noisy, np.nan)


def _thin(z: np.ndarray, jump_m: float, thin_px: int) -> np.ndarray:
    """Pixels of runs (along each row) no wider than ``thin_px`` that stand nearer than both
    neighbours by more than ``jump_m``: stereo matching windows lose them."""
    out = np.zeros(z.shape, bool)
    if thin_px <= 0:
        return out
    w = z.shape[1]
    for width in range(1, thin_px + 1):
        if width + 2 > w:
            break
        left, right = z[:, : w - width - 1], z[:, width + 1:]
        mid = np.stack([z[:, k: w - width - 1 + k] for k in range(1, width + 1)])
        far = mid.max(axis=0)
        with np.errstate(invalid="ignore"):
            near = (left - far > jump_m) & (right - far > jump_m)
        for k in range(1, width + 1):
            out[:, k: w - width - 1 + k] |= near
    return out


def perturbed(model, looks: str, seed: int):
    """``model`` as a look perturbs it (plain: unchanged), drawn from the episode's seed."""
    if looks == "plain":
        return model
    rng = np.random.default_rng([seed, _SENSOR_STREAM, 1])
    noise_lo, noise_hi, loss_lo, loss_hi = (0.5, 2.0, 0.5, 3.0) if looks == "randomized" else (2.0, 3.0, 3.0, 5.0)
    noise, loss = rng.uniform(noise_lo, noise_hi), rng.uniform(loss_lo, loss_hi)
    if isinstance(model, LaserModel):
        return replace(model, sigma_near_m=model.sigma_near_m * noise, sigma_far_m=model.sigma_far_m * noise,
                       dropout=min(1.0, model.dropout * loss))
    return replace(model, subpixel_px=model.subpixel_px * noise, edge_hole_prob=min(1.0, model.edge_hole_prob * loss))


def noise_rng(seed) -> np.random.Generator:
    """The stream an episode's sensor noise is drawn from."""
    return np.random.default_rng([int(seed), _SENSOR_STREAM, 2])


def laser_mm(model: LaserModel, ranges: np.ndarray, rng, range_m: float) -> np.ndarray:
    """The scan as the scanner delivers it: uint16 mm per beam (what ``sitl`` streams)."""
    return scan_to_mm(model.read(ranges, rng, range_m))


def laser_frame(model: LaserModel, ranges: np.ndarray, rng, range_m: float) -> np.ndarray:
    return scan_from_mm(laser_mm(model, ranges, rng, range_m))


def depth_mm(model: DepthModel, z_true: np.ndarray, rng) -> np.ndarray:
    """The depth image as the camera delivers it, at the render's size: uint16 mm, 0 = no depth."""
    return depth_to_mm(model.read(z_true, rng))


def depth_frame(model: DepthModel, z_true: np.ndarray, rng) -> np.ndarray:
    return depth_frame_from_mm(depth_mm(model, z_true, rng))


def model_for(sensor: str, looks: str, seed: int):
    base = {"depth": DepthModel(), "laser": LaserModel()}[sensor]
    return perturbed(base, looks, seed)
