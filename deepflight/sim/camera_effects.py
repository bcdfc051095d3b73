"""The camera's own effects in a drawn look (:class:`deepflight.sim.looks.CameraLook`).

Applied to each rendered RGB image, in the order a real camera makes them:

1. motion blur: during the exposure the image sweeps sideways by the yaw rate times the
   exposure time (at 0.8 rad/s and 20 ms, 1.3 of 84 pixels); the forward motion at 1 m/s
   smears far less and is left out;
2. exposure (a gain on linear intensity) and gamma, as one lookup table; with auto exposure
   the frame is first metered and scaled to a mean of :data:`AUTO_EXPOSURE_TARGET` (the gain
   within :data:`AUTO_EXPOSURE_GAINS`), and the look's exposure acts as a bias on top;
3. sensor noise: Gaussian, per pixel and channel (drawn once per episode into a bank of
   :data:`_NOISE_BANK` frames a little larger than the image; each frame adds one of them at
   a random offset: a fresh draw per frame cost 0.55 ms of a 4 ms step at 84 x 84);
4. JPEG compression at the look's quality (an MJPEG USB camera's);
5. latency and drops decide which image is shown: the newest image exposed at least
   ``latency_s`` ago (a camera whose driver stamps frames on arrival, as many USB cameras'
   do, so the stamp does not reveal the delay), and with ``drop_chance`` a frame is lost and
   the one shown before is shown again.

All randomness comes from one generator per episode, seeded from the look's seed on a stream
of its own, advanced once per rendered frame: the env and a lockstep SITL vehicle, which
render the same frames at the same ticks, show the same pixels.
"""
from __future__ import annotations

import collections
import math

import cv2
import numpy as np

from deepflight.sim.looks import CameraLook

EFFECTS_STREAM = 0x100C6  # second word of the effects' seed sequence
AUTO_EXPOSURE_TARGET = 0.42  # mean intensity a metering camera aims at (of full scale)
AUTO_EXPOSURE_GAINS = (0.5, 3.0)  # the gain range its exposure time and analogue gain span
_HISTORY = 16  # frames kept for latency: 0.15 s at the 30 Hz camera stream needs 5
_NOISE_BANK, _NOISE_MARGIN = 8, 16  # noise frames per episode, and the extra pixels each way for offsets


def _tone_lut(gain: float, gamma: float) -> np.ndarray:
    """The exposure-and-gamma lookup table: 8-bit in, ``(gain * x) ** (1 / gamma)`` clipped, 8-bit out."""
    x = np.arange(256, dtype=np.float64) / 255.0
    return np.clip(255.0 * np.clip(gain * x, 0.0, 1.0) ** (1.0 / gamma) + 0.5, 0, 255).astype(np.uint8)


class CameraEffects:
    """One episode's camera effects; :meth:`apply` per rendered frame, in render order."""

    def __init__(self, cam: CameraLook, seed: int, pixel_angle_rad: float):
        self.cam = cam
        self.pixel_angle = pixel_angle_rad
        self.rng = np.random.default_rng([int(seed), EFFECTS_STREAM])
        self._lut = _tone_lut(cam.exposure, cam.gamma)
        self._history: collections.deque = collections.deque(maxlen=_HISTORY)
        self._shown: np.ndarray | None = None
        self._noise: np.ndarray | None = None

    def _blur(self, rgb: np.ndarray, yaw_rate_rad_s: float) -> np.ndarray:
        length = abs(yaw_rate_rad_s) * self.cam.exposure_time_s / self.pixel_angle
        if length < 0.25:
            return rgb
        half = length / 2  # a sweep centred on the frame's pose: a box of ``length`` pixels
        reach = int(math.ceil(half))
        kernel = np.ones(2 * reach + 1, np.float32)
        edge = half - (reach - 1) if reach else 1.0
        kernel[0] = kernel[-1] = min(edge, 1.0)
        kernel = (kernel / kernel.sum())[None, :]
        return cv2.filter2D(rgb, -1, kernel, borderType=cv2.BORDER_REPLICATE)

    def apply(self, rgb: np.ndarray, t_s: float, yaw_rate_rad_s: float) -> np.ndarray:
        """The image the camera delivers at ``t_s`` after exposing ``rgb`` then."""
        cam = self.cam
        img = self._blur(rgb, yaw_rate_rad_s)
        if cam.auto_exposure:
            gain = float(np.clip(AUTO_EXPOSURE_TARGET * 255.0 / max(float(img.mean()), 1.0), *AUTO_EXPOSURE_GAINS))
            img = cv2.LUT(img, _tone_lut(gain * cam.exposure, cam.gamma))
        else:
            img = cv2.LUT(img, self._lut)
        if cam.noise_sigma > 0:
            h, w = img.shape[:2]
            if self._noise is None or self._noise.shape[1:3] != (h + _NOISE_MARGIN, w + _NOISE_MARGIN):
                self._noise = self.rng.standard_normal((_NOISE_BANK, h + _NOISE_MARGIN, w + _NOISE_MARGIN)
                                                       + img.shape[2:], dtype=np.float32) * cam.noise_sigma
            i, dy, dx = self.rng.integers((_NOISE_BANK, _NOISE_MARGIN, _NOISE_MARGIN))
            img = np.clip(img + self._noise[i, dy:dy + h, dx:dx + w], 0, 255).astype(np.uint8)
        if cam.jpeg_quality:  # OpenCV's encoder takes BGR: its luma weights must meet the right channels
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, int(cam.jpeg_quality)])
            if ok:
                img = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        self._history.append((t_s, img))
        dropped = self.rng.random() < cam.drop_chance
        if dropped and self._shown is not None:
            return self._shown
        shown = self._history[0][1]
        for t, frame in self._history:
            if t <= t_s - cam.latency_s + 1e-9:
                shown = frame
        self._shown = shown
        return shown
