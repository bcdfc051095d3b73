"""A mode commanded during the takeoff climb ends the takeoff and stands (SPEC §4, issue 11).

PX4's commander ends AUTO.TAKEOFF as soon as another mode is selected; the switch to Hold at
the takeoff altitude happens only while the vehicle is still in Takeoff. MAVSDK scripts
routinely start offboard while the vehicle is still climbing, so these tests start it (and
Hold, Land, RTL) at several heights of the climb, over real UDP against ``deepflight sitl``.

Real time only promises order, not exact latencies, so the tests assert modes, the absence
of "Takeoff complete", and directions of motion; every wait is generous.
"""
import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

from deepflight.link.modes import px4_custom_mode

LOITER = px4_custom_mode(4, 3)
TAKEOFF = px4_custom_mode(4, 2)
LAND = px4_custom_mode(4, 6)
RTL = px4_custom_mode(4, 5)
OFFBOARD = px4_custom_mode(6)
ACCEPTED = 0
TAKEOFF_ALT_M = 2.0  # MIS_TAKEOFF_ALT's default
# Simulated seconds per wall second: slow enough that the climb from 1.5 m to 2.0 m (about
# 1.1 simulated s at MPC_TKO_SPEED with the altitude gain) outlasts the command's round trip
# by a wide margin even on a loaded machine.
SPEED = 2.0


def _climb_to(c, height_m):
    """Arm, take off to MIS_TAKEOFF_ALT, and return the first position at or above ``height_m``."""
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == ACCEPTED
    assert c.wait_until(lambda m: m.custom_mode == TAKEOFF, 5) is not None
    g = c.wait_until(lambda m: m.relative_alt / 1000 >= height_m, 20, "GLOBAL_POSITION_INT")
    assert g is not None, f"the climb never reached {height_m} m"
    assert g.relative_alt / 1000 < TAKEOFF_ALT_M - 0.1, "the climb was already over"
    return g


class _Watch:
    """Feeds setpoints at ~20 Hz of simulated time and records modes, texts and positions."""

    def __init__(self, c, setpoint=None):
        self.c, self.setpoint = c, setpoint
        self.modes, self.texts, self.positions = [], [], []
        self._last = 0.0

    def run(self, sim_s):
        t_end = time.monotonic() + sim_s / SPEED
        while time.monotonic() < t_end:
            if self.setpoint is not None and time.monotonic() - self._last > 0.05 / SPEED:
                self.c.setpoint(**self.setpoint)
                self._last = time.monotonic()
            m = self.c.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT", "LOCAL_POSITION_NED"], blocking=True,
                                       timeout=0.01)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                self.modes.append(m.custom_mode)
            elif m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
            else:
                self.positions.append((m.x, m.y, -m.z))
        return self


@pytest.mark.slow
@pytest.mark.parametrize("height_m", [0.5, 1.0, 1.5])
def test_offboard_started_during_the_climb_stands(vehicle_factory, height_m):
    """MAVSDK's sequence (one setpoint, OFFBOARD at once, then a 20 Hz stream) mid-climb: the
    vehicle stays in OFFBOARD and flies the setpoints; it never switches to Hold."""
    v, c = vehicle_factory(speed=SPEED)
    # 10 Hz: see each mode
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 100000).result == ACCEPTED
    _climb_to(c, height_m)
    c.setpoint(forward=1.0)
    ack = c.command(M.MAV_CMD_DO_SET_MODE, 1, 6)
    assert ack is not None and ack.result == ACCEPTED
    # 4 simulated seconds: well past when the takeoff would have ended and switched to Hold.
    w = _Watch(c, {"forward": 1.0}).run(4.0)
    assert w.modes and all(m == OFFBOARD for m in w.modes[2:]), [hex(m) for m in w.modes]
    assert w.modes[-1] == OFFBOARD
    assert not [t for t in w.texts if "Takeoff complete" in t], w.texts
    (x0, y0, _), (x1, y1, z1) = w.positions[0], w.positions[-1]
    assert x1 - x0 > 1.0 and abs(y1 - y0) < 0.5, (w.positions[0], w.positions[-1])  # forward is north
    # The setpoint leaves the climb rate at 0: it holds about where offboard began, rather
    # than finishing the climb to the takeoff altitude.
    assert z1 < height_m + 0.45, w.positions[-1]


@pytest.mark.slow
@pytest.mark.parametrize("mode,name", [(LOITER, "hold"), (LAND, "land"), (RTL, "rtl")])
def test_other_modes_commanded_during_the_climb_stand(vehicle_factory, mode, name):
    """Hold, Land and RTL commanded at 1 m of the climb end the takeoff: no later switch to
    Hold at the takeoff altitude, and the vehicle never climbs on to it."""
    v, c = vehicle_factory(speed=SPEED)
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 100000).result == ACCEPTED
    _climb_to(c, 1.0)
    main, sub = mode >> 16 & 0xFF, mode >> 24 & 0xFF
    ack = c.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)
    assert ack is not None and ack.result == ACCEPTED
    w = _Watch(c).run(3.0)
    assert not [t for t in w.texts if "Takeoff complete" in t], w.texts
    assert TAKEOFF not in w.modes[2:], [hex(m) for m in w.modes]
    top = max(p[2] for p in w.positions)
    assert top < TAKEOFF_ALT_M - 0.3, top
    if name == "hold":
        assert all(m == LOITER for m in w.modes[2:]) and w.modes[-1] == LOITER
    elif name == "land":
        assert all(m == LAND for m in w.modes[2:])
        assert w.positions[-1][2] < w.positions[0][2] - 0.3  # going down
    else:  # at home already: RTL lands where it is (PX4 reports AUTO.LAND then)
        assert w.modes[-1] in (RTL, LAND) and LOITER not in w.modes[2:]
