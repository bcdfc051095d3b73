"""MAVSDK-Python's mission examples flown against ``deepflight sitl`` with both MAVSDK clients
(issue 28 part 4): the native ``mavsdk`` 4.x binding and the gRPC ``mavsdk_grpc`` client.

The flows of ``examples/mission.py``, ``mission_raw.py``, ``mission_import.py`` (with a
QGroundControl ``.plan`` of our own) and ``geofence.py`` of MAVSDK-Python (read at
4fab80e453072b8404313ebccb41c5fc04942aa5, 2026-02-11), written as our own tests:

- mission.py: a MissionPlan of three waypoints with "return to launch after mission" (MAVSDK
  appends a NAV_RETURN_TO_LAUNCH item on upload), arm, start_mission, mission_progress up to
  current == total and is_mission_finished, then the vehicle returns, lands and disarms (the
  example waits for in_air to go false). The example neither pauses nor resumes.
- mission_raw.py: raw MISSION_ITEM_INTs (MissionRaw), start, progress to the end; PX4 then
  holds at the last waypoint in Mission.
- mission_import.py: import_qgroundcontrol_mission of a .plan file (takeoff, two waypoints,
  RTL, two rally points), upload_mission and upload_rally_points, start, finish, home.
- geofence.py: upload_geofence of an inclusion polygon around home (the example's square,
  ±0.0001°), then a mission whose second leg leaves it: PX4's GF_ACTION (2, Hold) stops the
  vehicle past the fence and short of the outside waypoint. The example's placeholder circle
  (radius 0 at 0°, 0°, "so if you don't want to set the circular geofence") is left out: the
  vehicle refuses a circle without a radius (INVALID_PARAM1, docs/sitl.md), and PX4, which
  stores it, would find every position outside it (PX4 demands every inclusion shape).

PX4 only: MAVSDK's Mission plugin does not support ArduPilot (ArduPilot keeps home in mission
item 0, which the plugin does not account for: mavlink/MAVSDK issues 1568, 2023, 2029), and
ArduCopter's AUTO does not leave the ground without a takeoff item, which mission.py has none of.

Each test gets a fresh vehicle in an empty scene, faster than real time; the vehicle flies the
mission alone, so the tests assert only what that makes certain: items in order, the mission
finished, the modes, landed and disarmed, where it stopped within metres.
"""
import asyncio
import contextlib
import json
import math
import time
from pathlib import Path

import pytest
from mavsdk.plugins import geofence as native_geofence
from mavsdk.plugins import mission as native_mission
from mavsdk.plugins import mission_raw as native_raw
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry
from mavsdk_grpc import System
from mavsdk_grpc import geofence as grpc_geofence
from mavsdk_grpc import mission as grpc_mission
from mavsdk_grpc import mission_raw as grpc_raw
from mavsdk_grpc.telemetry import FlightMode as GrpcFlightMode
from mavsdk_grpc.telemetry import LandedState as GrpcLandedState

from deepflight.harness.sitl_eval import free_tcp_port
from sitl_helpers import Vehicle, first_of, native_mavsdk, print_vehicle_story, wait_for

pytestmark = [pytest.mark.slow,
              # mavsdk_grpc finds its mavsdk_server with importlib.resources.path
              pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")]

SPEED = 8.0  # simulated seconds per wall second
EARTH_RADIUS_M = 6378137.0
NAN = float("nan")
ALT_M = 5.0  # every waypoint's altitude above home
LEGS = [(15.0, 0.0), (15.0, -15.0), (0.0, -15.0)]  # mission.py's three waypoints, north/east metres from home
FENCE_DEG = 0.0001  # geofence.py's square: home ± 0.0001° (about ±11 m north, ±7.5 m east here)
MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 2, 6
MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF = 16, 20, 22


def _geo(home, north_m, east_m):
    """(lat, lon) degrees ``north_m``/``east_m`` from ``home`` (flat earth: tens of metres)."""
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))))
    return lat, lon


