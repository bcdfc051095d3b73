"""The companion computer's side of the vehicle link: one small surface over pymavlink.

:class:`VehicleClient` finds the autopilot on a link (``udpin:0.0.0.0:14540``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``serial:/dev/ttyTHS2:921600``), introduces itself
with its own HEARTBEAT as an onboard computer (MAV_TYPE_ONBOARD_CONTROLLER, component
MAV_COMP_ID_ONBOARD_COMPUTER), tells PX4 from ArduPilot by the autopilot's HEARTBEAT, and
keeps :attr:`state` (a :class:`VehicleState`, REP-103 axes) up to date from telemetry.

Commands speak the personality: PX4 takes OFFBOARD (DO_SET_MODE with the PX4 custom mode,
accepted only while a setpoint stream is live, so callers stream first) and holds in
AUTO.LOITER; ArduCopter takes GUIDED and holds in LOITER. Setpoints are body velocities
and a yaw rate in the policy's FLU frame, sent as SET_POSITION_TARGET_LOCAL_NED in
MAV_FRAME_BODY_NED; the FLU -> FRD conversion happens here, once, with :mod:`frames`.

With ``listen_only`` it is a pure listener (``deepflight view``, beside a ground station):
it never sends, not even its own heartbeat, and every command raises.

Callers never touch raw MAVLink. Time comes from an injected clock; waiting for replies
polls the link through :meth:`poll` so the caller's ``feed`` (e.g. a setpoint stream) keeps
running meanwhile. Python 3.6 compatible; imports pymavlink, never the simulator.
"""
import math
import os
import select
from typing import NamedTuple

os.environ.setdefault("MAVLINK20", "1")  # pymavlink reads it at import: speak MAVLink 2
from pymavlink import mavutil  # noqa: E402

from deepflight.autopilot_bridge import frames, px4_modes  # noqa: E402
from deepflight.autopilot_bridge.px4_modes import Mode  # noqa: E402
from deepflight.autopilot_bridge.signing import is_signed  # noqa: E402

M = mavutil.mavlink
PX4, ARDUPILOT = "px4", "ardupilot"
# SET_POSITION_TARGET_LOCAL_NED: use vx, vy, vz and yaw rate; ignore position, acceleration, yaw.
VELOCITY_YAW_RATE_MASK = 0b0000010111000111  # 1479, what MAVSDK sends for set_velocity_body
ACCEPTED = M.MAV_RESULT_ACCEPTED
OWN_HEARTBEAT_S = 1.0


class VehicleState(NamedTuple):
    """What the autopilot last said, in REP-103 axes (ENU world, FLU body)."""

    t_s: float  # the client's clock when the newest message arrived
    autopilot: str  # PX4 or ARDUPILOT
    mode: object  # a px4_modes.Mode, or None for a mode this client does not know
    mode_name: str
    armed: bool
    x_m: float
    y_m: float
    z_m: float  # above home
    forward_m_s: float  # horizontal speed over ground (m/s)
    yaw_rate_rad_s: float  # FLU: > 0 counter-clockwise seen from above
    landed: bool


class LinkError(RuntimeError):
    """No autopilot on the link, or a command it refused."""


