"""The small services: the mission protocol (this vehicle has no mission) and TIMESYNC."""
from __future__ import annotations

from deepflight.autopilot_bridge.protocol.wire import M


class Services:
    def __init__(self, proto):
        self.proto = proto

    def handlers(self) -> dict:
        return {"MISSION_REQUEST_LIST": self._on_mission_request_list,
                "MISSION_CLEAR_ALL": self._on_mission_clear_all, "TIMESYNC": self._on_timesync}

    def _on_mission_request_list(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        self.proto.reply(addr, self.proto.enc.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                                   getattr(msg, "mission_type", 0)))

    def _on_mission_clear_all(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        self.proto.reply(addr, self.proto.enc.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                                 M.MAV_MISSION_ACCEPTED,
                                                                 getattr(msg, "mission_type", 0)))

    def _on_timesync(self, msg, addr) -> None:
        if msg.tc1 == 0:
            # tc1 = 0 marks a request, so the answer never says 0, even at boot.
            self.proto.reply(addr, self.proto.enc.timesync_encode(max(1, int(self.proto.clock.now_s() * 1e9)),
                                                                  msg.ts1))
