"""MAV_CMD_DO_REPOSITION (192) as PX4 takes it, and as ArduCopter does in GUIDED (issue 11).

Over real UDP against ``deepflight sitl`` in an empty scene: COMMAND_INT with latitude and
longitude in x/y (degE7) and the altitude AMSL in z (or above home in the relative frames),
COMMAND_LONG with degrees in param5/6; the vehicle flies there and holds (PX4: AUTO.LOITER),
param4 the yaw in radians (NaN keeps the heading). Positions are asserted to within
generous tolerances, never exact paths or timings; and MAVSDK's ``goto_location``.
"""
import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

from deepflight.link import frames
from deepflight.link.modes import px4_custom_mode
from sitl_helpers import Vehicle

pytestmark = pytest.mark.slow

ACCEPTED, DENIED = 0, 2
LOITER = px4_custom_mode(4, 3)
GUIDED, STABILIZE = 4, 0
ORIGIN = frames.GeoOrigin()
CHANGE_MODE = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
NAN = math.nan


def _geo(north_m, east_m):
    lat, lon, _ = frames.ned_to_geodetic(north_m, east_m, 0.0, ORIGIN)
    return lat, lon


def _reposition_int(c, north_m, east_m, alt, frame=M.MAV_FRAME_GLOBAL_INT, flags=CHANGE_MODE, yaw=NAN, speed=-1.0):
    lat, lon = _geo(north_m, east_m)
    c.mav.command_int_send(1, 1, frame, M.MAV_CMD_DO_REPOSITION, 0, 0, speed, flags, 0, yaw,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
    return _ack(c)


def _ack(c):
    """The reposition's COMMAND_ACK; the STATUSTEXTs seen before it (the vehicle says why
    first, then answers) go to ``c.texts``."""
    c.texts = []
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        m = c.recv(["COMMAND_ACK", "STATUSTEXT"], max(0.01, deadline - time.monotonic()))
        if m is None:
            break
        if m.get_type() == "STATUSTEXT":
            c.texts.append(m.text)
        elif m.command == M.MAV_CMD_DO_REPOSITION:
            return m
    return None


def _said(c, words):
    return any(words in t for t in c.texts) or c.recv("STATUSTEXT", 2, cond=lambda m: words in m.text) is not None


def _airborne_px4(c):
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN).result == ACCEPTED
    hb = c.wait_until(lambda m: m.custom_mode == LOITER and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 30)
    assert hb is not None, "the takeoff did not end in Hold"


def _arrives(c, north_m, east_m, up_m, timeout=40):
    """The first LOCAL_POSITION_NED within 0.3 m (horizontally) and 0.2 m (vertically) of the point."""
    return c.wait_until(lambda m: math.hypot(m.x - north_m, m.y - east_m) < 0.3 and abs(-m.z - up_m) < 0.2,
                        timeout, "LOCAL_POSITION_NED")


def test_px4_command_int_flies_there_and_holds(vehicle_factory, empty_scene):
    v, c = vehicle_factory("--obstacles", empty_scene)
    _airborne_px4(c)
    att0 = c.recv("ATTITUDE")
    ack = _reposition_int(c, 6.0, 3.0, ORIGIN.alt_m + 3.0)  # AMSL
    assert ack is not None and ack.result == ACCEPTED
    assert _arrives(c, 6.0, 3.0, 3.0) is not None, "never reached the reposition point"
    hb = c.recv("HEARTBEAT")
    assert hb.custom_mode == LOITER
    att = c.recv("ATTITUDE")
    assert abs(frames.wrap_pi(att.yaw - att0.yaw)) < 0.1  # param4 NaN: the heading stays
    # Holding there: a few simulated seconds later, still at the point.
    time.sleep(2.0 / v.speed)
    c.drain()
    lp = c.recv("LOCAL_POSITION_NED")
    assert math.hypot(lp.x - 6.0, lp.y - 3.0) < 0.3 and math.hypot(lp.vx, lp.vy) < 0.2
    # The relative-altitude frame, and param4 = pi/2 (NED yaw: face east).
    ack = _reposition_int(c, 6.0, 3.0, 2.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, yaw=math.pi / 2)
    assert ack.result == ACCEPTED
    assert _arrives(c, 6.0, 3.0, 2.0) is not None
    assert c.wait_until(lambda m: abs(frames.wrap_pi(m.yaw - math.pi / 2)) < 0.05, 20, "ATTITUDE") is not None


