"""MAVSDK (the native 4.x binding) uploads, downloads and clears missions, fences and rally
points on the simulated vehicle, as it does on PX4: its Mission plugin (MissionPlan), its
MissionRaw plugin, and a QGroundControl .plan imported by MissionRaw."""
import json
import math

import pytest
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.mission_raw import MissionItem as RawItem

from sitl_helpers import Vehicle, mavsdk_autopilot

pytestmark = pytest.mark.slow

LAT, LON = 47.397742, 8.545594
NAN = float("nan")


def _item(n_m, e_m, speed=NAN, radius=NAN):
    lat = LAT + n_m / 111_320.0
    lon = LON + e_m / (111_320.0 * math.cos(math.radians(LAT)))
    return MissionItem(lat, lon, 2.0, speed, True, NAN, NAN, MissionItem.CameraAction.NONE, NAN, NAN, radius, NAN,
                       NAN, MissionItem.VehicleAction.NONE)


@pytest.fixture
def system(empty_scene):
    vehicle = Vehicle("--obstacles", empty_scene, speed=2.0)
    try:
        with mavsdk_autopilot(vehicle) as system:
            yield system
    finally:
        out, err = vehicle.stop()
        assert "Traceback" not in err, err


def test_the_mission_plugin_uploads_and_downloads_a_plan(system):
    mission = Mission(system)
    plan = MissionPlan([_item(20, 0, speed=1.0, radius=1.5), _item(20, 20), _item(0, 20)])
    mission.upload_mission(plan)
    got = mission.download_mission().mission_items
    assert len(got) == 3
    for want, have in zip(plan.mission_items, got):
        assert have.latitude_deg == pytest.approx(want.latitude_deg, abs=1e-7)
        assert have.longitude_deg == pytest.approx(want.longitude_deg, abs=1e-7)
        assert have.relative_altitude_m == pytest.approx(2.0)
    assert got[0].speed_m_s == pytest.approx(1.0) and got[0].acceptance_radius_m == pytest.approx(1.5)
    mission.clear_mission()
    assert mission.download_mission().mission_items == []


def test_mission_raw_carries_fences_rally_points_and_a_qgroundcontrol_plan(system, tmp_path):
    raw = MissionRaw(system)
    lat7, lon7 = int(LAT * 1e7), int(LON * 1e7)
    fence = [RawItem(i, 5, 5001, int(i == 0), 1, 4.0, 0.0, 0.0, 0.0, lat7 + dn, lon7 + de, 0.0, 1)
             for i, (dn, de) in enumerate([(-5000, -5000), (-5000, 5000), (5000, 5000), (5000, -5000)])]
    raw.upload_geofence(fence)
    assert [(i.command, i.x, i.y) for i in raw.download_geofence()] == [(5001, i.x, i.y) for i in fence]
    rally = [RawItem(0, 6, 5100, 1, 1, 0.0, 0.0, 0.0, 0.0, lat7 + 200, lon7 + 200, 3.0, 2)]
    raw.upload_rally_points(rally)
    assert [(i.command, i.x, i.z) for i in raw.download_rallypoints()] == [(5100, lat7 + 200, pytest.approx(3.0))]
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [], "version": 2}, "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 1, "hoverSpeed": 1,
                        "plannedHomePosition": [LAT, LON, 488], "items": [
                            {"type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
                             "params": [0, 0, 0, None, LAT, LON, 2], "AMSLAltAboveTerrain": None, "Altitude": 2,
                             "AltitudeMode": 1},
                            {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 2, "frame": 3,
                             "params": [0, 0, 0, None, LAT + 0.0002, LON, 2], "AMSLAltAboveTerrain": None,
                             "Altitude": 2, "AltitudeMode": 1},
                            {"type": "SimpleItem", "autoContinue": True, "command": 20, "doJumpId": 3, "frame": 2,
                             "params": [0, 0, 0, 0, 0, 0, 0]}]}}
    imported = raw.import_qgroundcontrol_mission_from_string(json.dumps(plan))
    raw.upload_mission(imported.mission_items)
    assert [i.command for i in raw.download_mission()] == [22, 16, 20]
    assert [(i.command, i.x) for i in raw.download_geofence()] == [(5001, i.x) for i in fence]  # untouched
