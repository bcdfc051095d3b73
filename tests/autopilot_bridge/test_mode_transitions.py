"""Every row of docs/MODES.md over real UDP against ``deepflight sitl`` (issue 11).

Each test flies one scenario and checks the rows it passes through (the row ids are the
table's): the mode in the heartbeat, the COMMAND_ACK result and the STATUSTEXT. The vehicle
runs faster than real time; positions are checked only as "climbed", "went home",
"landed", never as exact distances, and every wait is generous.
"""
import math

import pytest
from pymavlink.dialects.v20 import common as M

from mode_helpers import (ACCEPTED, AUTO, CLAND, CRTL, DENIED, FAILED, GUIDED, HOLD, LAND, LOITER,
                          OFFBOARD, POSCTL, RTL, STABILIZE, TAKEOFF, TEMPORARILY_REJECTED, Gcs, scene)

pytestmark = pytest.mark.slow
SPEED = 4.0


@pytest.fixture
def px4(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path), speed=SPEED)
    return Gcs(c)


@pytest.fixture
def copter(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--autopilot", "ardupilot", "--obstacles", scene(tmp_path), speed=SPEED)
    return Gcs(c)


# -- PX4 ---------------------------------------------------------------------------------
def test_px4_ground_rows(px4):
    g = px4
    assert g.pump(5, lambda: g.mode == HOLD)  # P1: boots in Hold
    assert g.takeoff_px4() == TEMPORARILY_REJECTED and g.said("Takeoff denied: disarmed")  # P2
    # P3
    assert g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == TEMPORARILY_REJECTED and \
        g.said("Switching to Return is currently not possible")
    assert g.px4_mode(4, 4) == TEMPORARILY_REJECTED and g.said("Switching to Mission is currently not possible")  # P4
    for main, name in ((2, "Altitude"), (1, "Manual"), (7, "Stabilized"), (5, "Acro")):  # P5
        assert g.px4_mode(main) == TEMPORARILY_REJECTED, name
        assert g.said(f"Switching to {name} is currently not possible"), name
    assert g.px4_mode(4, 7) == TEMPORARILY_REJECTED and g.said("Unsupported auto mode")  # P6 (7: reserved)
    assert g.px4_mode(4, 8) == TEMPORARILY_REJECTED and g.said("Switching to Follow Target is currently")  # P5
    assert g.px4_mode(9) == DENIED and g.said("no such mode")  # P7
    assert g.pump(1) and g.mode == HOLD  # none of them changed the mode
    # P8: Land on the ground is accepted (PX4 always allows Land) and Land does not arm
    assert g.command(M.MAV_CMD_NAV_LAND) == ACCEPTED and g.wait_mode(LAND)
    assert g.arm() == TEMPORARILY_REJECTED and g.said("Arming denied: mode not suitable for arming")
    assert g.px4_mode(4, 3) == ACCEPTED and g.wait_mode(HOLD)
    # P9: arming in Hold on the ground
    assert g.arm() == ACCEPTED and g.said("Armed by external command") and g.pump(3, lambda: g.armed)
    # P10: the takeoff climbs in Takeoff and ends in Hold
    assert g.takeoff_px4() == ACCEPTED and g.said("Takeoff to 2.0 m") and g.wait_mode(TAKEOFF)
    assert g.wait_mode(HOLD, 30) and g.said("Takeoff complete, holding")
    assert g.up_m > 1.8


def test_px4_air_rows(px4):
    g = px4
    g.px4_airborne()
    # P11: disarming in the air is refused unless forced
    assert g.disarm() == TEMPORARILY_REJECTED and g.said("Disarming denied: not landed")
    assert g.pump(1) and g.armed
    # P12: Offboard without a setpoint stream: DENIED (SPEC §4), with PX4's words
    assert g.px4_mode(6) == DENIED and g.said("Switching to Offboard is currently not possible")
    assert g.mode == HOLD
    # P13: with a live stream, Offboard; P14: the stream stops: Hold after COM_OF_LOSS_T
    g.stream = {"forward": 0.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED and g.wait_mode(OFFBOARD)
    g.stream = None
    assert g.wait_mode(HOLD, 10) and g.said("Failsafe: no offboard setpoints, holding")
    # P15: Position (with centred sticks) holds
    assert g.px4_mode(3) == ACCEPTED and g.wait_mode(POSCTL)
    z = g.up_m
    assert g.pump(2) and abs(g.up_m - z) < 0.3 and g.mode == POSCTL
    # P16: Takeoff in the air above MIS_TAKEOFF_ALT: accepted, nothing to climb, back to Hold
    g.stream = {"forward": 0.0, "down": -1.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED and g.wait_mode(OFFBOARD)
    assert g.pump(10, lambda: g.up_m > 3.0)
    g.stream = None
    assert g.px4_mode(4, 3) == ACCEPTED and g.wait_mode(HOLD)
    assert g.takeoff_px4() == ACCEPTED and g.said("Already higher than takeoff altitude")
    assert g.wait_mode(HOLD, 10) and g.up_m > 2.7
    # P17: NAV_LAND: Land, announced
    assert g.command(M.MAV_CMD_NAV_LAND) == ACCEPTED and g.said("Landing at current position") and g.wait_mode(LAND)
    assert g.pump(20, lambda: g.up_m < 1.5)  # descending, below MIS_TAKEOFF_ALT now
    # P18: a new takeoff during the landing climbs back to MIS_TAKEOFF_ALT and holds
    assert g.takeoff_px4() == ACCEPTED and g.wait_mode(TAKEOFF)
    assert g.wait_mode(HOLD, 30) and g.said("Takeoff complete, holding") and g.up_m > 1.8
    # P19: Hold during a landing stops the descent
    assert g.command(M.MAV_CMD_NAV_LAND) == ACCEPTED and g.pump(10, lambda: g.up_m < 1.4)
    assert g.px4_mode(4, 3) == ACCEPTED and g.wait_mode(HOLD)
    z = g.up_m
    assert g.pump(2) and g.up_m > z - 0.2 and g.mode == HOLD
    # P20: Offboard during a landing (stream live)
    assert g.command(M.MAV_CMD_NAV_LAND) == ACCEPTED and g.wait_mode(LAND)
    g.stream = {"forward": 0.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED and g.wait_mode(OFFBOARD)
    z = g.up_m
    assert g.pump(2) and abs(g.up_m - z) < 0.3
    g.stream = None
    # P21: the landing touches down, the vehicle disarms after COM_DISARM_LAND and is in Hold
    assert g.command(M.MAV_CMD_NAV_LAND) == ACCEPTED
    assert g.said("Landing detected", 40)
    assert g.said("Disarmed by auto disarm on land", 15) and g.pump(3, lambda: not g.armed)
    assert g.pump(2, lambda: g.mode == HOLD)


def test_px4_forced_disarm_in_the_air_falls(px4):
    g = px4
    g.px4_airborne()
    assert g.disarm(force=True) == ACCEPTED and g.said("Disarmed by external command")  # P22
    assert g.pump(3, lambda: not g.armed)
    assert g.pump(20, lambda: g.up_m < 0.3)  # motors off: it falls


def test_px4_rtl_climbs_returns_descends_and_lands(px4):
    g = px4
    g.set_param("RTL_RETURN_ALT", 5.0)
    g.set_param("RTL_DESCEND_ALT", 3.0)
    g.px4_airborne()
    # fly 15 m north (beyond RTL_MIN_DIST, so the return cone does not lower the altitude)
    g.stream = {"forward": 3.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED
    assert g.pump(30, lambda: g.pos.x > 15.0)
    g.stream = None
    # P23: NAV_RETURN_TO_LAUNCH: RTL, announced; climbs to RTL_RETURN_ALT before returning
    assert g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED and g.said("Returning to launch") and g.wait_mode(RTL)
    assert g.pump(20, lambda: g.up_m > 4.8)
    assert g.pos.x > 12.0  # climbed before it returned
    assert g.pump(40, lambda: math.hypot(g.pos.x, g.pos.y) < 0.5)
    # P24: at home it descends to RTL_DESCEND_ALT, lands (still RTL) and disarms, then Hold
    assert g.pump(20, lambda: g.up_m < 3.2)
    assert g.mode == RTL
    assert g.said("Landing detected", 40)
    assert all(m == RTL for m in g.modes[-5:]), [hex(m) for m in g.modes[-5:]]
    assert g.said("Disarmed by auto disarm on land", 15) and g.pump(3, lambda: not g.armed)
    assert g.pump(2, lambda: g.mode == HOLD)


def test_px4_rtl_interrupted_by_hold(px4):
    g = px4
    g.set_param("RTL_RETURN_ALT", 4.0)
    g.px4_airborne()
    g.stream = {"forward": 3.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED
    assert g.pump(30, lambda: g.pos.x > 15.0)
    g.stream = None
    assert g.px4_mode(4, 5) == ACCEPTED and g.wait_mode(RTL)  # RTL by DO_SET_MODE: no announcement
    assert g.pump(30, lambda: g.pos.x < 10.0)
    assert g.px4_mode(4, 3) == ACCEPTED and g.wait_mode(HOLD)  # P25
    x, v = g.pos.x, abs(g.pos.vx)
    xs = []
    while len(xs) < 60:  # 3 s
        g.pump(0.05)
        xs.append(g.pos.x)
    # Hold brakes to a stop ahead (PX4: the loiter point "with braking"), never back against the motion
    assert g.mode == HOLD and g.pos.x > 3.0
    assert max(b - a for a, b in zip([x] + xs, xs)) < 0.05  # it was flying towards -x: no step back
    assert x - g.pos.x < v * v / (2 * 4.0) + 0.28 * v + 0.5  # within the braking distance at 4 m/s²


def test_px4_collision_then_arming_refused(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path, [(0.0, 4.0, 0.5)]), speed=SPEED)
    g = Gcs(c)
    g.px4_airborne()
    g.stream = {"forward": 1.0}
    assert g.pump(0.3) and g.px4_mode(6) == ACCEPTED
    assert g.said("collision", 20)
    g.stream = None
    assert g.pump(3, lambda: not g.armed)
    assert g.pump(20, lambda: g.up_m < 0.3)
    # P26: arming refused while the collision has disarmed it, forced or not
    assert g.arm() == TEMPORARILY_REJECTED and g.said("Arming denied: crashed, restart the vehicle")
    assert g.arm(force=True) == TEMPORARILY_REJECTED
    assert g.pump(1) and not g.armed


# -- ArduCopter --------------------------------------------------------------------------
def test_copter_ground_rows(copter):
    g = copter
    assert g.pump(5, lambda: g.mode == STABILIZE)  # C1: boots in STABILIZE
    assert g.arm() == ACCEPTED and g.pump(3, lambda: g.armed)
    # C2: NAV_TAKEOFF outside GUIDED: FAILED
    assert g.takeoff_copter(2.0) == FAILED and g.said("Takeoff denied: mode must be GUIDED")
    assert g.disarm() == ACCEPTED and g.pump(3, lambda: not g.armed)
    # C3: modes ArduCopter has but this vehicle does not fly, no such mode, AUTO without a mission
    assert g.copter_mode(2) == FAILED and g.said("Mode change to ALT_HOLD failed: not simulated")
    assert g.copter_mode(16) == FAILED and g.said("Mode change to POSHOLD failed: not simulated")
    assert g.copter_mode(42) == FAILED and g.said("No such mode 42")  # C4
    assert g.copter_mode(AUTO) == FAILED and g.said("Mode change to AUTO failed: no mission")  # C5
    assert g.pump(1) and g.mode == STABILIZE
    # C6: RTL and LAND on the ground are entered, and they do not arm
    assert g.copter_mode(CRTL) == ACCEPTED and g.wait_mode(CRTL)
    assert g.arm() == FAILED and g.said("Arm: Mode not armable")
    assert g.copter_mode(CLAND) == ACCEPTED and g.wait_mode(CLAND)
    assert g.arm() == FAILED
    # C7: GUIDED, takeoff needs arming first
    assert g.copter_mode(GUIDED) == ACCEPTED and g.wait_mode(GUIDED)
    assert g.takeoff_copter(2.0) == FAILED and g.said("Takeoff denied: disarmed")
    # C8: armed in GUIDED, NAV_TAKEOFF climbs, staying GUIDED; a second one is refused
    assert g.arm() == ACCEPTED and g.takeoff_copter(2.0) == ACCEPTED
    assert g.pump(20, lambda: g.up_m > 1.9) and g.mode == GUIDED
    assert g.takeoff_copter(3.0) == FAILED and g.said("Takeoff denied: already flying")


def test_copter_air_rows(copter):
    g = copter
    g.copter_airborne()
    # C9: disarm in the air refused unless forced
    assert g.disarm() == FAILED and g.said("Disarm denied: flying")
    assert g.pump(1) and g.armed
    # C10: LOITER holds
    assert g.copter_mode(LOITER) == ACCEPTED and g.wait_mode(LOITER)
    z = g.up_m
    assert g.pump(2) and abs(g.up_m - z) < 0.3
    # C11: LAND, and GUIDED during the landing stops it
    assert g.copter_mode(CLAND) == ACCEPTED and g.wait_mode(CLAND)
    assert g.pump(10, lambda: g.up_m < 1.5)
    assert g.copter_mode(GUIDED) == ACCEPTED and g.wait_mode(GUIDED)
    z = g.up_m
    assert g.pump(2) and g.up_m > z - 0.2 and g.mode == GUIDED
    # C12: a forced disarm in the air: the motors stop, it falls
    assert g.disarm(force=True) == ACCEPTED and g.pump(3, lambda: not g.armed)
    assert g.pump(20, lambda: g.up_m < 0.3)


def test_copter_rtl_climbs_returns_loiters_lands_and_disarms(copter):
    g = copter
    g.set_param("RTL_ALT", 500, int_param=True)  # cm
    g.set_param("RTL_LOIT_TIME", 1000, int_param=True)  # ms
    g.copter_airborne()
    g.stream = {"forward": 3.0, "frame": 8, "mask": 0b0000111111000111}
    assert g.pump(30, lambda: g.pos.x > 15.0)
    g.stream = None
    # C13: RTL climbs to RTL_ALT first, returns, loiters, lands in RTL and disarms at touchdown
    assert g.copter_mode(CRTL) == ACCEPTED and g.wait_mode(CRTL)
    assert g.pump(20, lambda: g.up_m > 4.8)
    assert g.pos.x > 12.0
    assert g.pump(40, lambda: math.hypot(g.pos.x, g.pos.y) < 0.5)
    assert g.said("Landing detected", 60)
    assert g.pump(5, lambda: not g.armed) and g.mode == CRTL
    assert g.said("Disarmed by auto disarm on land")
    # C14: still RTL on the ground: arming refused until another mode is chosen
    assert g.arm() == FAILED and g.said("Arm: Mode not armable")


def test_copter_collision_then_arming_refused(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--autopilot", "ardupilot", "--obstacles", scene(tmp_path, [(0.0, 4.0, 0.5)]),
                           speed=SPEED)
    g = Gcs(c)
    g.copter_airborne()
    g.stream = {"forward": 1.0, "frame": 8, "mask": 0b0000111111000111}
    assert g.said("collision", 20)
    g.stream = None
    assert g.pump(3, lambda: not g.armed)
    assert g.arm() == FAILED and g.said("Arm: crashed, restart the vehicle")  # C15
    assert g.arm(force=True) == FAILED
