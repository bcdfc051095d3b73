"""MAVLink 2 on the vehicle side: decode what clients send, encode what the vehicle reports.

This is the only module that knows MAVLink messages for the simulated vehicle. It turns
incoming datagrams into calls on :class:`~deepflight.autopilot_bridge.vehicle.Autopilot`
(commands, mode changes, setpoints) and the autopilot's state plus the simulator's
:class:`~deepflight.sim.vehicle.VehicleState` into telemetry streams. It never touches a
socket: ``send(buf, addr)`` and ``broadcast(buf)`` are handed in by the link.

Robustness: every datagram is parsed on its own (a truncated message never bleeds into
the next), bad CRCs and unknown ids are counted and dropped, messages for other system
ids are ignored, and a handler that raises is counted, never propagated.

Times on the wire are the vehicle's boot time, which is simulated time.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from deepflight.autopilot_bridge import frames
from deepflight.autopilot_bridge.vehicle import FORCE_MAGIC, Autopilot, Landed, Result, Setpoint
from deepflight.sim.vehicle import VehicleState

M = mavlink

# Default telemetry rates (Hz, simulated time); SET_MESSAGE_INTERVAL changes them.
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 30.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
}
MAX_RATE_HZ = 250.0
ACK_CACHE_S = 3.0  # a retransmitted command (confirmation > 0) within this gets the same ACK
PEER_TIMEOUT_S = 10.0

_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
            | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
            | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY)

# SET_POSITION_TARGET_LOCAL_NED type_mask bits
_IGN_PX, _IGN_PY, _IGN_PZ, _IGN_VX, _IGN_VY, _IGN_VZ = 1, 2, 4, 8, 16, 32
_IGN_ACC, _IGN_YAW, _IGN_YAW_RATE = 64 | 128 | 256, 1024, 2048
_BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD)
_WORLD_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)

_GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_INT32_MAX = 2 ** 31 - 1


def _f(v) -> float:
    """A wire number as float (NaN stays NaN)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _int_param(v: float, lo: int, hi: int):
    """A float command parameter that must hold an integer in [lo, hi]; None otherwise."""
    if not math.isfinite(v) or v != math.floor(v) or not lo <= v <= hi:
        return None
    return int(v)


@dataclass
class Counters:
    datagrams: int = 0
    messages: int = 0
    bad: int = 0  # undecodable data: bad CRC, truncation, garbage
    foreign: int = 0  # addressed to another system
    unhandled: int = 0  # valid messages the vehicle has no use for
    errors: int = 0  # handler exceptions (must stay 0; counted so tests can see them)
    signing_drops: int = 0  # with a signing key: unsigned, wrongly signed or replayed (signing.drops says which)
    setpoints: int = 0
    commands: int = 0
    by_type: dict = field(default_factory=dict)


