"""COMMAND_LONG and COMMAND_INT: one handler per MAV_CMD, the ACK cache, and SET_MODE.

Every command addressed to the vehicle gets its COMMAND_ACK (SPEC §4); one it does not
know, MAV_RESULT_UNSUPPORTED. A retransmission (confirmation > 0, same parameters, within
ACK_CACHE_S) gets the same answer and is not done twice. A handler may queue messages to
send right after the ACK (REQUEST_MESSAGE, GET_HOME_POSITION).
"""
from __future__ import annotations

import math

from deepflight.link import frames
from deepflight.autopilot_bridge.personality.base import int_param
from deepflight.autopilot_bridge.protocol.wire import M, f, json_num
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_WARNING, Result
from deepflight.autopilot_bridge.vehicle import FORCE_MAGIC

ACK_CACHE_S = 3.0  # a retransmitted command (confirmation > 0) within this gets the same ACK
ACK_CACHE_MAX = 512  # entries before the stale ones are swept
INT32_MAX = 2 ** 31 - 1  # COMMAND_INT x/y: "not given"
DEGE7 = 1e-7  # COMMAND_INT x/y: degrees * 1e7
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
MAX_MSG_ID = 2 ** 24


class Commands:
    """The vehicle's command dispatch: MAV_CMD -> handler(params, src) -> Result."""

    def __init__(self, proto):
        self.proto = proto
        self.ap = proto.ap
        self._ack_cache: dict = {}
        self._pending_replies: list = []
        self._frame = M.MAV_FRAME_GLOBAL  # the coordinate frame of the command being handled
        self.table = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: lambda p, src: self.ap.land(command=True),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, src: self.ap.rtl(command=True),
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                lambda p, src: self._later(src, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            M.MAV_CMD_GET_HOME_POSITION: lambda p, src: self._later(src, M.MAVLINK_MSG_ID_HOME_POSITION),
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_MISSION_START: self.mission_start,
        }

    def handlers(self) -> dict:
        return {"COMMAND_LONG": self._on_command_long, "COMMAND_INT": self._on_command_int,
                "SET_MODE": self._on_set_mode}

    # -- decoding and answering ---------------------------------------------------------
    def _on_command_long(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        params = tuple(f(getattr(msg, f"param{i}")) for i in range(1, 8))
        self._command(msg, addr, msg.command, params, msg.confirmation)

    def _on_command_int(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        x, y = float(msg.x), float(msg.y)
        if msg.command == M.MAV_CMD_DO_REPOSITION:
            # x, y: degE7, INT32_MAX "not given" (MAVLink); z: AMSL, or above home in the relative frames
            x, y = (math.nan if v == INT32_MAX else v * DEGE7 for v in (x, y))
        params = (f(msg.param1), f(msg.param2), f(msg.param3), f(msg.param4), x, y, f(msg.z))
        self._command(msg, addr, msg.command, params, 0, frame=msg.frame)

    def _command(self, msg, addr, command: int, params: tuple, confirmation: int, frame=None) -> None:
        """``frame``: COMMAND_INT's coordinate frame (None: a COMMAND_LONG, whose positions are
        MAV_FRAME_GLOBAL, AMSL)."""
        proto = self.proto
        proto.counters.commands += 1
        self._frame = M.MAV_FRAME_GLOBAL if frame is None else frame
        src = (addr, msg.get_srcSystem(), msg.get_srcComponent())
        now = proto.clock.now_s()
        key = (src, command)
        cached = self._ack_cache.get(key)
        if confirmation and cached is not None and now - cached[2] <= ACK_CACHE_S and \
                _same(cached[0], params):
            result = cached[1]  # a retransmission: same answer, not done twice
        else:
            handler = self.table.get(command)
            self._pending_replies = []
            result = Result.UNSUPPORTED if handler is None else handler(params, src)
            self._ack_cache[key] = (params, result, now)
            if len(self._ack_cache) > ACK_CACHE_MAX:
                self._ack_cache = {k: v for k, v in self._ack_cache.items() if now - v[2] <= ACK_CACHE_S}
        proto.reply(addr, proto.enc.command_ack_encode(command, int(result), 0, 0, src[1], src[2]))
        proto.on_event("command", command=int(command), result=int(result), params=[json_num(p) for p in params])
        for mid in self._pending_replies:
            proto.reply(addr, proto.message(mid))
        self._pending_replies = []

    def _later(self, src, mid: int) -> Result:
        self._pending_replies.append(mid)
        return Result.ACCEPTED

    # -- the commands -------------------------------------------------------------------
    def arm_disarm(self, p, src) -> Result:
        arm = int_param(p[0], 0, 1)
        if arm is None:
            self.ap.say(MAV_SEVERITY_WARNING, "Arm/disarm denied: param1 must be 0 or 1", kind="cmd_range")
            return Result.DENIED
        force = p[1] == FORCE_MAGIC
        return self.ap.arm(force) if arm else self.ap.disarm(force)

    def takeoff(self, p, src) -> Result:
        return self.ap.takeoff(self.ap.personality.takeoff_altitude_m(p[6], self.proto.origin.alt_m))

    def reposition(self, p, src) -> Result:
        """MAV_CMD_DO_REPOSITION as PX4 takes it: param1 ground speed (m/s, <= 0 or NaN: the
        default), param2 bit 0 MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, param4 yaw (radians, as PX4
        and MAVSDK use it; NaN: keep the heading), param5/6 latitude/longitude in degrees (NaN:
        stay), param7 altitude AMSL (above home in COMMAND_INT's relative-altitude frames;
        NaN: keep it)."""
        speed, flags, _, yaw, lat, lon, alt = p
        origin = self.proto.origin
        if self._frame not in GLOBAL_FRAMES:
            self.ap.say(MAV_SEVERITY_WARNING, f"Reposition denied: frame {self._frame} is not a global frame",
                        kind="cmd_frame")
            return Result.DENIED
        if math.isfinite(lat) != math.isfinite(lon) or (math.isfinite(lat) and not (-90 <= lat <= 90 and
                                                                                   -180 <= lon <= 180)):
            self.ap.say(MAV_SEVERITY_WARNING, "Reposition denied: invalid latitude/longitude", kind="cmd_range")
            return Result.DENIED
        target = None
        if math.isfinite(lat):
            n, e, _ = frames.geodetic_to_ned(lat, lon, origin.alt_m, origin)
            x, y, _ = frames.ned_to_enu(n, e, 0.0)
            target = (x, y)
        altitude = None
        if math.isfinite(alt):
            # home is on the ground plane, at the origin's altitude (HOME_POSITION says so)
            altitude = alt if self._frame in RELATIVE_ALT_FRAMES else alt - origin.alt_m
        change_mode = math.isfinite(flags) and int(flags) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE != 0
        return self.ap.reposition(target, altitude, frames.yaw_ned_to_enu(yaw) if math.isfinite(yaw) else None,
                                  speed if math.isfinite(speed) and speed > 0 else None, change_mode)

    def mission_start(self, p, src) -> Result:
        """MAV_CMD_MISSION_START: into the mission mode from item param1 (NaN: the current
        one; an item the mission does not have: DENIED). Without a mission: the mode's refusal."""
        n = len(self.ap.plan.mission)
        first = int_param(p[0], 0, max(n - 1, 0)) if math.isfinite(p[0]) else None
        if math.isfinite(p[0]) and first is None and n:
            self.ap.say(MAV_SEVERITY_WARNING, f"Mission start denied: item {p[0]:g} of {n}", kind="cmd_range")
            return Result.DENIED
        return self.ap.commander.mission(first if n else None)

    def set_mode(self, p, src) -> Result:
        flags = int_param(p[0], 0, 255)
        if flags is None or not flags & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.ap.say(MAV_SEVERITY_WARNING, "Mode change denied: custom mode flag not set", kind="cmd_mode")
            return Result.DENIED
        return self.ap.personality.set_mode_command(self.ap, p[1], p[2])

    def _on_set_mode(self, msg, addr) -> None:
        # The deprecated SET_MODE message: custom_mode as HEARTBEAT carries it; no ACK.
        if msg.target_system != self.proto.sysid:
            self.proto.counters.foreign += 1
            return
        self.ap.personality.set_mode_message(self.ap, msg.custom_mode)

    def set_message_interval(self, p, src) -> Result:
        mid = int_param(p[0], 0, MAX_MSG_ID)
        if mid is None or not math.isfinite(p[1]):
            return Result.DENIED
        return self.proto.streams.set_interval(mid, p[1])

    def get_message_interval(self, p, src) -> Result:
        mid = int_param(p[0], 0, MAX_MSG_ID)
        if mid is None:
            return Result.DENIED
        self.proto.reply(src[0], self.proto.enc.message_interval_encode(mid, self.proto.streams.interval_us(mid)))
        return Result.ACCEPTED

    def request_message(self, p, src) -> Result:
        mid = int_param(p[0], 0, MAX_MSG_ID)
        if mid is None or not self.proto.streams.sends(mid):
            return Result.DENIED
        if self.proto.state is None and mid != M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return Result.TEMPORARILY_REJECTED
        return self._later(src, mid)


def _same(a: tuple, b: tuple) -> bool:
    return all((x == y) or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))
