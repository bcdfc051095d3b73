"""A ground station that records what it hears, for the mode-transition tests (docs/MODES.md).

:class:`Gcs` wraps the raw pymavlink :class:`~sitl_helpers.Client`: every message it reads
updates the newest heartbeat, position and landed state, and every STATUSTEXT is kept, so a
test can ask "which mode, which ACK result, which words" without caring in which order the
vehicle sent them (it says why before it answers).
"""
import json
import math
import time

from pymavlink.dialects.v20 import common as M

from deepflight.link.modes import px4_custom_mode

NAN = math.nan
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE = 21196
# PX4 custom modes
HOLD, TAKEOFF, LAND, RTL, MISSION = (px4_custom_mode(4, s) for s in (3, 2, 6, 5, 4))
OFFBOARD, POSCTL = px4_custom_mode(6), px4_custom_mode(3)
# ArduCopter mode numbers
STABILIZE, AUTO, GUIDED, LOITER, CRTL, CLAND = 0, 3, 4, 5, 6, 9


class Gcs:
    def __init__(self, client):
        self.c = client
        self.mav = client.mav
        self.texts = []
        self.hb = None
        self.pos = None  # LOCAL_POSITION_NED
        self.landed = None  # MAV_LANDED_STATE
        self.modes = []  # every heartbeat's custom_mode, in order
        self.reached = []  # every MISSION_ITEM_REACHED's seq, in order
        self.current = []  # every MISSION_CURRENT's (seq, mission_state), in order
        self._last_sp = 0.0
        self.stream = None  # a setpoint dict sent at ~20 Hz of wall time while pumping
        # 10 Hz: see each mode
        assert self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 100000) == ACCEPTED

    # -- receiving ----------------------------------------------------------------------
    def _take(self, m):
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.hb = m
            self.modes.append(m.custom_mode)
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
        elif kind == "LOCAL_POSITION_NED":
            self.pos = m
        elif kind == "EXTENDED_SYS_STATE":
            self.landed = m.landed_state
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        elif kind == "MISSION_CURRENT":
            self.current.append((m.seq, m.mission_state))

    def pump(self, timeout, until=None):
        """Read for up to ``timeout`` s (streaming setpoints if asked); True once ``until()``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.stream is not None and time.monotonic() - self._last_sp > 0.05:
                self.c.setpoint(**self.stream)
                self._last_sp = time.monotonic()
            m = self.c.conn.recv_match(blocking=True, timeout=0.02)
            if m is not None:
                self._take(m)
            if until is not None and until():
                return True
        return until is None

    def said(self, words, timeout=3.0):
        """True when a STATUSTEXT containing ``words`` arrived (or arrives within ``timeout``)."""
        return self.pump(timeout, lambda: any(words in t for t in self.texts))

    def wait_mode(self, mode, timeout=10.0):
        return self.pump(timeout, lambda: self.hb is not None and self.hb.custom_mode == mode)

    @property
    def mode(self):
        return self.hb.custom_mode if self.hb is not None else None

    @property
    def armed(self):
        return bool(self.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def up_m(self):
        return -self.pos.z

    # -- commanding ---------------------------------------------------------------------
    def command(self, command, *params, timeout=3.0):
        """COMMAND_LONG; returns the ACK's result (None: no answer), reading everything meanwhile."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)
        ack = {}

        def got():
            return "r" in ack

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not got():
            if self.stream is not None and time.monotonic() - self._last_sp > 0.05:
                self.c.setpoint(**self.stream)
                self._last_sp = time.monotonic()
            m = self.c.conn.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                ack["r"] = m.result
            else:
                self._take(m)
        return ack.get("r")

    def px4_mode(self, main, sub=0):
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def copter_mode(self, number):
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, number)

    def arm(self, force=False):
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE if force else 0)

    def disarm(self, force=False):
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE if force else 0)

    def takeoff_px4(self):
        return self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)

    def takeoff_copter(self, alt):
        return self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)

    # -- common flights -----------------------------------------------------------------
    def px4_airborne(self):
        """Armed, taken off to MIS_TAKEOFF_ALT (2 m), back in Hold."""
        assert self.arm() == ACCEPTED
        assert self.takeoff_px4() == ACCEPTED
        assert self.pump(30, lambda: self.mode == HOLD and self.pos is not None and self.up_m > 1.9), \
            "the takeoff did not end in Hold"

    def copter_airborne(self, alt=2.0):
        assert self.copter_mode(GUIDED) == ACCEPTED
        assert self.arm() == ACCEPTED
        assert self.takeoff_copter(alt) == ACCEPTED
        assert self.pump(30, lambda: self.pos is not None and self.up_m > alt - 0.1), "the takeoff never ended"

    def set_param(self, name, value, int_param=False):
        """PARAM_SET and wait for the echo: REAL32, or (ArduPilot only) an INT32 cast to float."""
        ptype = M.MAV_PARAM_TYPE_INT32 if int_param else M.MAV_PARAM_TYPE_REAL32
        self.mav.param_set_send(1, 1, name.encode(), float(value), ptype)
        got = {}

        def echo():
            return "v" in got

        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not echo():
            m = self.c.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                got["v"] = m.param_value
            else:
                self._take(m)
        assert echo(), f"no echo for {name}"


def scene(tmp_path, obstacles=(), start=(0, 0, 0)):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"obstacles": [list(o) for o in obstacles], "start": list(start)}))
    return str(path)
