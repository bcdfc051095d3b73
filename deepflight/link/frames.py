"""The one conversion between the simulator's frames (REP-103) and MAVLink's (SPEC §3).

The simulator, the policy and every dataclass outside the MAVLink wire use ENU world
axes (x east, y north, z up) and FLU body axes (x forward, y left, z up); yaw is measured
from east, counter-clockwise seen from above. MAVLink uses NED world axes (x north, y
east, z down) and FRD body axes (x forward, y right, z down); yaw is measured from north,
clockwise seen from above. A body yaw rate ω (FLU) is therefore sent as ``-ω`` (FRD).

Geodetic positions use a flat-earth projection around a fixed origin, plenty accurate
for the few hundred metres a forest spans.

Pure functions only, Python 3.6 compatible (the onboard runner imports this module); ``tests/autopilot_bridge/test_frames.py`` has the golden values and
the round-trip properties.
"""
import math
from typing import NamedTuple

from deepflight.common.angles import wrap_pi  # noqa: F401  (vehicle and protocol use it from here)

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius


# -- positions and velocities ----------------------------------------------------------
def enu_to_ned(x: float, y: float, z: float):
    """World vector ENU (east, north, up) -> NED (north, east, down)."""
    return y, x, -z


def ned_to_enu(n: float, e: float, d: float):
    """World vector NED (north, east, down) -> ENU (east, north, up)."""
    return e, n, -d


def flu_to_frd(x: float, y: float, z: float):
    """Body vector FLU (forward, left, up) -> FRD (forward, right, down)."""
    return x, -y, -z


def frd_to_flu(x: float, y: float, z: float):
    """Body vector FRD (forward, right, down) -> FLU (forward, left, up)."""
    return x, -y, -z


# -- angles ----------------------------------------------------------------------------
def yaw_enu_to_ned(yaw_enu: float) -> float:
    """ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise), in [-π, π)."""
    return wrap_pi(math.pi / 2.0 - yaw_enu)


def yaw_ned_to_enu(yaw_ned: float) -> float:
    """NED yaw (from north, clockwise) -> ENU yaw (from east, counter-clockwise), in [-π, π)."""
    return wrap_pi(math.pi / 2.0 - yaw_ned)


def yaw_rate_flu_to_frd(rate_rad_s: float) -> float:
    """Body yaw rate about up (FLU) -> about down (FRD): the sign flips."""
    return -rate_rad_s


def yaw_rate_frd_to_flu(rate_rad_s: float) -> float:
    return -rate_rad_s


def heading_deg(yaw_enu: float) -> float:
    """Compass heading in [0, 360): 0 north, 90 east."""
    h = math.degrees(yaw_enu_to_ned(yaw_enu)) % 360.0
    return 0.0 if h >= 360.0 else h


def attitude_flu_to_frd(roll: float, pitch: float, yaw_enu: float):
    """Euler angles (ENU/FLU, ZYX) -> (roll, pitch, yaw) of the FRD body in NED, radians."""
    return roll, -pitch, yaw_enu_to_ned(yaw_enu)


def rates_flu_to_frd(roll_rate: float, pitch_rate: float, yaw_rate: float):
    return flu_to_frd(roll_rate, pitch_rate, yaw_rate)


def euler_to_quaternion(roll: float, pitch: float, yaw: float):
    """ZYX Euler angles -> quaternion (w, x, y, z), MAVLink's order."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


# -- heading-frame velocities -----------------------------------------------------------
def world_to_heading(vx_enu: float, vy_enu: float, yaw_enu: float):
    """World horizontal velocity (ENU) -> (forward, left) in the heading frame."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return vx_enu * c + vy_enu * s, -vx_enu * s + vy_enu * c


def heading_to_world(forward: float, left: float, yaw_enu: float):
    """(forward, left) in the heading frame -> world horizontal velocity (ENU)."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return forward * c - left * s, forward * s + left * c


# -- geodetic ---------------------------------------------------------------------------
class GeoOrigin(NamedTuple):
    """Where the local frame's origin lies on the earth. Default: PX4 SITL's Zürich field."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0  # AMSL of the ground plane


def ned_to_geodetic(n: float, e: float, d: float, origin: GeoOrigin = GeoOrigin()):
    """Local NED (m) -> (lat_deg, lon_deg, alt_m AMSL), flat-earth projection."""
    lat = origin.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = origin.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg))))
    return lat, lon, origin.alt_m - d


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, origin: GeoOrigin = GeoOrigin()):
    n = math.radians(lat_deg - origin.lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - origin.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg))
    return n, e, origin.alt_m - alt_m
