"""The link itself: one pymavlink connection to one autopilot, heard and answered.

A :class:`Connection` finds the autopilot on a link (``udpin:0.0.0.0:14540``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``serial:/dev/ttyTHS2:921600``), introduces itself
with its own HEARTBEAT as an onboard computer (MAV_TYPE_ONBOARD_CONTROLLER, component
MAV_COMP_ID_ONBOARD_COMPUTER), tells PX4 from ArduPilot by the autopilot's HEARTBEAT
(:mod:`.autopilots`), hands every message of that autopilot to its listeners (the
telemetry), and sends COMMAND_LONGs and waits for their ACKs.

With ``listen_only`` it is a pure listener (``deepflight view``, beside a ground station): it
never sends, not even its own heartbeat, and every command raises.

Time comes from an injected clock; every wait polls the link through :meth:`poll` and calls
the caller's ``feed`` between reads, so a setpoint stream keeps running meanwhile.
"""
import math
import select

from deepflight.link import autopilots
from deepflight.link.errors import CommandError, LinkError, SigningMismatch
from deepflight.link.mav import M, mavutil
from deepflight.link.signing import is_signed

OWN_HEARTBEAT_S = 1.0
COMMAND_TIMEOUT_S = 3.0  # for all tries of one command together
COMMAND_TRIES = 3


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


class Connection(object):
    def __init__(self, url, clock, source_system=1, source_component=M.MAV_COMP_ID_ONBOARD_COMPUTER,
                 connection=None, signing=None, listen_only=False):
        """``signing``: a :class:`~deepflight.link.signing.LinkSigning`: sign all we send, drop
        all that is not signed with the key (SPEC §5); None: no signing. ``connection``: an
        open pymavlink connection to use instead of opening ``url``."""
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
        self.autopilot = None  # an autopilots.Autopilot once its heartbeat arrived
        self.heartbeat_t_s = None  # when the autopilot's last heartbeat arrived
        self.heard_t_s = None  # when the autopilot's last message of any kind arrived: the link's liveness
        self.vehicle_time_s = None  # the autopilot's boot time (time_boot_ms) in its newest telemetry
        self.statustexts = []  # (t_s, severity, text) not yet taken by the caller
        self.listeners = []  # f(msg, now_s) for every message of the autopilot (heartbeats included)
        self._next_own_hb = -math.inf
        self._acks = {}  # command -> (result, t_s)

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
        self._tick()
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
            if self.autopilot is None or self.autopilot.name != autopilots.for_heartbeat(msg).name:
                self.autopilot = autopilots.for_heartbeat(msg)
            self.heartbeat_t_s = self.heard_t_s = now
            self.autopilot_signs = self.autopilot_signs or is_signed(msg)
        elif self.target_system is None or src != self.target_system:
            return
        else:
            self.heard_t_s = now
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None:
                self.vehicle_time_s = boot_ms / 1000.0
            if kind == "COMMAND_ACK":
                self._acks[msg.command] = (msg.result, now)
            elif kind == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
                self.statustexts.append((now, msg.severity, text.rstrip("\x00")))
                del self.statustexts[:-100]
        for listener in self.listeners:
            listener(msg, now)

    def signing_drops(self):
        """Messages dropped for their signature, by reason (None: this end does not sign)."""
        return dict(self.signing.drops) if self.signing is not None else None

    def _tick(self):
        now = self.clock.now_s()
        if self.signing is not None:
            self.signing.refresh()
        if now >= self._next_own_hb and not self.listen_only:
            self._next_own_hb = now + OWN_HEARTBEAT_S
            self.conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)

    def wait_autopilot(self, timeout_s):
        """Block until an autopilot's heartbeat arrives and return its type's name; LinkError after
        ``timeout_s``, SigningMismatch if it signs and this end has no key."""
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
        return self.autopilot.name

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

    # -- sending -------------------------------------------------------------------------
    def may_send(self):
        if self.listen_only:
            raise LinkError("a listen-only client sends nothing to the vehicle")

    def send_statustext(self, severity, text):
        """A STATUSTEXT (MAV_SEVERITY ``severity``) to the autopilot, which logs and forwards it
        to the ground station; ``text`` is cut to the message's 50 characters. Never raises: a
        report that does not go out must not stop what it reports."""
        if self.listen_only:
            return
        try:
            self.conn.mav.statustext_send(severity, text.encode("ascii", "replace")[:50])
        except (OSError, ValueError):
            pass

    def send_command(self, command, params, confirmation=0):
        """One COMMAND_LONG, not waiting for its answer."""
        self.may_send()
        p = list(params) + [0.0] * (7 - len(params))
        self._acks.pop(command, None)
        self.conn.mav.command_long_send(self.target_system or 1, self.target_component, command, confirmation, *p)

    def command(self, command, params, call, feed=None, timeout_s=COMMAND_TIMEOUT_S, tries=COMMAND_TRIES):
        """Send a COMMAND_LONG and wait for its ACK (retransmitting with a rising confirmation);
        :class:`CommandError` naming ``call`` unless the autopilot accepted it."""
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
        if result != M.MAV_RESULT_ACCEPTED:
            raise CommandError(call, result)

    def close(self):
        self.conn.close()