def test_px4_command_long_and_from_offboard(vehicle_factory, empty_scene):
    """COMMAND_LONG (degrees in param5/6, AMSL in param7) from OFFBOARD: the change-mode
    flag ends OFFBOARD in AUTO.LOITER at the point."""
    v, c = vehicle_factory("--obstacles", empty_scene)
    _airborne_px4(c)
    c.setpoint(forward=0.5)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED
    assert c.wait_until(lambda m: m.custom_mode == px4_custom_mode(6), 5, feed=lambda: c.setpoint(forward=0.5))
    lat, lon = _geo(-4.0, 2.0)
    ack = c.command(M.MAV_CMD_DO_REPOSITION, -1, CHANGE_MODE, 0, NAN, lat, lon, ORIGIN.alt_m + 2.5)
    assert ack is not None and ack.result == ACCEPTED
    assert c.recv("HEARTBEAT", cond=lambda m: m.custom_mode == LOITER) is not None
    assert _arrives(c, -4.0, 2.0, 2.5) is not None


def test_px4_refusals_and_the_grounded_case(vehicle_factory, empty_scene):
    v, c = vehicle_factory("--obstacles", empty_scene)
    # Disarmed: accepted and the point ignored (PX4's navigator repositions only an armed
    # vehicle), with a word; the vehicle stays on the ground.
    ack = _reposition_int(c, 5.0, 0.0, ORIGIN.alt_m + 2.0)
    assert ack.result == ACCEPTED
    assert _said(c, "position ignored"), c.texts
    time.sleep(1.0 / v.speed)
    c.drain()
    lp = c.recv("LOCAL_POSITION_NED")
    assert abs(lp.x) < 0.1 and -lp.z < 0.3
    # A local frame is not a reposition frame: DENIED, with a STATUSTEXT.
    ack = _reposition_int(c, 5.0, 0.0, 2.0, frame=M.MAV_FRAME_LOCAL_NED)
    assert ack.result == DENIED
    assert _said(c, "not a global frame"), c.texts
    # Latitude out of range and an altitude far above the vehicle's ceiling: DENIED.
    c.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, CHANGE_MODE, 0, NAN,
                           int(95e7), 0, ORIGIN.alt_m + 2)
    assert _ack(c).result == DENIED
    assert _said(c, "invalid latitude"), c.texts
    assert _reposition_int(c, 5.0, 0.0, ORIGIN.alt_m + 500.0).result == DENIED
    assert _said(c, "Reposition denied: altitude"), c.texts


def test_ardupilot_reposition_is_a_guided_target(vehicle_factory, empty_scene):
    v, c = vehicle_factory("--autopilot", "ardupilot", "--obstacles", empty_scene)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED).result == ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == ACCEPTED
    assert c.wait_until(lambda m: m.relative_alt > 1900, 20, "GLOBAL_POSITION_INT") is not None
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 5).result == ACCEPTED  # LOITER
    # Outside GUIDED without the change-mode flag: DENIED (ArduCopter's rule), mode unchanged.
    ack = _reposition_int(c, 5.0, 0.0, 2.5, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, flags=0)
    assert ack.result == DENIED
    assert _said(c, "mode must be GUIDED"), c.texts
    assert c.recv("HEARTBEAT").custom_mode == 5
    # With it: GUIDED, and there; the position target does not time out (GUID_TIMEOUT is for velocities).
    ack = _reposition_int(c, 5.0, -2.0, 2.5, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert ack.result == ACCEPTED
    assert c.recv("HEARTBEAT", cond=lambda m: m.custom_mode == GUIDED) is not None
    assert _arrives(c, 5.0, -2.0, 2.5) is not None
    time.sleep(4.0 / v.speed)
    c.drain()
    lp = c.recv("LOCAL_POSITION_NED")
    assert math.hypot(lp.x - 5.0, lp.y + 2.0) < 0.3
    assert c.recv("HEARTBEAT").custom_mode == GUIDED


def test_mavsdk_goto_location(empty_scene):
    """MAVSDK (native 4.x) ``action.goto_location``: as against PX4, the vehicle flies there in HOLD."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    def wait(pred, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    vehicle = Vehicle("--obstacles", empty_scene, speed=3.0)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{vehicle.client_ports[0]}")
        system = sdk.first_autopilot(20.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action = Telemetry(system), Action(system)
        wait(lambda: tel.health().is_global_position_ok and tel.health().is_home_position_ok, 20, "health")
        action.arm()
        action.takeoff()
        wait(lambda: tel.flight_mode() == FlightMode.HOLD and tel.position().relative_altitude_m > 1.9, 30,
             "takeoff")
        lat, lon = _geo(-5.0, 4.0)
        action.goto_location(lat, lon, ORIGIN.alt_m + 3.0, 90.0)  # AMSL, yaw 90 deg: east
        def there():
            p = tel.position()
            n, e, _ = frames.geodetic_to_ned(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, ORIGIN)
            return math.hypot(n + 5.0, e - 4.0) < 0.3 and abs(p.relative_altitude_m - 3.0) < 0.2
        wait(there, 40, "arrival at the goto point")
        assert tel.flight_mode() == FlightMode.HOLD
        wait(lambda: abs((tel.heading().heading_deg - 90.0 + 180) % 360 - 180) < 3, 20, "heading east")
    finally:
        sdk.destroy()
        vehicle.stop()
