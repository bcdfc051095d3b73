"""MAVSDK (the native ``mavsdk`` 4.x package) flies the SITL vehicle as it would fly PX4."""
import math
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk  # a test dependency: never skipped
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed
from mavsdk.plugins.telemetry import FlightMode, Telemetry

from sitl_helpers import Vehicle, wait_for


@pytest.mark.slow
def test_mavsdk_arm_takeoff_offboard_land():
    speed = 3.0
    vehicle = Vehicle(speed=speed)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{vehicle.client_ports[0]}")
        system = sdk.first_autopilot(20.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: tel.health().is_global_position_ok and tel.health().is_home_position_ok, 20,
              "healthy global position and home")
        assert tel.flight_mode() == FlightMode.HOLD
        action.arm()
        wait_for(tel.armed, 5, "armed")
        action.takeoff()
        wait_for(lambda: tel.flight_mode() == FlightMode.TAKEOFF, 5, "TAKEOFF mode")
        wait_for(tel.in_air, 5, "in air")
        wait_for(lambda: tel.flight_mode() == FlightMode.HOLD and tel.position().relative_altitude_m > 1.9, 20,
              "takeoff to MIS_TAKEOFF_ALT")
        assert tel.position().relative_altitude_m == pytest.approx(2.0, abs=0.1)
        home = tel.position()
        assert tel.heading().heading_deg == pytest.approx(0.0, abs=3) or tel.heading().heading_deg > 357

        # Forward 1 m/s and 20 deg/s yawspeed: > 0 is clockwise seen from above (heading grows).
        offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 20.0))
        offboard.start()
        wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD mode")
        time.sleep(2.0 / speed)  # 2 simulated seconds: ~40 degrees of turn
        hdg = tel.heading().heading_deg
        assert 25 < hdg < 60, hdg
        pos = tel.position()
        assert pos.latitude_deg > home.latitude_deg  # went north first...
        assert pos.longitude_deg > home.longitude_deg  # ...curving east (clockwise)
        assert pos.relative_altitude_m == pytest.approx(2.0, abs=0.15)
        # Straight on.
        offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        time.sleep(1.0 / speed)
        h1 = tel.heading().heading_deg
        time.sleep(1.0 / speed)
        assert tel.heading().heading_deg == pytest.approx(h1, abs=2)
        vel = tel.velocity_ned()
        course = math.degrees(math.atan2(vel.east_m_s, vel.north_m_s)) % 360
        assert course == pytest.approx(h1, abs=8) and math.hypot(vel.north_m_s, vel.east_m_s) == \
            pytest.approx(1.0, abs=0.1)
        # Climb: down < 0.
        offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -0.5, 0.0))
        time.sleep(2.0 / speed)
        assert tel.position().relative_altitude_m > 2.6
        offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        offboard.stop()
        wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "HOLD after offboard stop")
        action.land()
        wait_for(lambda: tel.flight_mode() == FlightMode.LAND, 5, "LAND mode")
        wait_for(lambda: not tel.in_air(), 30, "landed")
        assert tel.position().relative_altitude_m < 0.2
        action.disarm()  # or the auto-disarm came first: both end disarmed
        wait_for(lambda: not tel.armed(), 5, "disarmed")
    finally:
        sdk.destroy()
        vehicle.stop()


@pytest.mark.slow
@pytest.mark.parametrize("start_at_m", [0.5, 1.0, 1.4])
def test_mavsdk_offboard_started_during_the_climb(start_at_m):
    """Issue 11's flow: arm, takeoff, and while the climb is still below 1.5 m,
    ``set_velocity_body`` then ``offboard.start()``. As against PX4, the mode commanded during
    the takeoff stands: OFFBOARD a few seconds later, flying the setpoint (north, nose first),
    not Hold at the takeoff altitude."""
    speed = 2.0  # the climb from 1.4 m to 2.0 m lasts ~0.7 wall s: far longer than a command's round trip
    vehicle = Vehicle(speed=speed)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{vehicle.client_ports[0]}")
        system = sdk.first_autopilot(20.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: tel.health().is_global_position_ok and tel.health().is_home_position_ok, 20,
              "healthy global position and home")
        action.arm()
        wait_for(tel.armed, 5, "armed")
        action.takeoff()
        wait_for(lambda: tel.position().relative_altitude_m >= start_at_m, 20, f"the climb past {start_at_m} m")
        assert tel.position().relative_altitude_m < 1.5  # still climbing (MIS_TAKEOFF_ALT is 2 m)
        start = tel.position()
        offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        offboard.start()
        time.sleep(3.0 / speed)  # 3 simulated s: the takeoff would have ended (and switched to Hold) by then
        assert tel.flight_mode() == FlightMode.OFFBOARD
        time.sleep(1.0 / speed)
        assert tel.flight_mode() == FlightMode.OFFBOARD
        pos = tel.position()
        assert pos.latitude_deg > start.latitude_deg  # flew the setpoint: north
        assert pos.relative_altitude_m < 1.95  # and did not finish the climb to the takeoff altitude
        offboard.stop()
        wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "HOLD after offboard stop")
    finally:
        sdk.destroy()
        vehicle.stop()
