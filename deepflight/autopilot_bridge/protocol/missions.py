"""The mission protocol, vehicle side: upload, download, clear and the current item of the
three plans (MAVLink's mission microservice; SPEC §4).

Upload (the ground station writes): MISSION_COUNT, then the vehicle asks for each item in
turn with MISSION_REQUEST_INT and the station answers with MISSION_ITEM_INT; after the last
one the vehicle stores the plan and answers MISSION_ACK ACCEPTED. As PX4's mission manager
(PX4-Autopilot dd0e187, ``src/modules/mavlink/mavlink_mission.h`` lines 72-73) the vehicle
asks again for the item it waits for every RETRY_S (0.25 s) and gives the transfer up after
TIMEOUT_S (5 s) without a word from the station. An item out of sequence is not stored (the
vehicle asks again for the one it expects); a count beyond the plan's room
(``plan.MAX_ITEMS``) is refused before any item is asked for (MAV_MISSION_NO_SPACE), and
room is never sized from the count; an item that fails ``plan.check_item`` ends the transfer
with its error. Whatever goes wrong, the plan stored before stays as it was.

Download (the station reads): MISSION_REQUEST_LIST -> MISSION_COUNT, then each
MISSION_REQUEST_INT (or the legacy MISSION_REQUEST) -> MISSION_ITEM_INT, and the station's
MISSION_ACK ends it. MISSION_CLEAR_ALL empties one plan (or all, MAV_MISSION_TYPE_ALL);
MISSION_SET_CURRENT picks the mission item flown next, which MISSION_CURRENT reports.

While the vehicle flies the mission (the navigator's Mission mode), every change of the
current item or of the mission's state is broadcast as MISSION_CURRENT at once, and every
item reached as MISSION_ITEM_REACHED, as PX4's and ArduPilot's mission managers send them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING
from deepflight.autopilot_bridge.plan import MAX_ITEMS, MISSION, PLAN_TYPES, PlanItem, check_item
from deepflight.autopilot_bridge.protocol.wire import M

RETRY_S = 0.25  # ask again for the awaited item after this long
TIMEOUT_S = 5.0  # give an upload up after this long without a word from the station
TYPE_NAMES = {M.MAV_MISSION_TYPE_MISSION: "mission", M.MAV_MISSION_TYPE_FENCE: "fence",
              M.MAV_MISSION_TYPE_RALLY: "rally"}


@dataclass
class Upload:
    """One upload in progress."""

    addr: tuple
    sysid: int
    compid: int
    plan_type: int
    count: int
    items: list = field(default_factory=list)
    last_recv_s: float = 0.0
    last_sent_s: float = 0.0

    @property
    def expected(self) -> int:
        return len(self.items)


class Missions:
    def __init__(self, proto):
        self.proto = proto
        self.upload: Upload | None = None
        self.uploads_done = 0  # counted, for tests and the run log

    @property
    def plan(self):
        return self.proto.ap.plan

    def handlers(self) -> dict:
        return {"MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item_int, "MISSION_ITEM": self._on_item,
                "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
                "MISSION_REQUEST": self._on_request, "MISSION_ACK": lambda msg, addr: None,
                "MISSION_CLEAR_ALL": self._on_clear_all, "MISSION_SET_CURRENT": self._on_set_current}

    # -- answers --------------------------------------------------------------------------
    def _ack(self, addr, msg, result: int, plan_type: int) -> None:
        self.proto.reply(addr, self.proto.enc.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                                 result, plan_type))

    def _request(self, up: Upload) -> None:
        self.proto.reply(up.addr, self.proto.enc.mission_request_int_encode(up.sysid, up.compid, up.expected,
                                                                            up.plan_type))
        up.last_sent_s = self.proto.clock.now_s()

    # -- upload ---------------------------------------------------------------------------
    def _on_count(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        plan_type = getattr(msg, "mission_type", MISSION)
        if plan_type not in PLAN_TYPES:
            return self._ack(addr, msg, M.MAV_MISSION_UNSUPPORTED, plan_type)
        up = self.upload
        if up is not None and (up.addr, up.sysid) != (addr, msg.get_srcSystem()):
            return self._ack(addr, msg, M.MAV_MISSION_DENIED, plan_type)  # another station is uploading
        if msg.count > MAX_ITEMS[plan_type]:
            self.upload = None
            self.proto.statustext(MAV_SEVERITY_WARNING, "Mission upload refused: %d items, room for %d"
                                  % (msg.count, MAX_ITEMS[plan_type]))
            return self._ack(addr, msg, M.MAV_MISSION_NO_SPACE, plan_type)
        if msg.count == 0:
            self.upload = None
            self.plan.clear(plan_type)
            return self._ack(addr, msg, M.MAV_MISSION_ACCEPTED, plan_type)
        now = self.proto.clock.now_s()
        self.upload = Upload(addr, msg.get_srcSystem(), msg.get_srcComponent(), plan_type, msg.count,
                             last_recv_s=now)
        self._request(self.upload)

    def _on_item(self, msg, addr) -> None:
        """The legacy float item: the same as MISSION_ITEM_INT, its degrees scaled to 1e-7."""
        self._take(msg, addr, lambda m: PlanItem(
            m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3, m.param4,
            int(round(m.x * 1e7)) if m.frame in _DEGREE_FRAMES else int(m.x),
            int(round(m.y * 1e7)) if m.frame in _DEGREE_FRAMES else int(m.y), m.z,
            getattr(m, "mission_type", MISSION)))

    def _on_item_int(self, msg, addr) -> None:
        self._take(msg, addr, PlanItem.from_message)

    def _take(self, msg, addr, to_item) -> None:
        if not self.proto.for_me(msg):
            return
        up = self.upload
        if up is None or (up.addr, up.sysid) != (addr, msg.get_srcSystem()) \
                or getattr(msg, "mission_type", MISSION) != up.plan_type:
            return  # not part of an upload: a stray or a flood, dropped unanswered
        up.last_recv_s = self.proto.clock.now_s()
        if msg.seq != up.expected:
            return self._request(up)  # a repeat or a gap: ask again for the one awaited
        item = to_item(msg)
        result = check_item(item, up.plan_type)
        if result != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            self.proto.statustext(MAV_SEVERITY_WARNING, "Mission item %d refused (%s)" % (
                item.seq, M.enums["MAV_MISSION_RESULT"][result].name))
            return self._ack(addr, msg, result, up.plan_type)
        up.items.append(item)
        if up.expected < up.count:
            return self._request(up)
        self.upload = None
        self.plan.store(up.plan_type, tuple(up.items))
        self.uploads_done += 1
        self.proto.statustext(MAV_SEVERITY_INFO, "%s uploaded: %d items" % (
            TYPE_NAMES[up.plan_type].capitalize(), up.count))
        self._ack(addr, msg, M.MAV_MISSION_ACCEPTED, up.plan_type)
        if up.plan_type == MISSION:
            self.proto.broadcast(self.proto.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))

    def tick(self, now: float) -> None:
        """Retries and the timeout of an upload in progress."""
        up = self.upload
        if up is None:
            return
        if now - up.last_recv_s > TIMEOUT_S:
            self.upload = None
            self.proto.statustext(MAV_SEVERITY_WARNING, "Mission upload timed out at item %d of %d"
                                  % (up.expected, up.count))
            self.proto.reply(up.addr, self.proto.enc.mission_ack_encode(
                up.sysid, up.compid, M.MAV_MISSION_OPERATION_CANCELLED, up.plan_type))
        elif now - up.last_sent_s > RETRY_S:
            self._request(up)

    # -- download, clear, current ---------------------------------------------------------
    def _on_request_list(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        plan_type = getattr(msg, "mission_type", MISSION)
        if plan_type not in PLAN_TYPES:
            return self._ack(addr, msg, M.MAV_MISSION_UNSUPPORTED, plan_type)
        self.proto.reply(addr, self.proto.enc.mission_count_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), len(self.plan.items[plan_type]), plan_type))

    def _on_request(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        plan_type = getattr(msg, "mission_type", MISSION)
        items = self.plan.items.get(plan_type)
        if items is None:
            return self._ack(addr, msg, M.MAV_MISSION_UNSUPPORTED, plan_type)
        if not 0 <= msg.seq < len(items):
            return self._ack(addr, msg, M.MAV_MISSION_INVALID_SEQUENCE, plan_type)
        it = items[msg.seq]
        self.proto.reply(addr, self.proto.enc.mission_item_int_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command,
            int(plan_type == MISSION and it.seq == self.plan.current_seq), it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, plan_type))

    def _on_clear_all(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        plan_type = getattr(msg, "mission_type", MISSION)
        types = PLAN_TYPES if plan_type == M.MAV_MISSION_TYPE_ALL else (plan_type,)
        if not set(types) <= set(PLAN_TYPES):
            return self._ack(addr, msg, M.MAV_MISSION_UNSUPPORTED, plan_type)
        for t in types:
            self.plan.clear(t)
        self._ack(addr, msg, M.MAV_MISSION_ACCEPTED, plan_type)

    def _on_set_current(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        if not 0 <= msg.seq < len(self.plan.mission):
            self.proto.statustext(MAV_SEVERITY_WARNING, "Mission item %d does not exist (%d items)"
                                  % (msg.seq, len(self.plan.mission)))
            return
        self.plan.set_current(msg.seq)
        self.proto.ap.navigator.mission.restart_item()
        self.on_current(msg.seq)  # answered even when the item was already the current one

    # -- what the flight reports (Plan.listeners) ---------------------------------------------
    def on_current(self, seq: int) -> None:
        self.proto.broadcast(self.proto.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))

    def on_stored(self, plan_type: int) -> None:
        pass  # the upload's own MISSION_ACK and MISSION_CURRENT say it (_take)

    def on_reached(self, seq: int) -> None:
        text = self.proto.personality.ITEM_REACHED_TEXT
        if text:
            self.proto.statustext(MAV_SEVERITY_INFO, text.format(seq=seq))
        self.proto.broadcast(self.proto.enc.mission_item_reached_encode(seq))


_DEGREE_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
