"""The small services: TIMESYNC (the mission protocol is ``missions.py``)."""
from __future__ import annotations


class Services:
    def __init__(self, proto):
        self.proto = proto

    def handlers(self) -> dict:
        return {"TIMESYNC": self._on_timesync}

    def _on_timesync(self, msg, addr) -> None:
        if msg.tc1 == 0:
            # tc1 = 0 marks a request, so the answer never says 0, even at boot.
            self.proto.reply(addr, self.proto.enc.timesync_encode(max(1, int(self.proto.clock.now_s() * 1e9)),
                                                                  msg.ts1))