def _plan_items(module, home, legs):
    """mission.py's MissionItems (either client's ``mission`` module): fly-through waypoints at
    5 m/s within 2 m, no camera, no gimbal."""
    item = module.MissionItem
    return [item(*_geo(home, n, e), ALT_M, 5.0, True, NAN, NAN, item.CameraAction.NONE, NAN, NAN, 2.0, NAN, NAN,
                 item.VehicleAction.NONE) for n, e in legs]


def _raw_waypoints(module, home, legs):
    """mission_raw.py's items: NAV_WAYPOINT in GLOBAL_RELATIVE_ALT_INT, 2 m acceptance, the first current."""
    items = []
    for seq, (n, e) in enumerate(legs):
        lat, lon = _geo(home, n, e)
        items.append(module.MissionItem(seq, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1,
                                        0.0, 2.0, 0.0, NAN, int(round(lat * 1e7)), int(round(lon * 1e7)), ALT_M, 0))
    return items


def _qgc_plan(home):
    """A QGroundControl .plan (its JSON, version 1, mission version 2) as QGC saves one for PX4:
    a takeoff over home, two waypoints, a return; two rally points; no fence."""
    def simple(seq, command, frame, params):
        return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq + 1, "frame": frame,
                "params": params, "AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1}
    (lat1, lon1), (lat2, lon2) = _geo(home, 20.0, 0.0), _geo(home, 20.0, 15.0)
    items = [simple(0, MAV_CMD_NAV_TAKEOFF, 3, [0, 0, 0, None, home.latitude_deg, home.longitude_deg, ALT_M]),
             simple(1, MAV_CMD_NAV_WAYPOINT, 3, [0, 2, 0, None, lat1, lon1, ALT_M]),
             simple(2, MAV_CMD_NAV_WAYPOINT, 3, [0, 2, 0, None, lat2, lon2, ALT_M]),
             {"type": "SimpleItem", "autoContinue": True, "command": MAV_CMD_NAV_RETURN_TO_LAUNCH, "doJumpId": 4,
              "frame": MAV_FRAME_MISSION, "params": [0, 0, 0, 0, 0, 0, 0]}]
    rally = [[*_geo(home, -10.0, 10.0), 10], [*_geo(home, 10.0, -10.0), 10]]
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": rally, "version": 2},
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                        "globalPlanAltitudeMode": 1, "items": items,
                        "plannedHomePosition": [home.latitude_deg, home.longitude_deg, None]}}


def _fence_square(module, home):
    """geofence.py's inclusion square around home, as GeofenceData (no circle)."""
    lat, lon, d = home.latitude_deg, home.longitude_deg, FENCE_DEG
    points = [module.Point(lat + dn, lon + de) for dn, de in [(-d, -d), (d, -d), (d, d), (-d, d)]]
    return module.GeofenceData([module.Polygon(points, module.FenceType.INCLUSION)], [])


def _fence_north_m(home):
    return math.radians(FENCE_DEG) * EARTH_RADIUS_M


def _assert_in_order(progress, n, total=True):
    """The mission_progress reports of an ``n``-item mission: each item current in turn, up to
    current == n (finished), each of ``total`` n (``total=False``: MissionRaw's total is
    whatever count it uploaded last, rally points too: mission_raw_impl.cpp)."""
    currents = [p[0] for p in progress]
    assert not total or all(p[1] == n for p in progress), progress
    assert currents == sorted(currents) and set(range(n + 1)) <= set(currents), progress


# -- the native binding ---------------------------------------------------------------------

class _Native:
    """The plugins the examples use, on one System."""

    def __init__(self, system):
        self.tel, self.action = Telemetry(system), Action(system)
        self.mission, self.raw = native_mission.Mission(system), native_raw.MissionRaw(system)
        self.geofence = native_geofence.Geofence(system)

    def north_east(self):
        p = self.tel.position_velocity_ned().position
        return p.north_m, p.east_m

    def lands_and_disarms(self, timeout=60):
        """mission.py's end: in the air, then not (the example's observe_is_in_air), disarmed."""
        wait_for(lambda: self.tel.landed_state() == LandedState.ON_GROUND and not self.tel.in_air(), timeout, "landed")
        wait_for(lambda: not self.tel.armed(), 20, "auto-disarm after landing")


