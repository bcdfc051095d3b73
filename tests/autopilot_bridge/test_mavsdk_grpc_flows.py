"""MAVSDK's gRPC client (PyPI ``mavsdk-grpc``, imported as ``mavsdk_grpc``, driving the
``mavsdk_server`` binary it bundles) flies ``deepflight sitl`` as it would fly PX4 (issue 11).

The flows of MAVSDK-Python's examples that a camera-less multicopter supports, written as our
own tests: takeoff and land, offboard velocity (body and NED) and position (NED), goto
(DO_REPOSITION), parameters, telemetry, and the Hold and Return flight modes. Each test gets
a fresh vehicle in an empty scene, faster than real time, and its own ``mavsdk_server`` on a
free port. The tests assert modes, flags and directions of motion with generous timeouts,
never exact paths or timings.

``mavsdk-grpc`` installs beside the native ``mavsdk`` 4.x binding (a separate import name, so
neither overwrites the other); both come with the ``test`` extra. Users of the old name
(``mavsdk`` 3.x) run the same code: ``import mavsdk_grpc as mavsdk``.
"""
import asyncio
import contextlib
import math
import time
from pathlib import Path

import pytest
from mavsdk_grpc import System  # a test dependency (the test extra): never skipped
from mavsdk_grpc.action import ActionError
from mavsdk_grpc.offboard import OffboardError, PositionNedYaw, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk_grpc.telemetry import FixType, FlightMode, LandedState

from deepflight.harness.sitl_eval import free_tcp_port
from sitl_helpers import Vehicle, angle_off_deg, assert_px4_param_listing, first_of, print_vehicle_story

