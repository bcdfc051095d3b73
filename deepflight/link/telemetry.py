"""What the vehicle says, kept up to date from its messages, in REP-103 axes (ENU world, FLU body).

:class:`Telemetry` listens to a :class:`~.connection.Connection` and keeps the newest
HEARTBEAT (mode, armed), LOCAL_POSITION_NED, ATTITUDE, POSITION_TARGET_LOCAL_NED,
GLOBAL_POSITION_INT and EXTENDED_SYS_STATE; the NED/FRD -> ENU/FLU conversion happens here,
once, with :mod:`.frames`. :attr:`Telemetry.state` is one frozen :class:`VehicleState`.
"""
import math
from typing import NamedTuple

from deepflight.link import frames
from deepflight.link.mav import M
from deepflight.link.modes import Mode


class VehicleState(NamedTuple):
    """What the autopilot last said, in REP-103 axes (ENU world, FLU body)."""

    t_s: float  # the client's clock when the state was read
    autopilot: str  # autopilots.PX4 or autopilots.ARDUPILOT (None before the first heartbeat)
    mode: object  # a modes.Mode, or None for a mode this client does not know
    mode_name: str
    armed: bool
    x_m: float
    y_m: float
    z_m: float  # above home
    forward_m_s: float  # horizontal speed over ground (m/s)
    yaw_rate_rad_s: float  # FLU: > 0 counter-clockwise seen from above
    landed: bool


class Telemetry(object):
    def __init__(self, connection):
        self.connection = connection
        connection.listeners.append(self._handle)
        self._custom_mode = None
        self.armed = False
        self._pos = (0.0, 0.0, 0.0)
        self.position_t_s = None  # when the newest LOCAL_POSITION_NED arrived (None: none yet)
        self._speed = 0.0
        self._yaw_rate = 0.0
        self.yaw_enu_rad = None  # the heading (ENU yaw, rad: 0 east, counter-clockwise) in the newest ATTITUDE
        self.target_yaw_rate_rad_s = None  # FLU yaw rate of the setpoint the autopilot reports in force
        self.relative_alt_m = None  # above home, from GLOBAL_POSITION_INT
        self.home_amsl_m = None
        self.landed = True

    def _handle(self, msg, now):
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._custom_mode = msg.custom_mode
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "LOCAL_POSITION_NED":
            self._pos = frames.ned_to_enu(msg.x, msg.y, msg.z)
            self.position_t_s = now
            self._speed = math.hypot(msg.vx, msg.vy)
        elif kind == "ATTITUDE":
            self._yaw_rate = frames.yaw_rate_frd_to_flu(msg.yawspeed)
            self.yaw_enu_rad = frames.yaw_ned_to_enu(msg.yaw)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.target_yaw_rate_rad_s = (None if msg.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
                                          else frames.yaw_rate_frd_to_flu(msg.yaw_rate))
        elif kind == "GLOBAL_POSITION_INT":
            self.relative_alt_m = msg.relative_alt / 1000.0
            self.home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
        elif kind == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state in (M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_UNDEFINED)

    @property
    def mode(self):
        """The flight mode (a modes.Mode), or None: no heartbeat yet, or a mode this client does not know."""
        autopilot = self.connection.autopilot
        if self._custom_mode is None or autopilot is None:
            return None
        return autopilot.decode(self._custom_mode)

    @property
    def mode_name(self):
        mode = self.mode
        if mode is None:
            return "custom_mode %s" % self._custom_mode
        return self.connection.autopilot.mode_name(mode)

    @property
    def in_command_mode(self):
        """True while the vehicle is in OFFBOARD (PX4) or GUIDED (ArduPilot): it takes our setpoints."""
        return self.mode is Mode.OFFBOARD

    @property
    def state(self):
        x, y, z = self._pos
        autopilot = self.connection.autopilot
        return VehicleState(self.connection.clock.now_s(), autopilot.name if autopilot else None, self.mode,
                            self.mode_name, self.armed, x, y,
                            self.relative_alt_m if self.relative_alt_m is not None else z, self._speed,
                            self._yaw_rate, self.landed)