def _native(empty_scene):
    return native_mavsdk(empty_scene, _Native, SPEED)


def test_native_mission_py(empty_scene):
    """mission.py: upload with RTL after the mission, arm, start, progress to the end, home."""
    with _native(empty_scene) as d:
        home = d.tel.home()
        progress = []
        d.mission.subscribe_mission_progress(lambda p, _: progress.append((p.current, p.total)))
        d.mission.set_return_to_launch_after_mission(True)
        assert d.mission.get_return_to_launch_after_mission()
        d.mission.upload_mission(native_mission.MissionPlan(_plan_items(native_mission, home, LEGS)))
        d.action.arm()
        d.mission.start_mission()
        wait_for(lambda: d.tel.in_air(), 10, "in air")
        wait_for(lambda: progress and progress[-1][0] == len(LEGS), 40, "mission progress current == total")
        assert d.mission.is_mission_finished()
        _assert_in_order(progress, len(LEGS))
        wait_for(lambda: d.tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5, "Return after the mission")
        d.lands_and_disarms()
        assert math.hypot(*d.north_east()) < 1.5  # landed at home


def test_native_mission_raw_py(empty_scene):
    with _native(empty_scene) as d:
        home = d.tel.home()
        progress = []
        d.raw.subscribe_mission_progress(lambda p, _: progress.append((p.current, p.total)))
        d.raw.upload_mission(_raw_waypoints(native_raw, home, LEGS[:2]))
        d.action.arm()
        d.raw.start_mission()
        wait_for(lambda: progress and progress[-1][0] == 2, 40, "mission progress current == total")
        # MissionRaw counts an item done at its MISSION_ITEM_REACHED; finished waits for the
        # MISSION_CURRENT (state COMPLETE) sent just after it
        wait_for(d.raw.is_mission_finished, 5, "the mission finished")
        _assert_in_order(progress, 2)
        time.sleep(1.0 / SPEED)
        n, e = d.north_east()
        assert d.tel.flight_mode() == FlightMode.MISSION  # holds at the last waypoint
        assert math.hypot(n - LEGS[1][0], e - LEGS[1][1]) < 2.5
        d.action.land()
        d.lands_and_disarms()


def test_native_mission_import_py(empty_scene, tmp_path):
    with _native(empty_scene) as d:
        plan = tmp_path / "example-mission.plan"
        plan.write_text(json.dumps(_qgc_plan(d.tel.home()), indent=4))
        imported = d.raw.import_qgroundcontrol_mission(str(plan))
        assert [i.command for i in imported.mission_items] == [22, 16, 16, 20] and len(imported.rally_items) == 2
        d.raw.upload_mission(imported.mission_items)
        d.raw.upload_rally_points(imported.rally_items)
        assert len(d.raw.download_rallypoints()) == 2
        progress = []
        d.raw.subscribe_mission_progress(lambda p, _: progress.append((p.current, p.total)))
        d.action.arm()
        d.raw.start_mission()
        wait_for(d.raw.is_mission_finished, 40, "the mission finished")
        wait_for(lambda: d.tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5, "Return at the RTL item")
        _assert_in_order(progress, 4, total=False)  # the rally upload came last
        d.lands_and_disarms()
        assert math.hypot(*d.north_east()) < 1.5


