"""A vehicle's mission as the runner flies it: legs in the local frame, and the progress along them.

:func:`plan_mission` turns the downloaded items (``link/mission.py`` :class:`MissionItem`, as
the wire gave them) into a :class:`MissionPlan`, placing each latitude and longitude in the
local ENU frame with the vehicle's home (:meth:`~deepflight.link.mission.Home.to_local`):

| item | what the runner does |
|---|---|
| NAV_WAYPOINT | a :class:`Leg` to it; reached within param2 m (0: ``DEFAULT_ACCEPT_RADIUS_M``), then held param1 s |
| NAV_LOITER_TIME | a leg to it, held param1 s there |
| NAV_TAKEOFF | passed: ``--takeoff`` or the pilot has already climbed |
| DO_CHANGE_SPEED | passed and noted: the runner flies the policy's own speed (SPEC §1's 1.0 m/s) |
| NAV_RETURN_TO_LAUNCH, NAV_LAND | the hand-back: the autopilot flies it and everything after it |

The altitude of an item is not flown either: the policy was trained at one altitude
(``fly --altitude``) and the runner holds it. A mission the runner cannot fly is refused with
:class:`MissionRefused` (one line, naming the item): none stored, no leg before the hand-back,
an item in a frame that places nothing on the earth, a command it does not know, a leg beyond
the geofence. :class:`MissionProgress` follows the legs (pure: positions and times in, what to
do out) so the runner's loop only acts on what it says.

Python 3.6 compatible: ships to the aircraft.
"""
import math
from typing import NamedTuple, Optional

from deepflight.link.mav import M
from deepflight.link.modes import Mode

# A waypoint's acceptance radius when the item leaves it 0: the goal task's arrival radius
# (sim/config.py GoalConfig.arrival_radius_m, the reward's safe distance), which the goal rule
# was measured with (docs/missions.md).
DEFAULT_ACCEPT_RADIUS_M = 2.0
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
# the legacy float frames carry degrees, the _INT ones 1e-7 degrees; MISSION_ITEM_INT carries both as 1e-7
HAND_BACK = {M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Mode.RTL, M.MAV_CMD_NAV_LAND: Mode.LAND}
LEG_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME)


class MissionRefused(ValueError):
    """A mission the runner cannot fly; the text is one line naming the item."""


class Leg(NamedTuple):
    """One leg: fly to (x, y) (ENU metres, local frame), reached within ``accept_radius_m``,
    then hold there ``hold_s`` seconds (of camera time)."""

    seq: int
    x_m: float
    y_m: float
    accept_radius_m: float
    hold_s: float


class HandBack(NamedTuple):
    """The item the autopilot is given: ``seq``, and the mode that does it when the autopilot's
    mission mode is refused (LAND or RTL)."""

    seq: int
    mode: object  # a modes.Mode


class MissionPlan(NamedTuple):
    legs: tuple  # of Leg, in order
    hand_back: Optional[HandBack]  # None: hold after the last leg
    passed: tuple  # seqs of items done before flying (takeoff) or not applied (speed changes)
    notes: tuple  # one line each: what the runner does not do as the item says


def _name(command):
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else "MAV_CMD %d" % command


def plan_mission(items, home, item0_is_home=False, start=None, geofence_m=math.inf):
    """The :class:`MissionPlan` of ``items`` (a sequence of MissionItem); ``home`` places their
    latitudes and longitudes. ``item0_is_home``: item 0 is ArduPilot's home, not flown.
    ``start`` (x, y): where the vehicle is; a leg farther than ``geofence_m`` from it is refused."""
    if not items:
        raise MissionRefused("the vehicle has no mission stored: upload one first (QGroundControl, MAVSDK, pymavlink)")
    legs, passed, notes = [], [], []
    hand_back = None
    for item in items:
        if item0_is_home and item.seq == 0:
            passed.append(item.seq)
            continue
        what = "item %d (%s)" % (item.seq, _name(item.command))
        if item.command in HAND_BACK:
            hand_back = HandBack(item.seq, HAND_BACK[item.command])
            break
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            passed.append(item.seq)
        elif item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            passed.append(item.seq)
            notes.append("%s: %g m/s not applied, the runner flies the policy's own speed" % (what, item.param2))
        elif item.command in LEG_COMMANDS:
            if item.frame not in GLOBAL_FRAMES:
                raise MissionRefused("%s: frame %d places nothing on the earth (the runner flies global frames: "
                                     "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and its kin)" % (what, item.frame))
            if not (-900000000 <= item.x <= 900000000 and -1800000000 <= item.y <= 1800000000):
                raise MissionRefused("%s: latitude %d / longitude %d (1e-7 degrees) out of range"
                                     % (what, item.x, item.y))
            x, y = home.to_local(item.x / 1e7, item.y / 1e7)
            hold = item.param1 if math.isfinite(item.param1) and item.param1 > 0 else 0.0
            radius = DEFAULT_ACCEPT_RADIUS_M
            if item.command == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 > 0:
                radius = item.param2
            if start is not None and math.hypot(x - start[0], y - start[1]) > geofence_m:
                raise MissionRefused("%s lies %.0f m away, beyond the geofence of %g m (--geofence)"
                                     % (what, math.hypot(x - start[0], y - start[1]), geofence_m))
            legs.append(Leg(item.seq, x, y, radius, hold))
        else:
            raise MissionRefused("%s: not an item the runner flies (waypoints, loiter-time, takeoff, "
                                 "change-speed, return and land)" % what)
    if not legs:
        raise MissionRefused("the mission has no waypoint to fly%s" % (
            " before item %d (%s)" % (hand_back.seq, hand_back.mode.value) if hand_back else ""))
    return MissionPlan(tuple(legs), hand_back, tuple(passed), tuple(notes))


# What MissionProgress.update says to do.
FLY, HOLD, DONE = "fly", "hold", "done"


class Progress(NamedTuple):
    action: str  # FLY toward ``leg``, HOLD at it (zero speed and yaw rate), or DONE: the legs are flown
    leg: Optional[Leg]  # the leg flown or held (DONE: None)
    distance_m: float  # to ``leg`` (DONE: nan)
    arrived: Optional[Leg] = None  # a leg reached by this update (its hold begins, if any)
    left: Optional[Leg] = None  # a leg finished by this update (reached and held): the next is current


class MissionProgress(object):
    """Where the runner is along the plan's legs. ``update(t_s, x, y)`` with the decision's
    time and the vehicle's position (ENU metres) says what to fly now."""

    def __init__(self, plan):
        self.plan = plan
        self.index = 0
        self.reached = 0
        self._hold_until = None
        self.distance_flown_m = 0.0
        self._last_xy = None

    @property
    def leg(self):
        return self.plan.legs[self.index] if self.index < len(self.plan.legs) else None

    def update(self, t_s, x, y):
        if self._last_xy is not None:
            self.distance_flown_m += math.hypot(x - self._last_xy[0], y - self._last_xy[1])
        self._last_xy = (x, y)
        arrived = left = None
        while self.leg is not None:
            leg = self.leg
            d = math.hypot(leg.x_m - x, leg.y_m - y)
            if self._hold_until is None:
                if d > leg.accept_radius_m:
                    return Progress(FLY, leg, d, arrived, left)
                arrived = leg
                self.reached += 1
                self._hold_until = t_s + leg.hold_s
            if t_s < self._hold_until:
                return Progress(HOLD, leg, d, arrived, left)
            self._hold_until = None
            self.index += 1
            left = leg
        return Progress(DONE, None, math.nan, arrived, left)
