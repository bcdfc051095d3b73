"""The ArduCopter personality: heartbeat, mode numbers, GUIDED takeoff, velocity and GUID_TIMEOUT."""
import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

ACCEPTED, FAILED = 0, 4  # ArduCopter answers a command it cannot carry out FAILED
STABILIZE, GUIDED, LOITER, LAND = 0, 4, 5, 9


@pytest.mark.slow
def test_guided_flow(vehicle_factory):
    v, c = vehicle_factory("--autopilot", "ardupilot")
    hb = c.recv("HEARTBEAT")
    assert (hb.autopilot, hb.type, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR, STABILIZE)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 42).result == FAILED  # no such mode here ("No such mode 42")
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED).result == ACCEPTED
    assert c.recv("HEARTBEAT", cond=lambda m: m.custom_mode == GUIDED) is not None
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    # ArduCopter needs the altitude
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan).result == FAILED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.5).result == ACCEPTED  # param7: metres above home
    g = c.wait_until(lambda m: m.relative_alt > 2400, 20, "GLOBAL_POSITION_INT")
    assert g is not None
    time.sleep(1.0 / v.speed)
    g = c.recv("GLOBAL_POSITION_INT")
    assert g.relative_alt == pytest.approx(2500, abs=100)
    assert c.recv("HEARTBEAT").custom_mode == GUIDED  # takeoff stays in GUIDED
    # Heading-relative velocity in MAV_FRAME_BODY_OFFSET_NED: forward 1 m/s, facing north.
    lp0 = c.recv("LOCAL_POSITION_NED")
    t_stop = None
    t_end = time.monotonic() + 2.0 / v.speed
    while time.monotonic() < t_end:
        c.setpoint(forward=1.0, frame=M.MAV_FRAME_BODY_OFFSET_NED, mask=0b0000111111000111)
        time.sleep(0.02)
    c.drain()
    lp1 = c.recv("LOCAL_POSITION_NED")
    assert lp1.vx == pytest.approx(1.0, abs=0.15) and lp1.x > lp0.x + 1.0
    t_stop = lp1.time_boot_ms / 1000
    # No new velocity command: still moving for < 3 s (GUID_TIMEOUT), then stopped, still GUIDED.
    mid = c.wait_until(lambda m: m.time_boot_ms / 1000 > t_stop + 2.0, 10, "LOCAL_POSITION_NED")
    assert mid.vx > 0.8
    late = c.wait_until(lambda m: m.time_boot_ms / 1000 > t_stop + 5.0, 10, "LOCAL_POSITION_NED")
    assert abs(late.vx) < 0.15 and abs(late.vy) < 0.15
    assert c.recv("HEARTBEAT").custom_mode == GUIDED
    # LAND: descends, lands and disarms.
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, LAND).result == ACCEPTED
    hb = c.wait_until(lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 30)
    assert hb is not None and hb.custom_mode == LAND
    assert c.recv("GLOBAL_POSITION_INT").relative_alt < 200