def test_native_geofence_py(empty_scene):
    with _native(empty_scene) as d:
        home = d.tel.home()
        d.geofence.upload_geofence(_fence_square(native_geofence, home))
        assert len(d.geofence.download_geofence().polygons) == 1
        plan = native_mission.MissionPlan(_plan_items(native_mission, home, [(5.0, 0.0), (40.0, 0.0)]))
        d.mission.upload_mission(plan)
        d.action.arm()
        d.mission.start_mission()
        wait_for(lambda: d.tel.flight_mode() == FlightMode.MISSION, 5, "Mission")
        wait_for(lambda: d.tel.flight_mode() == FlightMode.HOLD, 40, "Hold at the fence (GF_ACTION 2)")
        wait_for(lambda: math.hypot(*(lambda v: (v.north_m_s, v.east_m_s))(d.tel.velocity_ned())) < 0.1, 20, "at rest")
        n, _ = d.north_east()
        assert _fence_north_m(home) < n < 25.0, n  # past the fence, well short of the waypoint at 40 m
        assert d.mission.mission_progress().current == 1 and not d.mission.is_mission_finished()
        time.sleep(1.0 / SPEED)
        assert d.tel.flight_mode() == FlightMode.HOLD and d.tel.in_air()


# -- the gRPC client ------------------------------------------------------------------------

_first = first_of


async def _collect(stream, into):
    async with contextlib.aclosing(stream) as items:
        async for p in items:
            into.append((p.current, p.total))


async def _grpc_north_east(drone):
    p = (await _first(drone.telemetry.position_velocity_ned())).position
    return p.north_m, p.east_m


async def _grpc_lands_and_disarms(drone):
    await _first(drone.telemetry.in_air(), lambda a: not a, 60, "not in air")
    assert await _first(drone.telemetry.landed_state()) == GrpcLandedState.ON_GROUND
    await _first(drone.telemetry.armed(), lambda a: not a, 20, "auto-disarm after landing")


@contextlib.asynccontextmanager
async def _grpc(empty_scene):
    """A fresh vehicle, a connected MAVSDK gRPC ``System`` (its own mavsdk_server), and a list
    the test's background tasks go in (cancelled at the end)."""
    log = Path(empty_scene).with_name("vehicle.jsonl")
    failed = False
    vehicle = Vehicle("--obstacles", empty_scene, speed=SPEED, log=log)
    drone = System(port=free_tcp_port())
    tasks = []
    try:
        await asyncio.wait_for(drone.connect(system_address=f"udpin://127.0.0.1:{vehicle.client_ports[0]}"), 20)
        await _first(drone.core.connection_state(), lambda s: s.is_connected, 20, "the connection")
        await _first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok, 20,
                     "healthy global position and home")
        yield drone, tasks
    except BaseException:
        failed = True
        raise
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        server = drone._server_process  # the bundled mavsdk_server, started by connect()
        if server is not None and server.poll() is None:
            server.kill()
            server.wait(10)
        out, err = vehicle.stop()
        if failed:
            print_vehicle_story(log, err)
        assert "Traceback" not in err, err