class VehicleProtocol:
    """The vehicle's MAVLink endpoint logic: one instance per simulated vehicle."""

    def __init__(self, autopilot: Autopilot, clock, send, broadcast, sysid: int = 1,
                 origin: frames.GeoOrigin = frames.GeoOrigin(), on_event=None, signing=None):
        """``signing``: a :class:`~deepflight.autopilot_bridge.signing.LinkSigning` (SPEC §5):
        everything sent is signed and everything decoded must be; None: no signing."""
        self.ap = autopilot
        self.personality = autopilot.personality
        self.clock = clock
        self.sysid = sysid
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.origin = origin
        self._send, self._broadcast = send, broadcast
        self._on_event = on_event or (lambda kind, **kw: None)
        self.enc = M.MAVLink(None, srcSystem=sysid, srcComponent=self.compid)
        self.signing = signing
        if signing is not None:
            signing.attach(self.enc)
        self._parsers: dict = {}
        self.counters = Counters()
        self.intervals_s = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_due = {mid: 0.0 for mid in self.intervals_s}
        self._ack_cache: dict = {}
        self._state: VehicleState | None = None
        self._setpoint_dirty = False
        self.peers: dict = {}  # addr -> last heard (simulated s)
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "TIMESYNC": self._on_timesync,
            "SET_MODE": self._on_set_mode,
        }
        self._commands = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_LAND: lambda p, src: self.ap.land(command=True),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, src: self.ap.rtl(command=True),
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                lambda p, src: self._later(src, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            M.MAV_CMD_GET_HOME_POSITION: lambda p, src: self._later(src, M.MAVLINK_MSG_ID_HOME_POSITION),
            M.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
        }
        self._pending_replies: list = []
        self._frame = M.MAV_FRAME_GLOBAL  # the coordinate frame of the command being handled

    # -- time ---------------------------------------------------------------------------
    def boot_ms(self) -> int:
        return int(self.clock.now_s() * 1000) & 0xFFFFFFFF

    def boot_us(self) -> int:
        return int(self.clock.now_s() * 1e6)

    # -- output -------------------------------------------------------------------------
    def _pack(self, msg) -> bytes:
        return msg.pack(self.enc)

    def broadcast(self, msg) -> None:
        self._broadcast(self._pack(msg))

    def reply(self, addr, msg) -> None:
        self._send(self._pack(msg), addr)

    def statustext(self, severity: int, text: str) -> None:
        self.broadcast(self.enc.statustext_encode(severity, text.encode("ascii", "replace")[:50]))
        self._on_event("statustext", severity=severity, text=text)

    # -- input --------------------------------------------------------------------------
    def handle_datagram(self, data: bytes, addr) -> None:
        """Decode one UDP datagram from ``addr`` and act on every message in it."""
        c = self.counters
        c.datagrams += 1
        parser = self._parsers.get(addr)
        if parser is None:
            if len(self._parsers) > 256:
                self._parsers.clear()
            parser = self._parsers[addr] = M.MAVLink(None, 0, 0)
            parser.robust_parsing = True
            if self.signing is not None:
                self.signing.attach(parser)  # one shared signing state: a replay from elsewhere is one too
        # One datagram, one parse: drop whatever a previous datagram left half-read.
        parser.buf, parser.buf_index = bytearray(), 0
        parser.expected_length, parser.have_prefix_error = M.HEADER_LEN_V1 + 2, False
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            c.bad += 1
            return
        now = self.clock.now_s()
        for msg in msgs:
            name = msg.get_type()
            if name == "BAD_DATA" and self.signing is not None and self.signing.classify(msg) is not None:
                c.signing_drops += 1  # dropped unanswered: unsigned, another key, or a replay
                continue
            if name in ("BAD_DATA", "UNKNOWN") or name.startswith("UNKNOWN"):
                c.bad += 1
                continue
            c.messages += 1
            self.peers[addr] = now
            handler = self._handlers.get(name)
            if handler is None:
                c.unhandled += 1
                continue
            c.by_type[name] = c.by_type.get(name, 0) + 1
            try:
                handler(msg, addr)
            except Exception as exc:  # never let one message take the vehicle down
                c.errors += 1
                self._on_event("handler_error", message=name, error=repr(exc))

    def _for_me(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, self.compid):
            self.counters.foreign += 1
            return False
        return True

    def _on_heartbeat(self, msg, addr) -> None:
        pass  # clients' heartbeats only keep the peer alive

    # -- commands -----------------------------------------------------------------------
    def _on_command_long(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        params = tuple(_f(getattr(msg, f"param{i}")) for i in range(1, 8))
        self._command(msg, addr, msg.command, params, msg.confirmation)

    def _on_command_int(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        x, y = float(msg.x), float(msg.y)
        if msg.command == M.MAV_CMD_DO_REPOSITION:
            # x, y: degE7, INT32_MAX "not given" (MAVLink); z: AMSL, or above home in the relative frames
            x, y = (math.nan if v == _INT32_MAX else v * 1e-7 for v in (x, y))
        params = (_f(msg.param1), _f(msg.param2), _f(msg.param3), _f(msg.param4), x, y, _f(msg.z))
        self._command(msg, addr, msg.command, params, 0, frame=msg.frame)

    def _command(self, msg, addr, command: int, params: tuple, confirmation: int, frame=None) -> None:
        """``frame``: COMMAND_INT's coordinate frame (None: a COMMAND_LONG, whose positions are
        MAV_FRAME_GLOBAL, AMSL)."""
        self.counters.commands += 1
        self._frame = M.MAV_FRAME_GLOBAL if frame is None else frame
        src = (addr, msg.get_srcSystem(), msg.get_srcComponent())
        now = self.clock.now_s()
        key = (src, command)
        cached = self._ack_cache.get(key)
        if confirmation and cached is not None and now - cached[2] <= ACK_CACHE_S and \
                _same(cached[0], params):
            result = cached[1]  # a retransmission: same answer, not done twice
        else:
            handler = self._commands.get(command)
            self._pending_replies = []
            result = Result.UNSUPPORTED if handler is None else handler(params, src)
            self._ack_cache[key] = (params, result, now)
            if len(self._ack_cache) > 512:
                self._ack_cache = {k: v for k, v in self._ack_cache.items() if now - v[2] <= ACK_CACHE_S}
        self.reply(addr, self.enc.command_ack_encode(command, int(result), 0, 0, src[1], src[2]))
        self._on_event("command", command=int(command), result=int(result), params=[_json_num(p) for p in params])
        for mid in self._pending_replies:
            self.reply(addr, self.message(mid))
        self._pending_replies = []

    def _later(self, src, mid: int) -> Result:
        self._pending_replies.append(mid)
        return Result.ACCEPTED

    def _cmd_arm_disarm(self, p, src) -> Result:
        arm = _int_param(p[0], 0, 1)
        if arm is None:
            self.ap.say(4, "Arm/disarm denied: param1 must be 0 or 1", kind="cmd_range")
            return Result.DENIED
        force = p[1] == FORCE_MAGIC
        return self.ap.arm(force) if arm else self.ap.disarm(force)

    def _cmd_takeoff(self, p, src) -> Result:
        return self.ap.takeoff(self.personality.takeoff_altitude_m(p[6], self.origin.alt_m))

    def _cmd_reposition(self, p, src) -> Result:
        """MAV_CMD_DO_REPOSITION as PX4 takes it: param1 ground speed (m/s, <= 0 or NaN: the
        default), param2 bit 0 MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, param4 yaw (radians, as PX4
        and MAVSDK use it; NaN: keep the heading), param5/6 latitude/longitude in degrees (NaN:
        stay), param7 altitude AMSL (above home in COMMAND_INT's relative-altitude frames;
        NaN: keep it)."""
        speed, flags, _, yaw, lat, lon, alt = p
        if self._frame not in _GLOBAL_FRAMES:
            self.ap.say(4, f"Reposition denied: frame {self._frame} is not a global frame", kind="cmd_frame")
            return Result.DENIED
        if math.isfinite(lat) != math.isfinite(lon) or (math.isfinite(lat) and not (-90 <= lat <= 90 and
                                                                                   -180 <= lon <= 180)):
            self.ap.say(4, "Reposition denied: invalid latitude/longitude", kind="cmd_range")
            return Result.DENIED
        target = None
        if math.isfinite(lat):
            n, e, _ = frames.geodetic_to_ned(lat, lon, self.origin.alt_m, self.origin)
            x, y, _ = frames.ned_to_enu(n, e, 0.0)
            target = (x, y)
        altitude = None
        if math.isfinite(alt):
            # home is on the ground plane, at the origin's altitude (HOME_POSITION says so)
            altitude = alt if self._frame in _RELATIVE_ALT_FRAMES else alt - self.origin.alt_m
        change_mode = math.isfinite(flags) and int(flags) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE != 0
        return self.ap.reposition(target, altitude, frames.yaw_ned_to_enu(yaw) if math.isfinite(yaw) else None,
                                  speed if math.isfinite(speed) and speed > 0 else None, change_mode)

    def _cmd_set_mode(self, p, src) -> Result:
        flags = _int_param(p[0], 0, 255)
        if flags is None or not flags & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.ap.say(4, "Mode change denied: custom mode flag not set", kind="cmd_mode")
            return Result.DENIED
        return self.personality.set_mode_command(self.ap, p[1], p[2])

    def _on_set_mode(self, msg, addr) -> None:
        # The deprecated SET_MODE message: custom_mode as HEARTBEAT carries it; no ACK.
        if msg.target_system != self.sysid:
            self.counters.foreign += 1
            return
        self.personality.set_mode_message(self.ap, msg.custom_mode)

    def _cmd_set_message_interval(self, p, src) -> Result:
        mid = _int_param(p[0], 0, 2 ** 24)
        if mid is None or mid not in self._next_due or not math.isfinite(p[1]):
            return Result.DENIED
        us = p[1]
        if us == 0:
            self.intervals_s[mid] = 1.0 / DEFAULT_RATES_HZ[mid]
        elif us < 0:
            if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                self.ap.say(4, "HEARTBEAT cannot be disabled", kind="hb_off")
                return Result.DENIED
            self.intervals_s[mid] = math.inf
        else:
            self.intervals_s[mid] = max(us * 1e-6, 1.0 / MAX_RATE_HZ)
            if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                self.intervals_s[mid] = min(self.intervals_s[mid], 1.0)
        self._next_due[mid] = self.clock.now_s()
        return Result.ACCEPTED

    def _cmd_get_message_interval(self, p, src) -> Result:
        mid = _int_param(p[0], 0, 2 ** 24)
        if mid is None:
            return Result.DENIED
        iv = self.intervals_s.get(mid)
        us = 0 if iv is None else (-1 if math.isinf(iv) else int(round(iv * 1e6)))
        self.reply(src[0], self.enc.message_interval_encode(mid, us))
        return Result.ACCEPTED

    def _cmd_request_message(self, p, src) -> Result:
        mid = _int_param(p[0], 0, 2 ** 24)
        if mid is None or (mid not in self._next_due and mid != M.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
            return Result.DENIED
        if self._state is None and mid != M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return Result.TEMPORARILY_REJECTED
        return self._later(src, mid)

    # -- setpoints ----------------------------------------------------------------------
    def _on_set_position_target(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        self.counters.setpoints += 1
        mask, frame = msg.type_mask, msg.coordinate_frame
        if frame not in _BODY_FRAMES + _WORLD_FRAMES:
            self.ap.say(4, f"Setpoint rejected: frame {frame} not supported", kind="sp_frame")
            return
        s = self._state
        yaw_now = s.yaw if s is not None else 0.0
        pos = vel = alt = climb = yaw = rate = None
        if not mask & (_IGN_PX | _IGN_PY):
            if frame != M.MAV_FRAME_LOCAL_NED:
                self.ap.say(4, "Setpoint rejected: positions only in MAV_FRAME_LOCAL_NED", kind="sp_frame")
                return
            e, n, _ = frames.ned_to_enu(_f(msg.x), _f(msg.y), 0.0)
            pos = (e, n)
        if not mask & _IGN_PZ and frame == M.MAV_FRAME_LOCAL_NED:
            alt = -_f(msg.z)
        if not mask & (_IGN_VX | _IGN_VY):
            if frame in _BODY_FRAMES:
                f_, l_, _ = frames.frd_to_flu(_f(msg.vx), _f(msg.vy), 0.0)
                vel = (f_, l_)
            else:
                e, n, _ = frames.ned_to_enu(_f(msg.vx), _f(msg.vy), 0.0)
                vel = (e, n)
        if not mask & _IGN_VZ and alt is None:
            climb = -_f(msg.vz)
        if not mask & _IGN_YAW_RATE:
            rate = frames.yaw_rate_frd_to_flu(_f(msg.yaw_rate))
        elif not mask & _IGN_YAW:
            y = _f(msg.yaw)
            if frame in _BODY_FRAMES and math.isfinite(y):
                yaw = frames.wrap_pi(yaw_now - y)
            else:
                yaw = frames.yaw_ned_to_enu(y) if math.isfinite(y) else y
        if pos is None and vel is None and (mask & _IGN_ACC) != _IGN_ACC and alt is None and climb is None:
            self.ap.say(4, "Setpoint rejected: acceleration setpoints not supported", kind="sp_acc")
            return
        sp = Setpoint(self.clock.now_s(), "heading" if frame in _BODY_FRAMES else "world", vel, pos, climb, alt,
                      yaw, rate)
        if self.ap.on_setpoint(sp):
            self._setpoint_dirty = True

    # -- parameters ---------------------------------------------------------------------
    def _param_value(self, name: str):
        store = self.ap.params
        value, ptype = store.wire(name)
        return self.enc.param_value_encode(name.encode("ascii"), value, ptype, len(store), store.index_of(name))

    def _on_param_request_list(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        for spec in self.ap.params.specs:
            self.reply(addr, self._param_value(spec.name))

    def _on_param_request_read(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        store = self.ap.params
        if msg.param_index >= 0:
            if msg.param_index < len(store):
                self.reply(addr, self._param_value(store.specs[msg.param_index].name))
            return
        name = _param_name(msg.param_id)
        if store.spec(name) is not None:
            self.reply(addr, self._param_value(name))

    def _on_param_set(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        name = _param_name(msg.param_id)
        if self.ap.params.spec(name) is None:
            return  # as PX4: unknown names get no answer
        ok, why = self.ap.params.set_wire(name, msg.param_value, msg.param_type)
        if not ok:
            self.ap.say(4, f"Param set rejected: {why}"[:50], kind="param_" + name)
        self.broadcast(self._param_value(name))  # the value now in force: the echo, or the old one
        self._on_event("param", name=name, ok=ok, value=_json_num(self.ap.params.value(name)))

    # -- missions, time -----------------------------------------------------------------
    def _on_mission_request_list(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        self.reply(addr, self.enc.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                       getattr(msg, "mission_type", 0)))

    def _on_mission_clear_all(self, msg, addr) -> None:
        if not self._for_me(msg):
            return
        self.reply(addr, self.enc.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                     M.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)))

    def _on_timesync(self, msg, addr) -> None:
        if msg.tc1 == 0:
            # tc1 = 0 marks a request, so the answer never says 0, even at boot.
            self.reply(addr, self.enc.timesync_encode(max(1, int(self.clock.now_s() * 1e9)), msg.ts1))

    # -- telemetry ----------------------------------------------------------------------
    def tick(self, s: VehicleState) -> None:
        """After a physics tick: send the streams that are due, and a setpoint's reflection."""
        self._state = s
        now = s.t_s
        if self.signing is not None:
            self.signing.refresh()
        if self._setpoint_dirty:
            self._setpoint_dirty = False
            self.broadcast(self.message(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED))
        due = self._next_due
        for mid, t_due in due.items():
            if now + 1e-9 >= t_due:
                iv = self.intervals_s[mid]
                if math.isinf(iv):
                    due[mid] = math.inf
                    continue
                self.broadcast(self.message(mid))
                # Stay on the grid, but never try to catch up a backlog.
                due[mid] = t_due + iv if t_due + iv > now else now + iv
        if len(self.peers) > 0 and int(now * 10) % 10 == 0:
            for addr in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT_S]:
                del self.peers[addr]

    def reset_schedule(self) -> None:
        t = self.clock.now_s()
        for mid in self._next_due:
            self._next_due[mid] = t if not math.isinf(self.intervals_s[mid]) else math.inf

    def message(self, mid: int):
        """The MAVLink message ``mid`` describing the vehicle now."""
        s, st, e = self._state, self.ap.status(), self.enc
        t_ms = self.boot_ms()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | self.personality.PARAM_ENCODE_CAPABILITY)
            return e.autopilot_version_encode(caps, self.personality.FLIGHT_SW_VERSION, 0, 0, 0,
                                              [0] * 8, [0] * 8, [0] * 8, 0, 0, 0xDEEF11647 + self.sysid)
        ned = frames.enu_to_ned(s.x, s.y, s.z)
        vned = frames.enu_to_ned(s.vx, s.vy, s.vz)
        lat, lon, alt = frames.ned_to_geodetic(*ned, self.origin)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            f_present, f_enabled, f_health = self.personality.fence_bits(self.ap.p)
            health = _SENSORS | f_health | (0 if st.crashed else M.MAV_SYS_STATUS_PREARM_CHECK)
            return e.sys_status_encode(_SENSORS | f_present | M.MAV_SYS_STATUS_PREARM_CHECK, _SENSORS | f_enabled,
                                       health, 250, 16200, 0 if not st.armed else 1200, 100, 0, 0, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            r, pch, y = frames.attitude_flu_to_frd(s.roll, s.pitch, s.yaw)
            rr, pr, yr = frames.rates_flu_to_frd(s.roll_rate, s.pitch_rate, s.yaw_rate)
            return e.attitude_encode(t_ms, r, pch, y, rr, pr, yr)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = frames.euler_to_quaternion(*frames.attitude_flu_to_frd(s.roll, s.pitch, s.yaw))
            rr, pr, yr = frames.rates_flu_to_frd(s.roll_rate, s.pitch_rate, s.yaw_rate)
            return e.attitude_quaternion_encode(t_ms, q[0], q[1], q[2], q[3], rr, pr, yr, [0, 0, 0, 0])
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return e.local_position_ned_encode(t_ms, ned[0], ned[1], ned[2], vned[0], vned[1], vned[2])
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            hdg = int(round(frames.heading_deg(s.yaw) * 100)) % 36000
            return e.global_position_int_encode(t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                int(round(alt * 1000)), int(round(-ned[2] * 1000)),
                                                _i16(vned[0] * 100), _i16(vned[1] * 100), _i16(vned[2] * 100), hdg)
        if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            gs = math.hypot(vned[0], vned[1])
            cog = int(round(math.degrees(math.atan2(vned[1], vned[0])) % 360 * 100)) % 36000 if gs > 0.1 else 65535
            return e.gps_raw_int_encode(self.boot_us(), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                        int(round(lon * 1e7)), int(round(alt * 1000)), 80, 120,
                                        min(int(gs * 100), 65534), cog, 12)
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return e.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(st.landed))
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return e.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                           [4050] * 4 + [65535] * 6, -1, -1, -1, 100)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            hn, he, _ = frames.enu_to_ned(st.home[0], st.home[1], 0.0)
            hlat, hlon, halt = frames.ned_to_geodetic(hn, he, 0.0, self.origin)
            q = frames.euler_to_quaternion(0.0, 0.0, frames.yaw_enu_to_ned(st.home[3]))
            return e.home_position_encode(int(round(hlat * 1e7)), int(round(hlon * 1e7)), int(round(halt * 1000)),
                                          hn, he, 0.0, list(q), 0.0, 0.0, 0.0, self.boot_us())
        if mid == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            return self._position_target(t_ms, st.setpoint)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            return e.vfr_hud_encode(math.hypot(vned[0], vned[1]), math.hypot(vned[0], vned[1]),
                                    int(frames.heading_deg(s.yaw)), 50 if st.armed else 0, alt, -vned[2])
        raise KeyError(mid)

    def heartbeat(self):
        st = self.ap.status()
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
        base |= self.personality.heartbeat_base_mode(st.mode)
        custom, autopilot = self.personality.encode_mode(st.mode), self.personality.MAV_AUTOPILOT
        status = M.MAV_STATE_CRITICAL if st.crashed else (M.MAV_STATE_ACTIVE if st.armed else M.MAV_STATE_STANDBY)
        return self.enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, autopilot, base, custom, status, 3)

    def _position_target(self, t_ms: int, sp: Setpoint | None):
        """The setpoint in force, in the frame it was given in (body: FRD, world: NED)."""
        mask = 0xFFF & ~0  # everything ignored unless set below
        x = y = z = vx = vy = vz = yaw = rate = 0.0
        frame = M.MAV_FRAME_LOCAL_NED
        if sp is not None:
            frame = M.MAV_FRAME_BODY_NED if sp.frame == "heading" else M.MAV_FRAME_LOCAL_NED
            if sp.position is not None:
                x, y, _ = frames.enu_to_ned(sp.position[0], sp.position[1], 0.0)
                mask &= ~(_IGN_PX | _IGN_PY)
            if sp.altitude_m is not None:
                z = -sp.altitude_m
                mask &= ~_IGN_PZ
            if sp.velocity is not None:
                if sp.frame == "heading":
                    vx, vy, _ = frames.flu_to_frd(sp.velocity[0], sp.velocity[1], 0.0)
                else:
                    vx, vy, _ = frames.enu_to_ned(sp.velocity[0], sp.velocity[1], 0.0)
                mask &= ~(_IGN_VX | _IGN_VY)
            if sp.climb_m_s is not None:
                vz = -sp.climb_m_s
                mask &= ~_IGN_VZ
            if sp.yaw_rate_rad_s is not None:
                rate = frames.yaw_rate_flu_to_frd(sp.yaw_rate_rad_s)
                mask &= ~_IGN_YAW_RATE
            if sp.yaw_enu is not None:
                yaw = frames.yaw_enu_to_ned(sp.yaw_enu)
                mask &= ~_IGN_YAW
        return self.enc.position_target_local_ned_encode(t_ms, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, rate)


def _i16(v: float) -> int:
    return int(max(-32767, min(32767, round(v))))


def _same(a: tuple, b: tuple) -> bool:
    return all((x == y) or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))


def _json_num(v: float):
    return v if math.isfinite(v) else str(v)


def _param_name(raw) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
