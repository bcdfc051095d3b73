"""The vehicle's telemetry: one function per message, registered in :data:`STREAMS`, and their schedule.

As PX4's ``mavlink/streams/``: a new telemetry message is one new ``@stream`` function
here, and nothing else. Each function gets a :class:`Snapshot` of the vehicle now and
returns the encoded message. ``default_hz`` None: sent only on request (REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES), never streamed. :class:`StreamSchedule` sends the streams
at their rates in simulated time, which SET_MESSAGE_INTERVAL changes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

from deepflight.link import frames
from deepflight.link.modes import Mode
from deepflight.autopilot_bridge.protocol.setpoints import IGN_PX, IGN_PY, IGN_PZ, IGN_VX, IGN_VY, IGN_VZ, \
    IGN_YAW, IGN_YAW_RATE
from deepflight.autopilot_bridge.protocol.wire import M, i16
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_WARNING, Result

MAX_RATE_HZ = 250.0
MAX_HEARTBEAT_INTERVAL_S = 1.0  # HEARTBEAT may be sped up, never slowed below 1 Hz
EPS_S = 1e-9

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
UID_BASE = 0xDEEF11647  # AUTOPILOT_VERSION.uid: this plus the system id
CELL_MV = 4050  # BATTERY_STATUS: four cells, full
NO_CELL = 65535
GPS_EPH_CM, GPS_EPV_CM, GPS_SATELLITES = 80, 120, 12
COG_UNKNOWN = 65535
COG_MIN_SPEED_M_S = 0.1  # slower: no course over ground
ARMED_THROTTLE_PCT = 50  # VFR_HUD.throttle while armed
SYS_STATUS_LOAD, BATTERY_MV, BATTERY_CA_ARMED, BATTERY_PCT = 250, 16200, 1200, 100


@dataclass(frozen=True)
class Stream:
    name: str
    encode: object  # (Snapshot) -> MAVLink message
    default_hz: float | None


STREAMS: dict = {}  # message id -> Stream


def stream(mid: int, default_hz: float | None):
    """Register the decorated function as the encoder of message ``mid``."""
    def register(fn):
        STREAMS[mid] = Stream(fn.__name__, fn, default_hz)
        return fn
    return register


class Snapshot:
    """The vehicle now, as the streams need it: the last tick's state, the autopilot's status,
    and the NED and geodetic views of it (computed once, when a stream asks)."""

    def __init__(self, proto):
        self.proto = proto
        self.enc = proto.enc
        self.s = proto.state
        self.st = proto.ap.status()
        self.personality = proto.personality
        self.t_ms = proto.boot_ms()

    @cached_property
    def ned(self):
        return frames.enu_to_ned(self.s.x, self.s.y, self.s.z)

    @cached_property
    def vned(self):
        return frames.enu_to_ned(self.s.vx, self.s.vy, self.s.vz)

    @cached_property
    def geodetic(self):
        """(lat deg, lon deg, alt m AMSL)."""
        return frames.ned_to_geodetic(*self.ned, self.proto.origin)


# -- the streams, one function per message ------------------------------------------------
@stream(M.MAVLINK_MSG_ID_HEARTBEAT, 1.0)
def heartbeat(v: Snapshot):
    st, pers = v.st, v.personality
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
    base |= pers.heartbeat_base_mode(st.mode)
    status = M.MAV_STATE_CRITICAL if st.crashed else (M.MAV_STATE_ACTIVE if st.armed else M.MAV_STATE_STANDBY)
    return v.enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, pers.MAV_AUTOPILOT, base, pers.encode_mode(st.mode), status,
                                  3)


@stream(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, None)
def autopilot_version(v: Snapshot):
    pers = v.personality
    return v.enc.autopilot_version_encode(CAPABILITIES | pers.PARAM_ENCODE_CAPABILITY, pers.FLIGHT_SW_VERSION, 0, 0,
                                          0, [0] * 8, [0] * 8, [0] * 8, 0, 0, UID_BASE + v.proto.sysid)


@stream(M.MAVLINK_MSG_ID_SYS_STATUS, 1.0)
def sys_status(v: Snapshot):
    """GPS and pre-arm bits set when healthy (SPEC §4); the geofence bits as the personality sets them."""
    st = v.st
    f_present, f_enabled, f_health = v.personality.fence_bits(v.proto.ap.p)
    health = SENSORS | f_health | (0 if st.crashed else M.MAV_SYS_STATUS_PREARM_CHECK)
    return v.enc.sys_status_encode(SENSORS | f_present | M.MAV_SYS_STATUS_PREARM_CHECK, SENSORS | f_enabled,
                                   health, SYS_STATUS_LOAD, BATTERY_MV, 0 if not st.armed else BATTERY_CA_ARMED,
                                   BATTERY_PCT, 0, 0, 0, 0, 0, 0)


@stream(M.MAVLINK_MSG_ID_ATTITUDE, 50.0)
def attitude(v: Snapshot):
    """The airframe's attitude: the body's (level) plus the tilt of its thrust vector."""
    s = v.s
    r, pch, y = frames.attitude_flu_to_frd(s.roll + s.tilt_roll, s.pitch + s.tilt_pitch, s.yaw)
    rr, pr, yr = frames.rates_flu_to_frd(s.roll_rate, s.pitch_rate, s.yaw_rate)
    return v.enc.attitude_encode(v.t_ms, r, pch, y, rr, pr, yr)


@stream(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0)
def attitude_quaternion(v: Snapshot):
    s = v.s
    q = frames.euler_to_quaternion(*frames.attitude_flu_to_frd(s.roll + s.tilt_roll, s.pitch + s.tilt_pitch, s.yaw))
    rr, pr, yr = frames.rates_flu_to_frd(s.roll_rate, s.pitch_rate, s.yaw_rate)
    return v.enc.attitude_quaternion_encode(v.t_ms, q[0], q[1], q[2], q[3], rr, pr, yr, [0, 0, 0, 0])


@stream(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0)
def local_position_ned(v: Snapshot):
    ned, vned = v.ned, v.vned
    return v.enc.local_position_ned_encode(v.t_ms, ned[0], ned[1], ned[2], vned[0], vned[1], vned[2])


@stream(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 30.0)
def global_position_int(v: Snapshot):
    ned, vned = v.ned, v.vned
    lat, lon, alt = v.geodetic
    hdg = int(round(frames.heading_deg(v.s.yaw) * 100)) % 36000
    return v.enc.global_position_int_encode(v.t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                            int(round(alt * 1000)), int(round(-ned[2] * 1000)),
                                            i16(vned[0] * 100), i16(vned[1] * 100), i16(vned[2] * 100), hdg)


@stream(M.MAVLINK_MSG_ID_GPS_RAW_INT, 5.0)
def gps_raw_int(v: Snapshot):
    vned = v.vned
    lat, lon, alt = v.geodetic
    gs = math.hypot(vned[0], vned[1])
    cog = int(round(math.degrees(math.atan2(vned[1], vned[0])) % 360 * 100)) % 36000 \
        if gs > COG_MIN_SPEED_M_S else COG_UNKNOWN
    return v.enc.gps_raw_int_encode(v.proto.boot_us(), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                    int(round(lon * 1e7)), int(round(alt * 1000)), GPS_EPH_CM, GPS_EPV_CM,
                                    min(int(gs * 100), 65534), cog, GPS_SATELLITES)


@stream(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0)
def extended_sys_state(v: Snapshot):
    return v.enc.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(v.st.landed))


@stream(M.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0)
def battery_status(v: Snapshot):
    return v.enc.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                       [CELL_MV] * 4 + [NO_CELL] * 6, -1, -1, -1, BATTERY_PCT)


@stream(M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0)
def mission_current(v: Snapshot):
    """The mission item flown next, of how many, the mission's state and whether the vehicle
    is in its mission mode (PX4 sends it at 1 Hz as well). A mission begun and left for
    another mode is PAUSED: entering the mission mode again goes on from the current item."""
    plan, mode = v.proto.ap.plan, v.proto.ap.mode
    n = len(plan.mission)
    state = plan.state if n else M.MISSION_STATE_NO_MISSION
    if state == M.MISSION_STATE_ACTIVE and mode is not Mode.MISSION:
        state = M.MISSION_STATE_PAUSED
    return v.enc.mission_current_encode(plan.current_seq, n, state, int(mode is Mode.MISSION))


@stream(M.MAVLINK_MSG_ID_HOME_POSITION, 0.5)
def home_position(v: Snapshot):
    home = v.st.home
    hn, he, _ = frames.enu_to_ned(home[0], home[1], 0.0)
    hlat, hlon, halt = frames.ned_to_geodetic(hn, he, 0.0, v.proto.origin)
    q = frames.euler_to_quaternion(0.0, 0.0, frames.yaw_enu_to_ned(home[3]))
    return v.enc.home_position_encode(int(round(hlat * 1e7)), int(round(hlon * 1e7)), int(round(halt * 1000)),
                                      hn, he, 0.0, list(q), 0.0, 0.0, 0.0, v.proto.boot_us())


@stream(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 10.0)
def position_target_local_ned(v: Snapshot):
    """The setpoint in force, in the frame it was given in (body: FRD, world: NED)."""
    sp = v.st.setpoint
    mask = 0xFFF  # everything ignored unless set below
    x = y = z = vx = vy = vz = yaw = rate = 0.0
    frame = M.MAV_FRAME_LOCAL_NED
    if sp is not None:
        frame = M.MAV_FRAME_BODY_NED if sp.frame == "heading" else M.MAV_FRAME_LOCAL_NED
        if sp.position is not None:
            x, y, _ = frames.enu_to_ned(sp.position[0], sp.position[1], 0.0)
            mask &= ~(IGN_PX | IGN_PY)
        if sp.altitude_m is not None:
            z = -sp.altitude_m
            mask &= ~IGN_PZ
        if sp.velocity is not None:
            if sp.frame == "heading":
                vx, vy, _ = frames.flu_to_frd(sp.velocity[0], sp.velocity[1], 0.0)
            else:
                vx, vy, _ = frames.enu_to_ned(sp.velocity[0], sp.velocity[1], 0.0)
            mask &= ~(IGN_VX | IGN_VY)
        if sp.climb_m_s is not None:
            vz = -sp.climb_m_s
            mask &= ~IGN_VZ
        if sp.yaw_rate_rad_s is not None:
            rate = frames.yaw_rate_flu_to_frd(sp.yaw_rate_rad_s)
            mask &= ~IGN_YAW_RATE
        if sp.yaw_enu is not None:
            yaw = frames.yaw_enu_to_ned(sp.yaw_enu)
            mask &= ~IGN_YAW
    return v.enc.position_target_local_ned_encode(v.t_ms, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, rate)


@stream(M.MAVLINK_MSG_ID_VFR_HUD, 4.0)
def vfr_hud(v: Snapshot):
    vned = v.vned
    gs = math.hypot(vned[0], vned[1])
    return v.enc.vfr_hud_encode(gs, gs, int(frames.heading_deg(v.s.yaw)), ARMED_THROTTLE_PCT if v.st.armed else 0,
                                v.geodetic[2], -vned[2])


DEFAULT_RATES_HZ = {mid: st.default_hz for mid, st in STREAMS.items() if st.default_hz is not None}


# -- the schedule ----------------------------------------------------------------------------
class StreamSchedule:
    """When each stream is due, in simulated time; SET_MESSAGE_INTERVAL changes the intervals."""

    def __init__(self, proto):
        self.proto = proto
        self.intervals_s = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_due = {mid: 0.0 for mid in self.intervals_s}

    def sends(self, mid: int) -> bool:
        """Whether the vehicle has message ``mid`` at all (streamed or on request)."""
        return mid in STREAMS

    def message(self, mid: int):
        return STREAMS[mid].encode(Snapshot(self.proto))

    def send_due(self, now: float) -> None:
        due = self._next_due
        snapshot = None  # one per tick, for every stream due in it (the same state for each)
        for mid, t_due in due.items():
            if now + EPS_S >= t_due:
                iv = self.intervals_s[mid]
                if math.isinf(iv):
                    due[mid] = math.inf
                    continue
                snapshot = snapshot or Snapshot(self.proto)
                self.proto.broadcast(STREAMS[mid].encode(snapshot))
                # Stay on the grid, but never try to catch up a backlog.
                due[mid] = t_due + iv if t_due + iv > now else now + iv

    def send_all(self) -> None:
        """Every stream that is on, now, off the schedule: a lockstep vehicle's keepalive while
        simulated time stands (the schedule, in simulated time, would send nothing)."""
        for mid, iv in self.intervals_s.items():
            if not math.isinf(iv):
                self.proto.broadcast(self.message(mid))

    def reset(self, t: float) -> None:
        for mid in self._next_due:
            self._next_due[mid] = t if not math.isinf(self.intervals_s[mid]) else math.inf

    def set_interval(self, mid: int, us: float):
        """SET_MESSAGE_INTERVAL: ``us`` 0 the default, < 0 off, else the interval in µs."""
        if mid not in self._next_due:
            return Result.DENIED
        if us == 0:
            self.intervals_s[mid] = 1.0 / DEFAULT_RATES_HZ[mid]
        elif us < 0:
            if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                self.proto.ap.say(MAV_SEVERITY_WARNING, "HEARTBEAT cannot be disabled", kind="hb_off")
                return Result.DENIED
            self.intervals_s[mid] = math.inf
        else:
            self.intervals_s[mid] = max(us * 1e-6, 1.0 / MAX_RATE_HZ)
            if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                self.intervals_s[mid] = min(self.intervals_s[mid], MAX_HEARTBEAT_INTERVAL_S)
        self._next_due[mid] = self.proto.clock.now_s()
        return Result.ACCEPTED

    def interval_us(self, mid: int) -> int:
        """GET_MESSAGE_INTERVAL's answer: 0 not streamed, -1 off, else µs."""
        iv = self.intervals_s.get(mid)
        return 0 if iv is None else (-1 if math.isinf(iv) else int(round(iv * 1e6)))
