"""onboard/mission.py: a mission's items as legs in the local frame (placed by frames.py's
flat earth), its acceptance and hold defaults, the hand-back, refusals, and the progress along
the legs."""
import math

import pytest
from pymavlink import mavutil

from deepflight.link import frames
from deepflight.link.mission import Home, MissionItem
from deepflight.link.modes import Mode
from deepflight.onboard import mission as om

M = mavutil.mavlink
O = frames.GeoOrigin()
# home 3 m east, 4 m north of the local origin, on the ground
HOME_LAT, HOME_LON, _ = frames.ned_to_geodetic(4.0, 3.0, 0.0, O)
HOME = Home(HOME_LAT, HOME_LON, O.alt_m, 3.0, 4.0, 0.0)


def it(seq, north=0.0, east=0.0, command=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
       p1=0.0, p2=0.0):
    lat, lon, _ = frames.ned_to_geodetic(north, east, 0.0, O)
    return MissionItem(seq, frame, command, 0, 1, p1, p2, 0.0, math.nan, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), 2.0)


def test_items_become_legs_in_the_local_enu_frame_with_their_radius_and_hold():
    items = [it(0, command=M.MAV_CMD_NAV_TAKEOFF), it(1, 30.0, 10.0), it(2, 30.0, 40.0, p1=3.0, p2=1.5),
             it(3, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED, p2=0.8),
             it(4, -20.0, 40.0, command=M.MAV_CMD_NAV_LOITER_TIME, p1=5.0, p2=9.0),
             it(5, command=M.MAV_CMD_NAV_LAND), it(6, 5.0, 5.0)]
    plan = om.plan_mission(items, HOME)
    assert [leg.seq for leg in plan.legs] == [1, 2, 4]
    # lat/lon -> NED by frames.py around the local origin, ENU (east, north); 1e-7 degrees ~ 1 cm
    for leg, (n, e) in zip(plan.legs, [(30.0, 10.0), (30.0, 40.0), (-20.0, 40.0)]):
        assert (leg.x_m, leg.y_m) == pytest.approx((e, n), abs=0.02)
    assert [leg.accept_radius_m for leg in plan.legs] == [om.DEFAULT_ACCEPT_RADIUS_M, 1.5, om.DEFAULT_ACCEPT_RADIUS_M]
    assert om.DEFAULT_ACCEPT_RADIUS_M == 2.0  # the goal task's arrival radius
    assert [leg.hold_s for leg in plan.legs] == [0.0, 3.0, 5.0]
    assert plan.hand_back == om.HandBack(5, Mode.LAND)  # item 6 is the autopilot's, after the hand-back
    assert plan.passed == (0, 3)
    assert len(plan.notes) == 1 and "0.8 m/s not applied" in plan.notes[0]


def test_rtl_hands_back_and_a_mission_without_either_holds_after_its_last_leg():
    rtl = om.plan_mission([it(0, 10.0), it(1, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_NAV_RETURN_TO_LAUNCH)], HOME)
    assert rtl.hand_back == om.HandBack(1, Mode.RTL)
    assert om.plan_mission([it(0, 10.0), it(1, 20.0)], HOME).hand_back is None


def test_arduPilots_item_0_is_home_and_not_flown():
    plan = om.plan_mission([it(0), it(1, 10.0)], HOME, item0_is_home=True)
    assert [leg.seq for leg in plan.legs] == [1] and plan.passed == (0,)


@pytest.mark.parametrize("items, message", [
    ([], "no mission stored"),
    ([it(0, command=M.MAV_CMD_NAV_TAKEOFF), it(1, command=M.MAV_CMD_NAV_LAND)], "no waypoint to fly before item 1"),
    ([it(0, 10.0, frame=M.MAV_FRAME_LOCAL_NED)], r"item 0 \(MAV_CMD_NAV_WAYPOINT\): frame 1 places nothing"),
    ([it(0, 10.0), it(1, command=M.MAV_CMD_DO_JUMP)], r"item 1 \(MAV_CMD_DO_JUMP\): not an item the runner flies"),
    ([it(0, 200.0)], r"item 0 \(MAV_CMD_NAV_WAYPOINT\) lies 200 m away, beyond the geofence of 150 m"),
])
def test_a_mission_the_runner_cannot_fly_is_refused_naming_the_item(items, message):
    with pytest.raises(om.MissionRefused, match=message):
        om.plan_mission(items, HOME, start=(0.0, 0.0), geofence_m=150.0)


def test_progress_flies_holds_then_moves_on_and_ends():
    plan = om.plan_mission([it(0, 10.0, 0.0), it(1, 10.0, 10.0, p1=1.0), it(2, command=M.MAV_CMD_NAV_LAND)], HOME)
    p = om.MissionProgress(plan)
    first = p.update(0.0, 0.0, 0.0)
    assert first.action == om.FLY and first.leg.seq == 0 and first.distance_m == pytest.approx(10.0, abs=0.02)
    r = p.update(1.0, 0.0, 8.5)  # within 2 m of (0, 10): reached, no hold: the next leg at once
    assert r.arrived.seq == 0 and r.left.seq == 0 and r.action == om.FLY and r.leg.seq == 1
    r = p.update(2.0, 9.0, 10.0)  # within 2 m: held 1 s
    assert r.arrived.seq == 1 and r.left is None and r.action == om.HOLD
    assert p.update(2.5, 9.0, 10.0).action == om.HOLD
    r = p.update(3.0, 9.0, 10.0)
    assert r.action == om.DONE and r.left.seq == 1 and r.arrived is None
    assert p.reached == 2 and p.distance_flown_m == pytest.approx(8.5 + math.hypot(9.0, 1.5))