class CommandError(LinkError):
    """A command the autopilot did not accept, MAVSDK's way (``ActionError(result, "arm()")``):
    ``call`` names the call, ``result`` is the MAV_RESULT it answered (None: no answer at all).
    Every command of :class:`VehicleClient` raises it, none returns a result to test."""

    def __init__(self, call, result):
        self.call, self.result = call, result
        names = {M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED", M.MAV_RESULT_DENIED: "DENIED",
                 M.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED", M.MAV_RESULT_FAILED: "FAILED"}
        said = "no answer" if result is None else "result %s (%s)" % (result, names.get(result, "MAV_RESULT"))
        LinkError.__init__(self, "%s: %s" % (call, said))


class SigningMismatch(LinkError):
    """The autopilot signs its messages (SPEC §5) and this end has no key: whatever it sent would
    be dropped, so it must not try to fly."""


def open_connection(url, source_system, source_component):
    """A pymavlink connection for ``url``; ``serial:DEVICE:BAUD`` is accepted besides pymavlink's forms."""
    kw = dict(source_system=source_system, source_component=source_component, autoreconnect=True)
    if url.startswith("serial:"):
        device, _, baud = url[len("serial:"):].rpartition(":")
        if not device or not baud.isdigit():
            raise ValueError("serial URL must be serial:DEVICE:BAUD, got %r" % url)
        try:
            import serial  # noqa: F401  (pymavlink opens serial ports through pyserial)
        except ImportError:
            raise ValueError("serial links need pyserial: pip install pyserial") from None
        return mavutil.mavlink_connection(device, baud=int(baud), **kw)
    if not url.split(":", 1)[0] in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise ValueError("unsupported MAVLink URL %r (udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                         "serial:DEVICE:BAUD)" % url)
    return mavutil.mavlink_connection(url, **kw)


class VehicleClient(object):
    def __init__(self, url, clock, source_system=1, source_component=M.MAV_COMP_ID_ONBOARD_COMPUTER,
                 connection=None, signing=None, listen_only=False):
        """``signing``: a :class:`~deepflight.autopilot_bridge.signing.LinkSigning`: sign all we
        send, drop all that is not signed with the key (SPEC §5); None: no signing.
        ``listen_only``: send nothing at all (see the module docstring)."""
        self.url = url
        self.listen_only = listen_only
        self.clock = clock
        self.conn = connection or open_connection(url, source_system, source_component)
        self.signing = signing
        self.autopilot_signs = False  # a heartbeat of the autopilot's carried a signature
        if signing is not None:
            signing.attach(self.conn.mav)
            # pymavlink switches a link to MAVLink 1 when its first datagram is MAVLink 1, and
            # MAVLink 1 cannot be signed: one stray datagram must not turn signing off.
            self.conn.first_byte = False
        self.target_system = None
        self.target_component = M.MAV_COMP_ID_AUTOPILOT1
        self.autopilot = None
        self.heartbeat_t_s = None  # when the autopilot's last heartbeat arrived
        self.vehicle_time_s = None  # the autopilot's boot time (time_boot_ms) in its newest telemetry
        self._custom_mode = None
        self._armed = False
        self._pos = (0.0, 0.0, 0.0)
        self.position_t_s = None  # when the newest LOCAL_POSITION_NED arrived (None: none yet)
        self._speed = 0.0
        self._yaw_rate = 0.0
        self._yaw = None  # ENU yaw (rad) in the newest ATTITUDE
        self._target_yaw_rate = None  # FLU yaw rate of the setpoint in force (POSITION_TARGET_LOCAL_NED)
        self._rel_alt = None
        self._home_amsl = None
        self._landed = True
        self._next_own_hb = -math.inf
        self._acks = {}  # command -> (result, t_s)
        self.statustexts = []  # (t_s, severity, text) not yet taken by the caller
        self.setpoints_sent = 0

    # -- receiving ----------------------------------------------------------------------
    def fileno(self):
        port = getattr(self.conn, "port", None)
        if port is not None and hasattr(port, "fileno"):
            return port.fileno()
        return getattr(self.conn, "fd", None)

    def wait_readable(self, timeout_s):
        fd = self.fileno()
        if fd is None:
            return
        select.select([fd], [], [], max(0.0, timeout_s))

    def poll(self):
        """Handle every message waiting now; send our own heartbeat when it is due. Returns the count."""
        n = 0
        while True:
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError):
                msg = None
            if msg is None:
                break
            n += 1
            self._handle(msg)
        self.tick()
        return n

    def _handle(self, msg):
        kind = msg.get_type()
        now = self.clock.now_s()
        if kind == "BAD_DATA":
            if self.signing is not None:
                self.signing.classify(msg)  # counted: unsigned, another key, or a replay
            return
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1 or msg.autopilot == M.MAV_AUTOPILOT_INVALID \
                    or msg.type in (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
                return
            if self.target_system is None:
                self.target_system = src
            if src != self.target_system:
                return
            self.autopilot = ARDUPILOT if msg.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA else PX4
            self.heartbeat_t_s = now
            self.autopilot_signs = self.autopilot_signs or is_signed(msg)
            self._custom_mode = msg.custom_mode
            self._armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            return
        if self.target_system is None or src != self.target_system:
            return
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            self.vehicle_time_s = boot_ms / 1000.0
        if kind == "LOCAL_POSITION_NED":
            e, n, u = frames.ned_to_enu(msg.x, msg.y, msg.z)
            self._pos = (e, n, u)
            self.position_t_s = now
            self._speed = math.hypot(msg.vx, msg.vy)
        elif kind == "ATTITUDE":
            self._yaw_rate = frames.yaw_rate_frd_to_flu(msg.yawspeed)
            self._yaw = frames.yaw_ned_to_enu(msg.yaw)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self._target_yaw_rate = (None if msg.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
                                     else frames.yaw_rate_frd_to_flu(msg.yaw_rate))
        elif kind == "GLOBAL_POSITION_INT":
            self._rel_alt = msg.relative_alt / 1000.0
            self._home_amsl = (msg.alt - msg.relative_alt) / 1000.0
        elif kind == "EXTENDED_SYS_STATE":
            self._landed = msg.landed_state in (M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_UNDEFINED)
        elif kind == "COMMAND_ACK":
            self._acks[msg.command] = (msg.result, now)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
            self.statustexts.append((now, msg.severity, text.rstrip("\x00")))
            del self.statustexts[:-100]

    def signing_drops(self):
        """Messages dropped for their signature, by reason (None: this end does not sign)."""
        return dict(self.signing.drops) if self.signing is not None else None

    def tick(self):
        now = self.clock.now_s()
        if self.signing is not None:
            self.signing.refresh()
        if now >= self._next_own_hb and not self.listen_only:
            self._next_own_hb = now + OWN_HEARTBEAT_S
            self.conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)

    # -- what the vehicle is doing ---------------------------------------------------------
    @property
    def mode(self):
        if self._custom_mode is None:
            return None
        if self.autopilot == ARDUPILOT:
            return px4_modes.copter_decode(self._custom_mode)
        return px4_modes.px4_decode(*px4_modes.px4_split(self._custom_mode))

    @property
    def mode_name(self):
        mode = self.mode
        if mode is None:
            return "custom_mode %s" % self._custom_mode
        return px4_modes.mode_name(mode, self.autopilot == ARDUPILOT)

    @property
    def takes_off_in_command_mode(self):
        """ArduCopter arms and takes off in GUIDED; PX4 in its own Takeoff mode."""
        return self.autopilot == ARDUPILOT

    @property
    def command_mode_needs_stream(self):
        """PX4's OFFBOARD needs a live setpoint stream first (COM_OF_LOSS_T); ArduCopter's GUIDED does not."""
        return self.autopilot == PX4

    @property
    def hold_mode_name(self):
        """The name of the mode :meth:`request_hold` asks for (PX4 AUTO.LOITER, ArduCopter LOITER)."""
        return px4_modes.mode_name(Mode.HOLD, self.autopilot == ARDUPILOT)

    @property
    def in_command_mode(self):
        """True while the vehicle is in OFFBOARD (PX4) or GUIDED (ArduPilot): it takes our setpoints."""
        return self.mode is Mode.OFFBOARD

    @property
    def yaw_enu_rad(self):
        """The heading (ENU yaw, rad: 0 east, counter-clockwise) in the newest ATTITUDE, or None."""
        return self._yaw

    @property
    def target_yaw_rate_rad_s(self):
        """The yaw rate (FLU) of the setpoint the autopilot reports in force, or None."""
        return self._target_yaw_rate

    @property
    def state(self):
        x, y, z = self._pos
        return VehicleState(self.clock.now_s(), self.autopilot, self.mode, self.mode_name, self._armed, x, y,
                            self._rel_alt if self._rel_alt is not None else z, self._speed, self._yaw_rate,
                            self._landed)

    def wait_autopilot(self, timeout_s):
        """Block until an autopilot's heartbeat arrives; LinkError after ``timeout_s``."""
        deadline = self.clock.now_s() + timeout_s
        while self.heartbeat_t_s is None:
            left = deadline - self.clock.now_s()
            if left <= 0:
                why = ""
                if self.signing is not None and self.signing.total_drops():
                    why = ("; %s dropped for their signature (%s): the autopilot does not sign, or signs with "
                           "another key" % (self.signing.total_drops(), ", ".join(
                               "%s %d" % kv for kv in sorted(self.signing.drops.items()) if kv[1])))
                raise LinkError("no autopilot heartbeat on %s within %.0f s%s" % (self.url, timeout_s, why))
            self.wait_readable(min(left, 0.1))
            self.poll()
        if self.autopilot_signs and self.signing is None:
            raise SigningMismatch("the autopilot on %s signs its messages (MAVLink 2 signing) and this runner has "
                                  "no key, so the autopilot would drop everything it sends: give --signing-key FILE "
                                  "(signing_key in onboard.conf)" % self.url)
        return self.autopilot

    # -- commanding --------------------------------------------------------------------
    def send_velocity(self, forward_m_s, yaw_rate_rad_s, stamp_s=None):
        """Body velocity (forward, FLU) and yaw rate (FLU, > 0 counter-clockwise), altitude held.

        ``stamp_s``: the capture time (camera clock, seconds) of the frame the command was
        chosen on; it goes out in ``time_boot_ms``, rounded to the millisecond, so a lockstep
        vehicle knows which frame this setpoint answers. None: this client's clock."""
        self._may_send()
        fwd, right, down = frames.flu_to_frd(forward_m_s, 0.0, 0.0)
        rate_frd = frames.yaw_rate_flu_to_frd(yaw_rate_rad_s)
        t_ms = int(round(stamp_s * 1000)) if stamp_s is not None else int(self.clock.now_s() * 1000)
        self.conn.mav.set_position_target_local_ned_send(
            t_ms & 0xFFFFFFFF, self.target_system or 1, self.target_component,
            M.MAV_FRAME_BODY_NED, VELOCITY_YAW_RATE_MASK, 0, 0, 0, fwd, right, down + 0.0, 0, 0, 0, 0, rate_frd)
        self.setpoints_sent += 1

    def _may_send(self):
        if self.listen_only:
            raise LinkError("a listen-only client sends nothing to the vehicle")

    def send_command(self, command, params, confirmation=0):
        self._may_send()
        p = list(params) + [0.0] * (7 - len(params))
        self._acks.pop(command, None)
        self.conn.mav.command_long_send(self.target_system or 1, self.target_component, command, confirmation, *p)

    def command(self, command, params, timeout_s=3.0, feed=None, tries=3, call=None):
        """Send a COMMAND_LONG and wait for its ACK (retransmitting); :class:`CommandError` naming
        ``call`` (default: the command's number) unless the autopilot accepted it."""
        result = None
        for attempt in range(tries):
            self.send_command(command, params, confirmation=attempt)
            deadline = self.clock.now_s() + timeout_s / tries
            while self.clock.now_s() < deadline and result is None:
                self.wait_readable(0.02)
                self.poll()
                if feed is not None:
                    feed()
                if command in self._acks:
                    result = self._acks[command][0]
            if result is not None:
                break
        if result != ACCEPTED:
            raise CommandError(call or "command(%d)" % command, result)

    def _mode_params(self, mode):
        if self.autopilot == ARDUPILOT:
            return [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_modes.copter_encode(mode)]
        main, sub = px4_modes.px4_split(px4_modes.px4_encode(mode))
        return [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub]

    def set_mode(self, mode, feed=None, timeout_s=3.0):
        """Ask for ``mode`` and wait until the heartbeat shows it; LinkError if refused."""
        self.command(M.MAV_CMD_DO_SET_MODE, self._mode_params(mode), feed=feed,
                     call="set_mode(%s) on %s" % (mode.value, self.autopilot))
        self.wait_until(lambda: self.mode is mode, timeout_s, feed, "mode %s" % mode.value)

    def request_command_mode(self, feed=None):
        """OFFBOARD (PX4; ``feed`` must keep a setpoint stream live) or GUIDED (ArduPilot)."""
        self.set_mode(Mode.OFFBOARD, feed)

    def request_hold(self, timeout_s=1.5):
        """Hold position: PX4 AUTO.LOITER, ArduCopter LOITER, without waiting for the heartbeat
        to show it; :class:`CommandError` if not accepted."""
        self.command(M.MAV_CMD_DO_SET_MODE, self._mode_params(Mode.HOLD), timeout_s=timeout_s,
                     call="request_hold() on %s" % self.autopilot)

    def arm(self, feed=None):
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], feed=feed, call="arm()")
        self.wait_until(lambda: self._armed, 3.0, feed, "armed")

    def takeoff(self, altitude_m, feed=None, timeout_s=30.0):
        """Climb to ``altitude_m`` above home and wait until there (PX4: back in hold; ArduPilot: GUIDED)."""
        if self.autopilot == ARDUPILOT:
            alt = altitude_m  # ArduCopter: metres above home
        else:
            self.wait_until(lambda: self._home_amsl is not None, 3.0, feed, "a position fix")
            alt = self._home_amsl + altitude_m  # PX4: AMSL
        nan = float("nan")
        self.command(M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan, nan, nan, alt], feed=feed,
                     call="takeoff(%.1f m)" % altitude_m)
        self.wait_until(lambda: self._rel_alt is not None and self._rel_alt >= altitude_m - 0.1
                   and (self.autopilot == ARDUPILOT or self.mode is Mode.HOLD), timeout_s, feed,
                   "takeoff to %.1f m" % altitude_m)

    def wait_until(self, cond, timeout_s, feed, what):
        """Poll the link (calling ``feed`` between reads) until ``cond()``; LinkError after ``timeout_s``."""
        deadline = self.clock.now_s() + timeout_s
        while not cond():
            if self.clock.now_s() > deadline:
                raise LinkError("timed out waiting for %s" % what)
            self.wait_readable(0.02)
            self.poll()
            if feed is not None:
                feed()

    def close(self):
        self.conn.close()
