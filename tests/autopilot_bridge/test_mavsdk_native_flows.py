"""MAVSDK's native binding (``mavsdk`` 4.x) in the example flows test_mavsdk_flow.py and
test_reposition.py leave out (issue 11): offboard velocity NED and position NED, parameters,
telemetry, and the Hold and Return flight modes. Takeoff and land, offboard velocity body and
``goto_location`` are flown there. The same flows with the gRPC client are in
test_mavsdk_grpc_flows.py.

Each test gets a fresh vehicle in an empty scene, faster than real time. The tests assert modes,
flags and directions of motion with generous timeouts, never exact paths or timings.
"""
import json
import math
import time

import pytest
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.info import Info
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState, Telemetry

from sitl_helpers import angle_off_deg, assert_px4_param_listing, native_mavsdk, wait_for

pytestmark = pytest.mark.slow

SPEED = 4.0  # simulated seconds per wall second; MAVSDK streams offboard setpoints at 20 wall Hz


class _Drone:
    def __init__(self, system):
        self.tel, self.action = Telemetry(system), Action(system)
        self.offboard, self.param, self.info = Offboard(system), Param(system), Info(system)

    def ned(self):
        p = self.tel.position_velocity_ned().position
        return p.north_m, p.east_m, p.down_m

    def velocity(self):
        v = self.tel.velocity_ned()
        return v.north_m_s, v.east_m_s, v.down_m_s

    def mode(self, mode, timeout=10):
        wait_for(lambda: self.tel.flight_mode() == mode, timeout, f"flight mode {mode.name}")

    def take_off(self):
        self.action.arm()
        wait_for(self.tel.armed, 10, "armed")
        self.action.takeoff()
        wait_for(self.tel.in_air, 10, "in air")
        alt = self.param.get_param_float("MIS_TAKEOFF_ALT")
        wait_for(lambda: self.tel.flight_mode() == FlightMode.HOLD and self.tel.position().relative_altitude_m
              > alt - 0.25, 30, "the takeoff to MIS_TAKEOFF_ALT")
        return alt

    def land(self):
        self.action.land()
        self.mode(FlightMode.LAND)
        wait_for(lambda: self.tel.landed_state() == LandedState.ON_GROUND, 60, "landed")
        wait_for(lambda: not self.tel.armed(), 20, "auto-disarm after landing")


def _settled(d):
    """(north, east) if the vehicle has stood still for half a simulated second, else None."""
    n0, e0, _ = d.ned()
    time.sleep(0.5 / SPEED)
    n1, e1, _ = d.ned()
    still = math.hypot(n1 - n0, e1 - e0) < 0.05 and math.hypot(*d.velocity()[:2]) < 0.1
    return (n1, e1) if still else None


def _flight(empty_scene):
    return native_mavsdk(empty_scene, _Drone, SPEED)


def test_native_offboard_velocity_ned(empty_scene):
    with _flight(empty_scene) as d:
        alt = d.take_off()
        with pytest.raises(OffboardError):  # no setpoint yet: MAVSDK refuses, as PX4 would
            d.offboard.start()
        n0, e0, d0 = d.ned()
        # Due west and climbing, the nose turned to yaw 270 (west).
        d.offboard.set_velocity_ned(VelocityNedYaw(0.0, -1.0, -0.5, 270.0))
        d.offboard.start()
        d.mode(FlightMode.OFFBOARD)
        wait_for(lambda: (lambda vn, ve, vd: ve < -0.5 and abs(vn) < 0.4 and vd < -0.1)(*d.velocity()), 20,
              "the velocity west and up")
        time.sleep(1.0 / SPEED)
        n1, e1, d1 = d.ned()
        assert e1 < e0 - 0.3 and d1 < d0
        assert d.tel.position().relative_altitude_m > alt + 0.3
        wait_for(lambda: angle_off_deg(d.tel.heading().heading_deg, 270.0) < 10, 20, "the nose west")
        # North-east and down.
        d.offboard.set_velocity_ned(VelocityNedYaw(1.0, 1.0, 0.3, 270.0))
        wait_for(lambda: (lambda vn, ve, vd: vn > 0.5 and ve > 0.5 and vd > 0.05)(*d.velocity()), 20,
              "the velocity north-east and down")
        assert d.tel.flight_mode() == FlightMode.OFFBOARD
        assert angle_off_deg(d.tel.heading().heading_deg, 270.0) < 10  # the nose stays west
        d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 270.0))
        d.offboard.stop()
        d.mode(FlightMode.HOLD)
        d.land()


def test_native_offboard_position_ned(empty_scene):
    with _flight(empty_scene) as d:
        d.take_off()
        n0, e0, _ = d.ned()
        target = PositionNedYaw(n0 - 3.0, e0 + 4.0, -3.0, 180.0)  # south-east, 3 m up, nose south
        d.offboard.set_position_ned(target)
        d.offboard.start()
        d.mode(FlightMode.OFFBOARD)
        wait_for(lambda: (lambda n, e, _: n < n0 - 0.2 and e > e0 + 0.2)(*d.ned()), 20, "under way south-east")

        def there():
            n, e, down = d.ned()
            return math.hypot(n - target.north_m, e - target.east_m) < 0.5 and abs(down - target.down_m) < 0.3
        wait_for(there, 40, "arrival at the position setpoint")
        wait_for(lambda: angle_off_deg(d.tel.heading().heading_deg, 180.0) < 10, 20, "the nose south")
        time.sleep(1.0 / SPEED)
        assert d.tel.flight_mode() == FlightMode.OFFBOARD and there()  # and stays
        d.offboard.stop()
        d.mode(FlightMode.HOLD)
        d.land()


