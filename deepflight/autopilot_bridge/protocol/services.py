"""The small services: TIMESYNC, and a companion's STATUSTEXT (the mission protocol is ``missions.py``).

A STATUSTEXT from another component (the onboard runner saying why it hovers) goes into the
run log as a ``companion_statustext`` event, as PX4 and ArduPilot log and forward what a
companion computer reports."""
from __future__ import annotations


class Services:
    def __init__(self, proto):
        self.proto = proto

    def handlers(self) -> dict:
        return {"TIMESYNC": self._on_timesync, "STATUSTEXT": self._on_statustext}

    def _on_statustext(self, msg, addr) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        self.proto.on_event("companion_statustext", severity=msg.severity, text=text.rstrip("\x00"),
                            system=msg.get_srcSystem(), component=msg.get_srcComponent())

    def _on_timesync(self, msg, addr) -> None:
        if msg.tc1 == 0:
            # tc1 = 0 marks a request, so the answer never says 0, even at boot.
            self.proto.reply(addr, self.proto.enc.timesync_encode(max(1, int(self.proto.clock.now_s() * 1e9)),
                                                                  msg.ts1))
