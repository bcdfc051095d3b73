"""OBSTACLE_DISTANCE from the ``laser`` sensor's scan, as PX4 streams it
(``src/modules/mavlink/streams/OBSTACLE_DISTANCE.hpp``, from its ``obstacle_distance_fused``
topic) and as companion lidar drivers send it for PX4's collision prevention and
ArduPilot's proximity library.

The message carries at most 72 sectors; the scan has 1081 beams (a quarter degree each), so
each sector holds the nearest range of the beams it covers: 72 sectors of 5° around the
vehicle (PX4's own obstacle map: 72 bins of 5°), body frame FRD (``MAV_FRAME_BODY_FRD``,
sector 0 ahead, clockwise, ``angle_offset`` 0), centimetres. A sector the 270° scan does not
cover (behind) is ``UINT16_MAX`` (unknown); one whose beams all reach the range without an
echo is ``max_distance + 1`` (no obstacle). The minimum over a sector keeps what collision
prevention needs (how near the nearest thing is, by direction) and drops what a policy reads
(the shape of the scan): the policy's scan travels whole on the scan stream
(:mod:`deepflight.link.camera_stream`, SCAN16).
"""
from __future__ import annotations

import numpy as np

from deepflight.autopilot_bridge.protocol.wire import M

SECTORS = 72  # OBSTACLE_DISTANCE.distances[72]
SECTOR_DEG = 360.0 / SECTORS
MIN_DISTANCE_CM = 10  # the UTM-30LX's 0.1 m (deepflight.sim.sensors.LaserModel.min_range_m)
UNKNOWN = 65535


def sector_of_beams(beam_angles_flu_rad: np.ndarray) -> np.ndarray:
    """Each beam's sector: FLU angle (> 0 left) -> FRD degrees clockwise from ahead, centred bins."""
    frd_deg = np.mod(-np.degrees(beam_angles_flu_rad), 360.0)
    return (np.floor((frd_deg + SECTOR_DEG / 2) / SECTOR_DEG).astype(np.int64)) % SECTORS


def sector_distances_cm(ranges_mm: np.ndarray, sectors: np.ndarray, range_m: float) -> list:
    """The 72 distances (cm) of a scan (uint16 mm per beam, beams' ``sectors``)."""
    max_cm = int(round(range_m * 100))
    out = np.full(SECTORS, UNKNOWN, np.int64)
    cm = np.rint(np.asarray(ranges_mm, np.float64) / 10.0).astype(np.int64)
    cm = np.where(cm >= max_cm, max_cm + 1, cm)  # no echo within the range: no obstacle
    covered = np.zeros(SECTORS, bool)
    covered[sectors] = True
    nearest = np.full(SECTORS, max_cm + 1, np.int64)
    np.minimum.at(nearest, sectors, cm)
    out[covered] = nearest[covered]
    return [int(v) for v in out]


def obstacle_distance(enc, time_us: int, ranges_mm: np.ndarray, sectors: np.ndarray, range_m: float):
    """The OBSTACLE_DISTANCE message of one scan captured at ``time_us`` (boot time)."""
    return enc.obstacle_distance_encode(int(time_us), M.MAV_DISTANCE_SENSOR_LASER,
                                        sector_distances_cm(ranges_mm, sectors, range_m), int(SECTOR_DEG),
                                        MIN_DISTANCE_CM, int(round(range_m * 100)), SECTOR_DEG, 0.0,
                                        M.MAV_FRAME_BODY_FRD)
