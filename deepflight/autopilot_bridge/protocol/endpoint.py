"""The vehicle's MAVLink endpoint: one datagram in, handlers called, messages out.

:class:`VehicleProtocol` owns what every part shares: the encoder (and its signing), the
per-peer parsers, the counters, the peers and the vehicle state of the last tick. The
parts each own one concern and register the messages they handle:
``commands`` (COMMAND_LONG/INT, the ACK cache, one handler per MAV_CMD), ``setpoints``
(SET_POSITION_TARGET_LOCAL_NED), ``parameters`` (the parameter protocol), ``services``
(missions, TIMESYNC) and ``streams`` (the telemetry, one function per message, and their
schedule).

Robustness: every datagram is parsed on its own (a truncated message never bleeds into
the next), bad CRCs and unknown ids are counted and dropped, messages for other system
ids are ignored, and a handler that raises is counted, never propagated.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from deepflight.link import frames
from deepflight.autopilot_bridge.protocol.commands import Commands
from deepflight.autopilot_bridge.protocol.parameters import Parameters
from deepflight.autopilot_bridge.protocol.missions import Missions
from deepflight.autopilot_bridge.protocol.services import Services
from deepflight.autopilot_bridge.protocol.setpoints import Setpoints
from deepflight.autopilot_bridge.protocol.streams import StreamSchedule
from deepflight.autopilot_bridge.protocol.wire import M
from deepflight.autopilot_bridge.vehicle import Autopilot
from deepflight.sim.vehicle import VehicleState

PEER_TIMEOUT_S = 10.0
MAX_PARSERS = 256  # per-address parsers kept; beyond, they are all dropped (an address flood)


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
    stale_setpoints: int = 0  # dropped: stamped earlier than the newest taken (duplicated or reordered)
    commands: int = 0
    by_type: dict = field(default_factory=dict)


class VehicleProtocol:
    """The vehicle's MAVLink endpoint logic: one instance per simulated vehicle."""

    def __init__(self, autopilot: Autopilot, clock, send, broadcast, sysid: int = 1,
                 origin: frames.GeoOrigin = frames.GeoOrigin(), on_event=None, signing=None):
        """``signing``: a :class:`~deepflight.link.signing.LinkSigning` (SPEC §5):
        everything sent is signed and everything decoded must be; None: no signing."""
        self.ap = autopilot
        self.personality = autopilot.personality
        self.clock = clock
        self.sysid = sysid
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.origin = origin
        self._send, self._broadcast = send, broadcast
        self.on_event = on_event or (lambda kind, **kw: None)
        self.enc = M.MAVLink(None, srcSystem=sysid, srcComponent=self.compid)
        self.signing = signing
        if signing is not None:
            signing.attach(self.enc)
        self._parsers: dict = {}
        self.counters = Counters()
        self.state: VehicleState | None = None
        self.peers: dict = {}  # addr -> last heard (simulated s)
        self.streams = StreamSchedule(self)
        self.commands = Commands(self)
        self.setpoints = Setpoints(self)
        self.parameters = Parameters(self)
        self.services = Services(self)
        self.missions = Missions(self)
        autopilot.plan.origin = origin
        autopilot.plan.listeners.append(self.missions)
        self._handlers = {"HEARTBEAT": lambda msg, addr: None}  # clients' heartbeats only keep the peer alive
        for part in (self.commands, self.setpoints, self.parameters, self.services, self.missions):
            self._handlers.update(part.handlers())

    # -- time ---------------------------------------------------------------------------
    def boot_ms(self) -> int:
        return int(self.clock.now_s() * 1000) & 0xFFFFFFFF

    def boot_us(self) -> int:
        return int(self.clock.now_s() * 1e6)

    # -- output -------------------------------------------------------------------------
    def broadcast(self, msg) -> None:
        self._broadcast(msg.pack(self.enc))

    def reply(self, addr, msg) -> None:
        self._send(msg.pack(self.enc), addr)

    def statustext(self, severity: int, text: str) -> None:
        self.broadcast(self.enc.statustext_encode(severity, text.encode("ascii", "replace")[:50]))
        self.on_event("statustext", severity=severity, text=text)

    def message(self, mid: int):
        """The MAVLink message ``mid`` describing the vehicle now (KeyError: not one it sends)."""
        return self.streams.message(mid)

    def heartbeat(self):
        return self.streams.message(M.MAVLINK_MSG_ID_HEARTBEAT)

    # -- input --------------------------------------------------------------------------
    def handle_datagram(self, data: bytes, addr) -> None:
        """Decode one UDP datagram from ``addr`` and act on every message in it."""
        c = self.counters
        c.datagrams += 1
        parser = self._parsers.get(addr)
        if parser is None:
            if len(self._parsers) > MAX_PARSERS:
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
                self.on_event("handler_error", message=name, error=repr(exc))

    def for_me(self, msg) -> bool:
        """Whether ``msg`` is addressed to this vehicle (system and component, or broadcast)."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, self.compid):
            self.counters.foreign += 1
            return False
        return True

    # -- the tick -----------------------------------------------------------------------
    def tick(self, s: VehicleState) -> None:
        """After a physics tick: send the streams that are due, and a setpoint's reflection."""
        self.state = s
        now = s.t_s
        if self.signing is not None:
            self.signing.refresh()
        if self.setpoints.dirty:
            self.setpoints.dirty = False
            self.broadcast(self.message(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED))
        self.streams.send_due(now)
        self.missions.tick(now)
        if len(self.peers) > 0 and int(now * 10) % 10 == 0:
            for addr in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT_S]:
                del self.peers[addr]

    def reset_schedule(self) -> None:
        self.streams.reset(self.clock.now_s())
