"""What the simulated autopilot's parts pass each other, as PX4's modules pass uORB topics.

:class:`Setpoint` goes from the wire (``protocol/setpoints.py``) to the navigator, which
tracks it in OFFBOARD / GUIDED; :class:`Status` goes from the commander and the navigator to
the telemetry (``protocol/streams.py``). The envelope below is here because both sides hold
the vehicle to it: the commander refuses a command outside it, the navigator clamps a setpoint
into it; a second copy of a limit is where the two would drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass

from deepflight.autopilot_bridge.mav_enums import Landed
from deepflight.link.modes import Mode

MAX_ALT_M = 50.0  # above the ground plane: the highest takeoff, reposition or setpoint
MAX_RANGE_M = 10000.0  # from home: the farthest reposition or position setpoint
TOUCHDOWN_M = 0.05  # above resting height: on the ground (landed state and touchdown)


@dataclass(frozen=True)
class Setpoint:
    """One offboard / guided setpoint, already in the simulator's frames.

    ``frame`` "world": ``velocity`` is (east, north) m/s; "heading": (forward, left) m/s
    in the heading frame (yaw only, as PX4's and ArduPilot's body frames are). ``position``
    is world (x, y) m; ``altitude_m`` above the ground plane; ``climb_m_s`` > 0 climbs;
    ``yaw_enu`` absolute; ``yaw_rate_rad_s`` FLU (> 0 counter-clockwise seen from above).
    A field left None is not controlled by this setpoint.
    """

    t_s: float
    frame: str = "heading"
    velocity: tuple | None = None
    position: tuple | None = None
    climb_m_s: float | None = None
    altitude_m: float | None = None
    yaw_enu: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class Status:
    """What telemetry reports about the autopilot."""

    armed: bool
    mode: Mode
    landed: Landed
    home: tuple  # (x, y, z, yaw) ENU
    setpoint: Setpoint | None
    offboard_live: bool
    crashed: bool

