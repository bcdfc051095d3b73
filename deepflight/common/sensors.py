"""The policy's sensors (SPEC §1 "sensor"): their names, the shape of what each feeds a
policy, and the one encoding of a reading into that observation. One home, imported by the
simulator, the networks, the model files and the onboard runner (Python 3.6, numpy only).

- ``rgb``: the camera, grayscale: ``uint8 (4, 84, 84)`` (:mod:`deepflight.common.observation`).
- ``depth``: metric depth from the camera's pose, in the camera's frame shape, ``uint8 (4, 84,
  84)``: :func:`encode_depth` maps a depth ``z`` in metres to ``255 (1 − z / DEPTH_RANGE_M)``,
  near bright, and an invalid pixel (a hole, beyond the range, the sky) to 0, as far as far
  goes: a depth camera's 0 is "no depth".
- ``laser``: the horizontal scan, ``uint8 (4, 1081)``, the last 4 scans oldest first:
  :func:`encode_scan` maps a range ``d`` to ``255 sqrt(d / LASER_RANGE_M)``, finer near (4.3
  cm a step at 1 m, 12 cm at 10 m) where avoiding is decided; a dropped beam reads the range.

What a sensor delivers, before that encoding, is whole millimetres in ``uint16``, as the real
ones do: a depth camera's 16-bit depth image (a RealSense's Z16 at its default depth unit of
1 mm, 0 = no depth), a scanner's ranges (the UTM-30LX reports mm). The simulator rounds its
readings to mm (:func:`depth_to_mm`, :func:`scan_to_mm`) and encodes them with the same
functions the runner uses on the vehicle's streams (:func:`depth_frame_from_mm`,
:func:`scan_from_mm`), so a stream decodes to exactly the env's observation.
"""
import numpy as np

from deepflight.common.observation import FRAME_SIZE, STACK

SENSORS = ("rgb", "depth", "laser")
DEFAULT_SENSOR = "rgb"
DEPTH_RANGE_M = 10.0  # what the depth frame encodes (the error model's maximum range)
LASER_BEAMS = 1081  # SPEC §1's laser: 270°, 1081 beams, 30 m
LASER_RANGE_M = 30.0
LASER_FOV_DEG = 270.0
MM_PER_M = 1000.0  # the sensors' readings: whole millimetres, uint16
UINT16_MAX = 65535


def frame_shape(sensor):
    """One reading's shape in the observation (the stack adds STACK in front)."""
    check_sensor(sensor)
    return (LASER_BEAMS,) if sensor == "laser" else (FRAME_SIZE, FRAME_SIZE)


def observation_shape(sensor):
    return (STACK,) + frame_shape(sensor)


def check_sensor(sensor):
    if sensor not in SENSORS:
        raise ValueError("sensor %r is not one of %s" % (sensor, ", ".join(SENSORS)))
    return sensor


def encode_depth(z_m):
    """Metric depth (m; NaN, inf or <= 0: invalid) -> the depth frame's uint8."""
    z = np.asarray(z_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0) & (z <= DEPTH_RANGE_M)
        q = np.rint(255.0 * (1.0 - np.where(valid, z, DEPTH_RANGE_M) / DEPTH_RANGE_M))
    return np.where(valid, np.clip(q, 1, 255), 0).astype(np.uint8)


def decode_depth(q):
    """The depth frame's uint8 -> metres (NaN where invalid)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q > 0, DEPTH_RANGE_M * (1.0 - q / 255.0), np.nan)


def encode_scan(ranges_m):
    """Laser ranges (m) -> the scan's uint8 (beyond the range or not finite: the range)."""
    d = np.asarray(ranges_m, dtype=np.float64)
    d = np.where(np.isfinite(d), np.clip(d, 0.0, LASER_RANGE_M), LASER_RANGE_M)
    return np.rint(255.0 * np.sqrt(d / LASER_RANGE_M)).astype(np.uint8)


def depth_to_mm(z_m):
    """Metric depth (m; NaN, inf or <= 0: invalid) -> uint16 mm, 0 = no depth (beyond 65.535 m too)."""
    z = np.asarray(z_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        mm = np.rint(np.where(np.isfinite(z), z, 0.0) * MM_PER_M)
        mm = np.where((mm > 0) & (mm <= UINT16_MAX), mm, 0)
    return mm.astype(np.uint16)


def depth_frame_from_mm(depth_mm):
    """A depth image (uint16 mm, 0 = no depth, any size) -> the policy's uint8 (84, 84) depth
    frame: a larger image is sampled to 84 x 84 by nearest neighbour (OpenCV's INTER_NEAREST:
    averaging would invent depths between an edge's two sides, and 0 with them)."""
    mm = np.asarray(depth_mm)
    if mm.dtype != np.uint16 or mm.ndim != 2:
        raise ValueError("a depth image is uint16 (H, W) mm, got %s %s" % (mm.dtype, mm.shape))
    if mm.shape != (FRAME_SIZE, FRAME_SIZE):
        import cv2

        mm = cv2.resize(mm, (FRAME_SIZE, FRAME_SIZE), interpolation=cv2.INTER_NEAREST)
    z = mm.astype(np.float64) / MM_PER_M
    return encode_depth(np.where(mm > 0, z, np.nan))


def scan_to_mm(ranges_m):
    """Laser ranges (m) -> uint16 mm (not finite: the range; clipped to [0, 65535])."""
    d = np.asarray(ranges_m, dtype=np.float64)
    d = np.where(np.isfinite(d), d, LASER_RANGE_M)
    return np.clip(np.rint(d * MM_PER_M), 0, UINT16_MAX).astype(np.uint16)


def scan_from_mm(ranges_mm):
    """A scan (uint16 mm, LASER_BEAMS beams, first on the right) -> the policy's uint8 scan."""
    mm = np.asarray(ranges_mm)
    if mm.dtype != np.uint16 or mm.shape not in ((LASER_BEAMS,), (1, LASER_BEAMS)):
        raise ValueError("a scan is uint16 (%d,) mm, got %s %s" % (LASER_BEAMS, mm.dtype, mm.shape))
    return encode_scan(mm.reshape(LASER_BEAMS).astype(np.float64) / MM_PER_M)


def decode_scan(q):
    q = np.asarray(q, dtype=np.float64) / 255.0
    return LASER_RANGE_M * q * q