async def _eventually(check, timeout, what):
    """Poll the async ``check()`` until it returns something true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if await check():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


async def _until(progress, pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if progress and pred(progress[-1]):
            return
        await asyncio.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}; progress {progress}")


def test_grpc_mission_py(empty_scene):
    async def flow():
        async with _grpc(empty_scene) as (drone, tasks):
            home = await _first(drone.telemetry.home())
            progress = []
            tasks.append(asyncio.ensure_future(_collect(drone.mission.mission_progress(), progress)))
            await drone.mission.set_return_to_launch_after_mission(True)
            await drone.mission.upload_mission(grpc_mission.MissionPlan(_plan_items(grpc_mission, home, LEGS)))
            await drone.action.arm()
            await drone.mission.start_mission()
            await _first(drone.telemetry.in_air(), bool, 10, "in air")
            await _until(progress, lambda p: p[0] == len(LEGS), 40, "mission progress current == total")
            assert await drone.mission.is_mission_finished()
            _assert_in_order(progress, len(LEGS))
            await _first(drone.telemetry.flight_mode(), lambda m: m == GrpcFlightMode.RETURN_TO_LAUNCH, 5,
                         "Return after the mission")
            await _grpc_lands_and_disarms(drone)
            assert math.hypot(*await _grpc_north_east(drone)) < 1.5
    asyncio.run(flow())


def test_grpc_mission_raw_py(empty_scene):
    async def flow():
        async with _grpc(empty_scene) as (drone, tasks):
            home = await _first(drone.telemetry.home())
            progress = []
            tasks.append(asyncio.ensure_future(_collect(drone.mission_raw.mission_progress(), progress)))
            await drone.mission_raw.upload_mission(_raw_waypoints(grpc_raw, home, LEGS[:2]))
            await drone.action.arm()
            await drone.mission_raw.start_mission()
            await _until(progress, lambda p: p[0] == 2, 40, "mission progress current == total")
            await _eventually(drone.mission_raw.is_mission_finished, 5, "the mission finished")  # as above
            _assert_in_order(progress, 2)
            await asyncio.sleep(1.0 / SPEED)
            n, e = await _grpc_north_east(drone)
            assert await _first(drone.telemetry.flight_mode()) == GrpcFlightMode.MISSION
            assert math.hypot(n - LEGS[1][0], e - LEGS[1][1]) < 2.5
            await drone.action.land()
            await _grpc_lands_and_disarms(drone)
    asyncio.run(flow())


def test_grpc_mission_import_py(empty_scene, tmp_path):
    async def flow():
        async with _grpc(empty_scene) as (drone, tasks):
            plan = tmp_path / "example-mission.plan"
            plan.write_text(json.dumps(_qgc_plan(await _first(drone.telemetry.home())), indent=4))
            imported = await drone.mission_raw.import_qgroundcontrol_mission(str(plan))
            assert [i.command for i in imported.mission_items] == [22, 16, 16, 20] and len(imported.rally_items) == 2
            await drone.mission_raw.upload_mission(imported.mission_items)
            await drone.mission_raw.upload_rally_points(imported.rally_items)
            assert len(await drone.mission_raw.download_rallypoints()) == 2
            progress = []
            tasks.append(asyncio.ensure_future(_collect(drone.mission_raw.mission_progress(), progress)))
            await drone.action.arm()
            await drone.mission_raw.start_mission()
            await _until(progress, lambda p: p[0] == 4, 40, "mission progress current == total")
            await _eventually(drone.mission_raw.is_mission_finished, 5, "the mission finished")
            await _first(drone.telemetry.flight_mode(), lambda m: m == GrpcFlightMode.RETURN_TO_LAUNCH, 5,
                         "Return at the RTL item")
            _assert_in_order(progress, 4, total=False)  # the rally upload came last
            await _grpc_lands_and_disarms(drone)
            assert math.hypot(*await _grpc_north_east(drone)) < 1.5
    asyncio.run(flow())


def test_grpc_geofence_py(empty_scene):
    async def flow():
        async with _grpc(empty_scene) as (drone, tasks):
            home = await _first(drone.telemetry.home())
            await drone.geofence.upload_geofence(_fence_square(grpc_geofence, home))
            assert len((await drone.geofence.download_geofence()).polygons) == 1
            plan = grpc_mission.MissionPlan(_plan_items(grpc_mission, home, [(5.0, 0.0), (40.0, 0.0)]))
            await drone.mission.upload_mission(plan)
            await drone.action.arm()
            await drone.mission.start_mission()
            await _first(drone.telemetry.flight_mode(), lambda m: m == GrpcFlightMode.MISSION, 5, "Mission")
            await _first(drone.telemetry.flight_mode(), lambda m: m == GrpcFlightMode.HOLD, 40,
                         "Hold at the fence (GF_ACTION 2)")
            await _first(drone.telemetry.velocity_ned(), lambda v: math.hypot(v.north_m_s, v.east_m_s) < 0.1, 20,
                         "at rest")
            n, _ = await _grpc_north_east(drone)
            assert _fence_north_m(home) < n < 25.0, n
            assert not await drone.mission.is_mission_finished()
            await asyncio.sleep(1.0 / SPEED)
            assert await _first(drone.telemetry.flight_mode()) == GrpcFlightMode.HOLD
            assert await _first(drone.telemetry.in_air())
    asyncio.run(flow())
