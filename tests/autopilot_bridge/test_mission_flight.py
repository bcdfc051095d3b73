"""The vehicle flies its stored mission (SPEC §6), over real UDP against ``deepflight sitl``
with a raw pymavlink ground station: PX4's AUTO.MISSION and ArduCopter's AUTO item by item,
MISSION_CURRENT and MISSION_ITEM_REACHED as a ground station follows them, straight legs
blind to the trees, the fence's breach action, and a ground station's mode change.

The vehicle flies alone (the station only starts it), so where it goes does not depend on
how fast this machine answers; positions are checked with metres of margin."""
import math

import pytest
from pymavlink.dialects.v20 import common as M

from mission_helpers import FENCE, _wp, upload
from mode_helpers import ACCEPTED, AUTO, CRTL, DENIED, GUIDED, HOLD, MISSION, Gcs, scene

pytestmark = pytest.mark.slow
SPEED = 8.0
ACTIVE, PAUSED, COMPLETE = M.MISSION_STATE_ACTIVE, M.MISSION_STATE_PAUSED, M.MISSION_STATE_COMPLETE
TAKEOFF_ITEM = dict(command=M.MAV_CMD_NAV_TAKEOFF, params=(0, 0, 0, math.nan))


def _north_east(g):
    return g.pos.x, g.pos.y


def _fly(g, timeout=60):
    """Until the vehicle has disarmed (a landing at the end of the mission)."""
    assert g.pump(3, lambda: g.armed)
    return g.pump(timeout, lambda: not g.armed)


def test_px4_flies_every_item_in_order_and_lands_where_the_mission_ends(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path), speed=SPEED)
    g = Gcs(c)
    items = [_wp(0, **TAKEOFF_ITEM, alt=3.0), _wp(1, 12, 0, alt=3.0, params=(0, 1.0, 0, math.nan)),
             _wp(2, command=M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, params=(1, 2.0, -1, 0)),
             _wp(3, 12, 10, alt=3.0, command=M.MAV_CMD_NAV_LOITER_TIME, params=(2.0, 0, 0, math.nan)),
             dict(_wp(4, command=M.MAV_CMD_NAV_LAND, params=(0, 0, 0, math.nan)), x=0, y=0)]
    assert upload(c, items).type == M.MAV_MISSION_ACCEPTED
    assert g.arm() == ACCEPTED
    assert g.px4_mode(4, 4) == ACCEPTED and g.wait_mode(MISSION)
    assert _fly(g), f"still armed; reached {g.reached}, said {g.texts[-8:]}"
    assert g.reached == [0, 1, 2, 3, 4], g.reached
    assert [seq for seq, _ in g.current if seq > 0][:1] == [1]
    assert g.current[-1] == (4, COMPLETE) or g.pump(2, lambda: g.current[-1] == (4, COMPLETE)), g.current[-3:]
    n, e = _north_east(g)
    assert math.hypot(n - 12, e - 10) < 1.5, (n, e)  # landed at the loiter point (LAND at lat/lon 0: in place)
    assert "Landing detected" in " ".join(g.texts) and g.mode == MISSION


def test_px4_climbs_to_a_first_waypoint_from_the_ground(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path), speed=SPEED)
    g = Gcs(c)
    assert upload(c, [_wp(0, 8, 0, alt=4.0, params=(0, 1.0, 0, math.nan))]).type == M.MAV_MISSION_ACCEPTED
    assert g.arm() == ACCEPTED and g.px4_mode(4, 4) == ACCEPTED
    assert g.said("Mission takeoff to 4.0 m")
    assert g.pump(30, lambda: g.reached == [0]), g.texts[-5:]
    assert g.pump(2, lambda: g.current and g.current[-1] == (0, COMPLETE))
    assert g.up_m > 3.0 and g.mode == MISSION  # the mission is over: it holds at the last point, in Mission
    assert g.pump(3) and abs(g.pos.x - 8.0) < 0.3 and abs(g.up_m - 4.0) < 0.3 and g.armed


