"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE.

The values live in the autopilot's :class:`~deepflight.autopilot_bridge.params.ParamStore`
(with the personality's INT32 encoding); this part only speaks the messages.
"""
from __future__ import annotations

from deepflight.autopilot_bridge.protocol.wire import json_num
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_WARNING

STATUSTEXT_MAX = 50  # STATUSTEXT.text


class Parameters:
    def __init__(self, proto):
        self.proto = proto
        self.ap = proto.ap

    def handlers(self) -> dict:
        return {"PARAM_REQUEST_LIST": self._on_request_list, "PARAM_REQUEST_READ": self._on_request_read,
                "PARAM_SET": self._on_set}

    def value_message(self, name: str):
        store = self.ap.params
        value, ptype = store.wire(name)
        return self.proto.enc.param_value_encode(name.encode("ascii"), value, ptype, len(store), store.index_of(name))

    def _on_request_list(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        for spec in self.ap.params.specs:
            self.proto.reply(addr, self.value_message(spec.name))

    def _on_request_read(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        store = self.ap.params
        if msg.param_index >= 0:
            if msg.param_index < len(store):
                self.proto.reply(addr, self.value_message(store.specs[msg.param_index].name))
            return
        name = param_name(msg.param_id)
        if store.spec(name) is not None:
            self.proto.reply(addr, self.value_message(name))

    def _on_set(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        name = param_name(msg.param_id)
        if self.ap.params.spec(name) is None:
            return  # as PX4: unknown names get no answer
        ok, why = self.ap.params.set_wire(name, msg.param_value, msg.param_type)
        if not ok:
            self.ap.say(MAV_SEVERITY_WARNING, f"Param set rejected: {why}"[:STATUSTEXT_MAX], kind="param_" + name)
        self.proto.broadcast(self.value_message(name))  # the value now in force: the echo, or the old one
        self.proto.on_event("param", name=name, ok=ok, value=json_num(self.ap.params.value(name)))


def param_name(raw) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