def test_native_parameters(empty_scene):
    with _flight(empty_scene) as d:
        assert d.param.get_param_int("RTL_CONE_ANG") == 45
        d.param.set_param_int("RTL_CONE_ANG", 30)
        assert d.param.get_param_int("RTL_CONE_ANG") == 30
        assert d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.0)
        d.param.set_param_float("MIS_TAKEOFF_ALT", 3.5)
        assert d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
        assert d.action.get_takeoff_altitude() == pytest.approx(3.5)

        every = d.param.get_all_params()
        assert_px4_param_listing(every)

        with pytest.raises(ParamError):
            d.param.get_param_float("NO_SUCH_PARAM")
        with pytest.raises(ParamError):
            d.param.get_param_int("MIS_TAKEOFF_ALT")  # a float

        # The vehicle flies by the new value: the takeoff ends at 3.5 m.
        d.action.arm()
        d.action.takeoff()
        wait_for(lambda: d.tel.position().relative_altitude_m > 3.0, 30, "a climb past 3 m")
        d.mode(FlightMode.HOLD, 20)
        assert d.tel.position().relative_altitude_m == pytest.approx(3.5, abs=0.3)


def test_native_telemetry(empty_scene):
    with _flight(empty_scene) as d:
        wait_for(d.tel.health_all_ok, 10, "health all ok")
        h = d.tel.health()
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
        assert h.is_magnetometer_calibration_ok and h.is_local_position_ok and h.is_armable
        home, pos = d.tel.home(), d.tel.position()
        assert pos.latitude_deg != 0 and pos.longitude_deg != 0
        assert abs(pos.absolute_altitude_m - home.absolute_altitude_m) < 0.5
        assert abs(pos.relative_altitude_m) < 0.5
        att = d.tel.attitude_euler()
        assert abs(att.roll_deg) < 2 and abs(att.pitch_deg) < 2 and angle_off_deg(att.yaw_deg, 0.0) < 5
        q = d.tel.attitude_quaternion()
        assert math.hypot(q.w, q.x, q.y, q.z) == pytest.approx(1.0, abs=1e-3)
        battery = d.tel.battery()
        assert battery.voltage_v > 10 and 0 < battery.remaining_percent <= 100
        assert d.tel.flight_mode() == FlightMode.HOLD
        gps = d.tel.gps_info()
        assert gps.num_satellites >= 6 and gps.fix_type >= FixType.FIX_3D
        assert d.info.get_version().flight_sw_major >= 1
        d.tel.set_rate_position(5.0)

        d.take_off()
        # EXTENDED_SYS_STATE streams at 5 Hz, apart from the altitude take_off() waited for:
        # wait for its report instead of racing it (a loaded machine delays it)
        wait_for(lambda: d.tel.landed_state() == LandedState.IN_AIR, 5, "landed state IN_AIR")
        assert d.tel.armed() and d.tel.in_air()
        d.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        d.offboard.start()
        # Accelerating north with the nose north: it pitches down (PX4: negative pitch).
        wait_for(lambda: d.tel.attitude_euler().pitch_deg < -1.0, 10, "nose down")
        assert d.tel.health_all_ok()
        d.offboard.stop()


def test_native_hold_and_return_to_launch(empty_scene):
    with _flight(empty_scene) as d:
        d.take_off()
        d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))
        d.offboard.start()
        d.mode(FlightMode.OFFBOARD)
        wait_for(lambda: d.ned()[1] > 4.0, 30, "4 m east")
        d.action.hold()
        d.mode(FlightMode.HOLD)
        n_hold, e_hold = wait_for(lambda: _settled(d), 20, "the vehicle at rest in Hold")
        assert e_hold > 3.5  # stopped out there, not sent home
        time.sleep(1.0 / SPEED)
        n, e, _ = d.ned()
        assert math.hypot(n - n_hold, e - e_hold) < 0.2 and d.tel.flight_mode() == FlightMode.HOLD

        d.action.return_to_launch()
        d.mode(FlightMode.RETURN_TO_LAUNCH)
        wait_for(lambda: d.ned()[1] < e_hold - 1.0, 30, "the return towards home")
        assert d.tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH
        wait_for(lambda: d.tel.landed_state() == LandedState.ON_GROUND, 60, "landed")
        wait_for(lambda: not d.tel.armed(), 20, "auto-disarm after landing")
        n, e, _ = d.ned()
        assert math.hypot(n, e) < 1.0  # at home, not where it held


def test_native_refusals_come_back_as_errors(empty_scene):
    with _flight(empty_scene) as d:
        with pytest.raises(ActionError):
            d.action.takeoff()  # disarmed
        with pytest.raises(ActionError):
            d.action.return_to_launch()  # on the ground
        assert d.tel.flight_mode() == FlightMode.HOLD


def test_native_hold_in_motion_stops_ahead_as_px4():
    """PX4 multicopters entering Hold while moving hold at the point where braking brings them
    to rest (navigator Loiter::set_loiter_position, setLoiterItemFromCurrentPositionWithBreaking):
    they never fly back against their motion. So does this vehicle (navigator.py Loiter.activate)."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        scene = f"{tmp}/empty.json"
        with open(scene, "w") as f:
            json.dump({"obstacles": []}, f)
        with _flight(scene) as d:
            d.take_off()
            d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))
            d.offboard.start()
            wait_for(lambda: d.ned()[1] > 3.0 and d.velocity()[1] > 1.8, 30, "2 m/s east")
            d.action.hold()
            d.mode(FlightMode.HOLD)
            east = []
            deadline = time.monotonic() + 4.0 / SPEED
            while time.monotonic() < deadline:
                east.append(d.ned()[1])
                time.sleep(0.01)
            assert max(east) - east[-1] < 0.1, f"flew back {max(east) - east[-1]:.2f} m against its motion"