pytestmark = [pytest.mark.slow,
              # mavsdk_grpc finds its mavsdk_server with importlib.resources.path
              pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")]

SPEED = 4.0  # simulated seconds per wall second; MAVSDK streams offboard setpoints at 20 wall Hz
EARTH_RADIUS_M = 6378137.0


_first = first_of


async def _mode(drone, mode, timeout=10.0):
    return await _first(drone.telemetry.flight_mode(), lambda m: m == mode, timeout, f"flight mode {mode}")


async def _ned(drone):
    """Local position (north, east, down) in metres."""
    pv = await _first(drone.telemetry.position_velocity_ned())
    return pv.position.north_m, pv.position.east_m, pv.position.down_m


async def _velocity(drone):
    pv = await _first(drone.telemetry.position_velocity_ned())
    return pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s


async def _heading(drone):
    return (await _first(drone.telemetry.heading())).heading_deg


async def _eventually(check, timeout, what):
    """Poll the async ``check()`` until it returns something true; return that."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        result = await check()
        if result:
            return result
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


async def _arrives_nose_east_and_stays(drone, stream, there, mode, what):
    """``there(item)`` becomes true on ``stream()`` (a telemetry stream factory), the nose turns
    east, and a simulated second later the vehicle is still there, in ``mode``."""
    await _first(stream(), there, 40, what)
    await _first(drone.telemetry.heading(), lambda h: angle_off_deg(h.heading_deg, 90.0) < 10, 20, "the nose east")
    await _sleep_sim(1.0)
    assert await _first(drone.telemetry.flight_mode()) == mode
    assert there(await _first(stream()))


async def _sleep_sim(seconds):
    await asyncio.sleep(seconds / SPEED)


@contextlib.asynccontextmanager
async def _flight(empty_scene):
    """A fresh vehicle and a connected, healthy MAVSDK gRPC ``System`` for it."""
    log = Path(empty_scene).with_name("vehicle.jsonl")
    failed = False
    vehicle = Vehicle("--obstacles", empty_scene, speed=SPEED, log=log)
    drone = System(port=free_tcp_port())
    server = None
    try:
        await asyncio.wait_for(drone.connect(system_address=f"udpin://127.0.0.1:{vehicle.client_ports[0]}"), 20)
        server = drone._server_process  # the bundled mavsdk_server, started by connect()
        await _first(drone.core.connection_state(), lambda s: s.is_connected, 20, "the connection")
        await _first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok, 20,
                     "healthy global position and home")
        yield vehicle, drone
    except BaseException:
        failed = True
        raise
    finally:
        server = server or drone._server_process
        if server is not None and server.poll() is None:
            server.kill()
            server.wait(10)
        out, err = vehicle.stop()
        if failed:
            print_vehicle_story(log, err)
        assert "Traceback" not in err, err


async def _take_off(drone):
    """Arm and take off; returns MIS_TAKEOFF_ALT once the vehicle holds there."""
    takeoff_alt = await drone.param.get_param_float("MIS_TAKEOFF_ALT")
    await drone.action.arm()
    await _first(drone.telemetry.armed(), bool, 10, "armed")
    await drone.action.takeoff()
    await _first(drone.telemetry.in_air(), bool, 10, "in air")
    await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > takeoff_alt - 0.25, 30,
                 "the climb to MIS_TAKEOFF_ALT")
    await _mode(drone, FlightMode.HOLD, 20)
    return takeoff_alt


async def _land(drone):
    await drone.action.land()
    await _mode(drone, FlightMode.LAND)
    await _first(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
    await _first(drone.telemetry.in_air(), lambda a: not a, 10, "not in air")
    # PX4 disarms COM_DISARM_LAND (2 s) after the touchdown.
    await _first(drone.telemetry.armed(), lambda a: not a, 20, "auto-disarm after landing")


def test_grpc_takeoff_and_land(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD
            assert not await _first(drone.telemetry.armed())
            assert await _first(drone.telemetry.landed_state()) == LandedState.ON_GROUND
            takeoff_alt = await drone.action.get_takeoff_altitude()
            assert takeoff_alt == pytest.approx(await drone.param.get_param_float("MIS_TAKEOFF_ALT"))
            await drone.action.arm()
            await _first(drone.telemetry.armed(), bool, 10, "armed")
            await drone.action.takeoff()
            await _mode(drone, FlightMode.TAKEOFF)
            await _first(drone.telemetry.in_air(), bool, 10, "in air")
            await _mode(drone, FlightMode.HOLD, 30)  # "Takeoff complete, holding"
            pos = await _first(drone.telemetry.position())
            assert pos.relative_altitude_m == pytest.approx(takeoff_alt, abs=0.3)
            assert await _first(drone.telemetry.landed_state()) == LandedState.IN_AIR
            await _land(drone)
            assert (await _first(drone.telemetry.position())).relative_altitude_m < 0.3
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD  # PX4 after the auto-disarm
    asyncio.run(flow())


def test_grpc_offboard_velocity_body_and_ned(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            takeoff_alt = await _take_off(drone)
            # PX4 refuses Offboard without a setpoint stream: MAVSDK says so before sending.
            with pytest.raises(OffboardError):
                await drone.offboard.start()
            n0, e0, d0 = await _ned(drone)
            assert angle_off_deg(await _heading(drone), 0.0) < 5  # the start pose faces north

            # Body frame: forward 1 m/s while yawing clockwise (heading grows) at 20 deg/s.
            await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 20.0))
            await drone.offboard.start()
            await _mode(drone, FlightMode.OFFBOARD)
            assert await drone.offboard.is_active()
            await _first(drone.telemetry.heading(), lambda h: 30 < h.heading_deg < 90, 20, "a clockwise turn")
            n1, e1, d1 = await _ned(drone)
            assert n1 > n0 + 0.3 and e1 > e0 + 0.05  # north first, curving east

            # Body frame, straight on: the turn stops and the course follows the nose.
            await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))

            async def straight_on():
                h0 = await _heading(drone)
                await _sleep_sim(0.5)
                hdg = await _heading(drone)
                vn, ve, _ = await _velocity(drone)
                return (angle_off_deg(hdg, h0) < 2 and math.hypot(vn, ve) > 0.5
                        and angle_off_deg(math.degrees(math.atan2(ve, vn)), hdg) < 15)
            await _eventually(straight_on, 20, "a straight course along the nose")

            # NED frame: due west and climbing, nose turned to yaw 270 (west).
            await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, -1.0, -0.5, 270.0))
            await _first(drone.telemetry.velocity_ned(),
                         lambda v: v.east_m_s < -0.5 and abs(v.north_m_s) < 0.4 and v.down_m_s < -0.1, 20,
                         "the velocity west and up")
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.OFFBOARD
            await _sleep_sim(1.0)
            n2, e2, d2 = await _ned(drone)
            assert e2 < e1 and d2 < d1  # west and up
            assert (await _first(drone.telemetry.position())).relative_altitude_m > takeoff_alt + 0.3
            await _first(drone.telemetry.heading(), lambda h: angle_off_deg(h.heading_deg, 270.0) < 10, 20,
                         "the nose west")

            # Stop, leave offboard: PX4 holds where it is.
            await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 270.0))
            await drone.offboard.stop()
            await _mode(drone, FlightMode.HOLD)
            await _land(drone)
    asyncio.run(flow())


def test_grpc_offboard_position_ned(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            await _take_off(drone)
            n0, e0, d0 = await _ned(drone)
            target = PositionNedYaw(n0 + 4.0, e0 - 3.0, -3.0, 90.0)  # north-west, 3 m up, nose east
            await drone.offboard.set_position_ned(target)
            await drone.offboard.start()
            await _mode(drone, FlightMode.OFFBOARD)
            await _first(drone.telemetry.position_velocity_ned(),  # under way in the right direction
                         lambda pv: pv.position.north_m > n0 + 0.2 and pv.position.east_m < e0 - 0.2, 20, "north-west")

            def there(pv):
                p = pv.position
                return (math.hypot(p.north_m - target.north_m, p.east_m - target.east_m) < 0.5
                        and abs(p.down_m - target.down_m) < 0.3)
            await _arrives_nose_east_and_stays(drone, drone.telemetry.position_velocity_ned, there,
                                               FlightMode.OFFBOARD, "arrival at the position setpoint")

            await drone.offboard.stop()
            await _mode(drone, FlightMode.HOLD)
            await _land(drone)
    asyncio.run(flow())


def _offset(lat_deg, lon_deg, north_m, east_m):
    """A point ``north_m``/``east_m`` from a geodetic one (flat earth: a few metres)."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


def _metres(lat0, lon0, lat1, lon1):
    north = math.radians(lat1 - lat0) * EARTH_RADIUS_M
    east = math.radians(lon1 - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return north, east


def test_grpc_goto_location(empty_scene):
    """``action.goto_location`` sends DO_REPOSITION: PX4 flies there in Hold and holds there."""
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            home = await _first(drone.telemetry.home())
            await _take_off(drone)
            lat, lon = _offset(home.latitude_deg, home.longitude_deg, -5.0, 4.0)  # south-east
            await drone.action.goto_location(lat, lon, home.absolute_altitude_m + 3.0, 90.0)  # AMSL; nose east
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD

            def south_east(p):
                north, east = _metres(home.latitude_deg, home.longitude_deg, p.latitude_deg, p.longitude_deg)
                return north < -0.2 and east > 0.2
            await _first(drone.telemetry.position(), south_east, 20, "under way south-east")

            def there(p):
                n, e = _metres(home.latitude_deg, home.longitude_deg, p.latitude_deg, p.longitude_deg)
                return math.hypot(n + 5.0, e - 4.0) < 0.5 and abs(p.relative_altitude_m - 3.0) < 0.3
            await _arrives_nose_east_and_stays(drone, drone.telemetry.position, there, FlightMode.HOLD,
                                               "arrival at the goto point")
            await _land(drone)
    asyncio.run(flow())


def test_grpc_parameters(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            # An int and a float parameter: read, set, read back.
            assert await drone.param.get_param_int("RTL_CONE_ANG") == 45
            await drone.param.set_param_int("RTL_CONE_ANG", 30)
            assert await drone.param.get_param_int("RTL_CONE_ANG") == 30
            assert await drone.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.0)
            await drone.param.set_param_float("MIS_TAKEOFF_ALT", 3.5)
            assert await drone.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
            assert await drone.action.get_takeoff_altitude() == pytest.approx(3.5)

            every = await drone.param.get_all_params()
            assert_px4_param_listing(every)

            # Unknown names and wrong types are refused, as PX4 refuses them.
            from mavsdk_grpc.param import ParamError
            with pytest.raises(ParamError):
                await drone.param.get_param_float("NO_SUCH_PARAM")
            with pytest.raises(ParamError):
                await drone.param.get_param_int("MIS_TAKEOFF_ALT")  # a float

            # The vehicle flies by the new value: the takeoff ends at 3.5 m.
            await drone.action.arm()
            await drone.action.takeoff()
            await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 3.0, 30, "a climb past 3 m")
            await _mode(drone, FlightMode.HOLD, 20)
            assert (await _first(drone.telemetry.position())).relative_altitude_m == pytest.approx(3.5, abs=0.3)
    asyncio.run(flow())


def test_grpc_telemetry(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            assert await _first(drone.telemetry.health_all_ok(), bool, 10, "health all ok")
            health = await _first(drone.telemetry.health())
            assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
            assert health.is_magnetometer_calibration_ok and health.is_local_position_ok and health.is_armable

            home = await _first(drone.telemetry.home())
            pos = await _first(drone.telemetry.position())
            assert -90 < pos.latitude_deg < 90 and -180 < pos.longitude_deg < 180
            assert pos.latitude_deg != 0 and pos.longitude_deg != 0
            assert abs(pos.absolute_altitude_m - home.absolute_altitude_m) < 0.5
            assert abs(pos.relative_altitude_m) < 0.5
            att = await _first(drone.telemetry.attitude_euler())
            assert abs(att.roll_deg) < 2 and abs(att.pitch_deg) < 2 and angle_off_deg(att.yaw_deg, 0.0) < 5
            q = await _first(drone.telemetry.attitude_quaternion())
            assert math.hypot(q.w, q.x, q.y, q.z) == pytest.approx(1.0, abs=1e-3)
            battery = await _first(drone.telemetry.battery())
            assert battery.voltage_v > 10 and 0 < battery.remaining_percent <= 100
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD
            gps = await _first(drone.telemetry.gps_info())
            assert gps.num_satellites >= 6 and gps.fix_type.value >= FixType.FIX_3D.value
            info = await drone.info.get_version()
            assert info.flight_sw_major >= 1

            # Rates: SET_MESSAGE_INTERVAL is honoured (MAVSDK sends it for set_rate_*).
            await drone.telemetry.set_rate_position(5.0)

            # In flight the streams move: altitude up, attitude and flags as flown.
            await _take_off(drone)
            assert (await _first(drone.telemetry.position())).relative_altitude_m > 1.5
            assert await _first(drone.telemetry.landed_state()) == LandedState.IN_AIR
            assert await _first(drone.telemetry.armed())
            await drone.offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 0.0))
            await drone.offboard.start()
            # Accelerating forward: the nose pitches down (PX4: negative pitch).
            await _first(drone.telemetry.attitude_euler(), lambda a: a.pitch_deg < -1.0, 10, "nose down")
            assert await _first(drone.telemetry.health_all_ok())
            await drone.offboard.stop()
    asyncio.run(flow())