def test_copter_takes_off_only_at_a_takeoff_item_and_returns_at_an_rtl_item(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--autopilot", "ardupilot", "--obstacles", scene(tmp_path), speed=SPEED)
    g = Gcs(c)
    home = _wp(0)  # ArduPilot's item 0 is home, as ground stations upload it: never flown
    assert upload(c, [home]).type == M.MAV_MISSION_ACCEPTED
    assert g.copter_mode(GUIDED) == ACCEPTED and g.arm() == ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START, 0, 0) != ACCEPTED  # home alone is no mission
    assert upload(c, [home, _wp(1, 10, 0, alt=3.0)]).type == M.MAV_MISSION_ACCEPTED
    # armed on the ground, AUTO needs a takeoff item first (ArduCopter's ModeAuto::init)
    assert g.command(M.MAV_CMD_MISSION_START, 0, 0) != ACCEPTED and g.said("Auto: Missing Takeoff Cmd")
    assert g.wait_mode(GUIDED, 2) and g.reached == []
    assert upload(c, [home, _wp(1, **TAKEOFF_ITEM, alt=3.0), _wp(2, 10, 0, alt=3.0),
                      _wp(3, command=M.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=M.MAV_FRAME_MISSION,
                          params=(0, 0, 0, 0))]).type == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START, 0, 0) == ACCEPTED and g.wait_mode(AUTO)
    assert g.pump(30, lambda: g.mode == CRTL), (g.reached, g.texts[-5:])  # flew 1 and 2, then RTL
    assert g.reached[:2] == [1, 2] and "Reached command #2" in g.texts
    assert _fly(g, 60) and math.hypot(*_north_east(g)) < 1.0  # home, landed, disarmed


def test_a_mission_leg_is_blind_to_the_trees(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path, [(0.0, 8.0, 0.5)]), speed=SPEED)
    g = Gcs(c)
    assert upload(c, [_wp(0, **TAKEOFF_ITEM, alt=2.0), _wp(1, 16, 0, alt=2.0)]).type == M.MAV_MISSION_ACCEPTED
    assert g.arm() == ACCEPTED and g.px4_mode(4, 4) == ACCEPTED
    assert g.said("collision", 30), g.texts[-5:]
    assert g.reached == [0] and g.pump(3, lambda: not g.armed)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_leaving_the_fence_takes_the_breach_action(vehicle_factory, tmp_path, autopilot):
    v, c = vehicle_factory("--autopilot", autopilot, "--obstacles", scene(tmp_path), speed=SPEED)
    g = Gcs(c)
    fence = [_wp(0, command=M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, params=(8.0, 0, 0, 0), alt=0.0,
                 mission_type=FENCE)]
    assert upload(c, fence, mission_type=FENCE).type == M.MAV_MISSION_ACCEPTED
    assert upload(c, [_wp(0, **TAKEOFF_ITEM, alt=2.0), _wp(1, 30, 0, alt=2.0)]).type == M.MAV_MISSION_ACCEPTED
    if autopilot == "px4":
        assert g.arm() == ACCEPTED and g.px4_mode(4, 4) == ACCEPTED
        assert g.said("Geofence violation, holding", 30) and g.wait_mode(HOLD, 3)
        assert g.pump(4) and 8.0 < g.pos.x < 14.0  # stopped past the circle: braking from 5 m/s at 4 m/s² takes 4.5 m
    else:
        g.set_param("FENCE_ENABLE", 1, int_param=True)
        assert g.copter_mode(GUIDED) == ACCEPTED and g.arm() == ACCEPTED
        assert upload(c, [_wp(0), _wp(1, **TAKEOFF_ITEM, alt=2.0), _wp(2, 30, 0, alt=2.0)]).type \
            == M.MAV_MISSION_ACCEPTED  # with home at item 0
        assert g.command(M.MAV_CMD_MISSION_START, 0, 0) == ACCEPTED
        assert g.said("Fence breached, returning", 30) and g.wait_mode(CRTL, 3)
        assert _fly(g, 60) and math.hypot(*_north_east(g)) < 1.0
    assert g.reached == ([0] if autopilot == "px4" else [1])


def test_a_ground_station_mode_change_pauses_the_mission_and_mission_mode_resumes_it(vehicle_factory, tmp_path):
    v, c = vehicle_factory("--obstacles", scene(tmp_path), speed=SPEED)
    g = Gcs(c)
    assert upload(c, [_wp(0, **TAKEOFF_ITEM, alt=2.0), _wp(1, 25, 0, alt=2.0), _wp(2, 25, 5, alt=2.0)]).type \
        == M.MAV_MISSION_ACCEPTED
    assert g.arm() == ACCEPTED and g.px4_mode(4, 4) == ACCEPTED
    assert g.pump(30, lambda: g.pos is not None and g.pos.x > 8.0)
    assert g.px4_mode(4, 3) == ACCEPTED and g.wait_mode(HOLD)  # the station takes over at once
    assert g.pump(3, lambda: g.current and g.current[-1] == (1, PAUSED)), g.current[-3:]
    assert g.pump(6, lambda: abs(g.pos.vx) < 0.1)  # braked
    n_hold = g.pos.x
    assert g.pump(2) and abs(g.pos.x - n_hold) < 0.3 and n_hold < 20.0  # holding, not flying on
    assert g.command(M.MAV_CMD_MISSION_START, float("nan")) == ACCEPTED and g.wait_mode(MISSION)
    assert g.pump(30, lambda: g.reached == [0, 1, 2]), g.reached
    assert g.command(M.MAV_CMD_MISSION_START, 7) == DENIED  # an item the mission does not have