def test_grpc_hold_and_return_to_launch(empty_scene):
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            await _take_off(drone)
            # Fly off east in offboard, then Hold: the vehicle stops where it is.
            await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))
            await drone.offboard.start()
            await _mode(drone, FlightMode.OFFBOARD)
            await _first(drone.telemetry.position_velocity_ned(), lambda pv: pv.position.east_m > 4.0, 30,
                         "4 m east")
            await drone.action.hold()
            await _mode(drone, FlightMode.HOLD)

            async def settled():
                n0, e0, _ = await _ned(drone)
                await _sleep_sim(0.5)
                n1, e1, _ = await _ned(drone)
                vn, ve, _ = await _velocity(drone)
                return math.hypot(n1 - n0, e1 - e0) < 0.05 and math.hypot(vn, ve) < 0.1 and (n1, e1)
            n_hold, e_hold = await _eventually(settled, 20, "the vehicle at rest in Hold")
            assert e_hold > 3.5  # stopped out there, not sent home
            await _sleep_sim(1.0)
            n, e, _ = await _ned(drone)
            assert math.hypot(n - n_hold, e - e_hold) < 0.2  # holds there
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD

            # Return: back over home, land there, disarm.
            await drone.action.return_to_launch()
            await _mode(drone, FlightMode.RETURN_TO_LAUNCH)
            await _first(drone.telemetry.position_velocity_ned(), lambda pv: pv.position.east_m < e_hold - 1.0, 30,
                         "the return towards home")
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.RETURN_TO_LAUNCH
            await _first(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
            await _first(drone.telemetry.armed(), lambda a: not a, 20, "auto-disarm after landing")
            n, e, _ = await _ned(drone)
            assert math.hypot(n, e) < 1.0  # at home, not where it held
    asyncio.run(flow())


def test_grpc_refusals_come_back_as_errors(empty_scene):
    """What PX4 refuses, MAVSDK raises: takeoff disarmed, Return on the ground."""
    async def flow():
        async with _flight(empty_scene) as (_, drone):
            with pytest.raises(ActionError):
                await drone.action.takeoff()
            with pytest.raises(ActionError):
                await drone.action.return_to_launch()
            assert await _first(drone.telemetry.flight_mode()) == FlightMode.HOLD
    asyncio.run(flow())
