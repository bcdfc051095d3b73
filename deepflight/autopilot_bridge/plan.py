"""What the vehicle has been told to fly: the mission, the fence and the rally points (SPEC §4).

A ground station uploads each of the three plans of MAVLink's mission protocol
(MAV_MISSION_TYPE MISSION, FENCE, RALLY) on its own; the vehicle keeps the last complete
upload of each, never a partial one (``protocol/missions.py`` hands over a plan only when its
last item has arrived and every item passed :func:`check_item`). Items stay as the wire
gave them (MISSION_ITEM_INT fields, latitude and longitude in 1e-7 degrees), so a download
returns exactly what was uploaded; :meth:`Plan.local` places an item in the simulator's
frame (ENU metres from the origin, altitude above the ground plane, where home is), and
:class:`Fence` is the stored fence as shapes in that frame.

The mission's progress is the plan's too: the item flown now (``current_seq``, MISSION_CURRENT),
the mission's state (MISSION_STATE_*), and each item reached (MISSION_ITEM_REACHED). The
navigator's Mission mode moves it; the protocol is told through ``listeners`` and sends the
messages a ground station follows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M  # the dialect protocol/wire.py speaks (importing it here would loop)

from deepflight.link import frames

MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
PLAN_TYPES = (MISSION, FENCE, RALLY)
# How many items each plan may hold (ours: PX4 sizes its storage per type as well). A count
# above it is refused with MAV_MISSION_NO_SPACE before a single item is requested.
MAX_ITEMS = {MISSION: 500, FENCE: 64, RALLY: 10}

# The items each plan may hold, the ones SPEC §4 names.
COMMANDS = {
    MISSION: {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND,
              M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_CHANGE_SPEED},
    FENCE: {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, M.MAV_CMD_NAV_FENCE_RETURN_POINT},
    RALLY: {M.MAV_CMD_NAV_RALLY_POINT},
}
# Items that name no place (DO_ commands) come in MAV_FRAME_MISSION; the others in a global frame.
NO_POSITION = {M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_RETURN_TO_LAUNCH}
GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
MAX_ALT_M = 500.0  # an item's altitude beyond this (either way) is refused as out of range
RELATIVE_ALT_FRAMES = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
DEGE7 = 1e-7


@dataclass(frozen=True)
class PlanItem:
    """One item as MISSION_ITEM_INT carries it."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # latitude, 1e-7 degrees (or a local/unused value in MAV_FRAME_MISSION)
    y: int  # longitude, 1e-7 degrees
    z: float  # altitude (m), relative to home in the *_RELATIVE_ALT frames
    mission_type: int

    @classmethod
    def from_message(cls, msg) -> PlanItem:
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                   msg.param3, msg.param4, msg.x, msg.y, msg.z, getattr(msg, "mission_type", MISSION))


def check_item(item: PlanItem, plan_type: int) -> int:
    """MAV_MISSION_ACCEPTED, or the MAV_MISSION_RESULT that refuses the item."""
    if item.command not in COMMANDS[plan_type]:
        return M.MAV_MISSION_UNSUPPORTED
    if item.command in NO_POSITION:
        if item.frame not in GLOBAL_FRAMES | {M.MAV_FRAME_MISSION}:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
    elif item.frame not in GLOBAL_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    params = (item.param1, item.param2, item.param3, item.param4)
    for n, v in enumerate(params):
        if math.isinf(v):  # NaN is MAVLink's "unused"; infinity is no value at all
            return M.MAV_MISSION_INVALID_PARAM1 + n
    if item.command not in NO_POSITION:
        if not -900_000_000 <= item.x <= 900_000_000:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not (math.isfinite(item.z) and abs(item.z) <= MAX_ALT_M):
            return M.MAV_MISSION_INVALID_PARAM7
    if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) and not item.param1 >= 0 \
            and not math.isnan(item.param1):
        return M.MAV_MISSION_INVALID_PARAM1  # a hold time or loiter time below zero
    if item.command == M.MAV_CMD_NAV_WAYPOINT and item.param2 < 0:
        return M.MAV_MISSION_INVALID_PARAM2  # an acceptance radius below zero
    if item.command == M.MAV_CMD_DO_CHANGE_SPEED and not (math.isnan(item.param2) or -2 <= item.param2 <= 100):
        return M.MAV_MISSION_INVALID_PARAM2  # speed: -1/-2 "no change"/"default", else 0..100 m/s
    if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION) \
            and not item.param1 > 0:
        return M.MAV_MISSION_INVALID_PARAM1  # a circle's radius
    if item.command in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION) \
            and not (math.isfinite(item.param1) and item.param1 >= 3):
        return M.MAV_MISSION_INVALID_PARAM1  # a polygon has three vertices at least
    return M.MAV_MISSION_ACCEPTED


def names_no_place(item: PlanItem) -> bool:
    """A LAND or TAKEOFF item at latitude and longitude 0 (or an item without a position):
    flown where the vehicle is, as PX4 and ArduCopter fly it."""
    return item.command in NO_POSITION or (item.x == 0 and item.y == 0)


class Fence:
    """The stored fence as shapes in the simulator's frame: inclusion and exclusion polygons
    (consecutive vertex items, param1 the vertex count) and circles (param1 the radius).
    Inside it means inside every inclusion shape (if there is one) and outside every
    exclusion shape, as PX4's geofence and ArduPilot's AC_PolyFence judge it."""

    def __init__(self, items: tuple, origin: frames.GeoOrigin):
        self.inclusions, self.exclusions = [], []  # ("circle", (x, y), r) or ("polygon", [(x, y), ...])
        i = 0
        while i < len(items):
            it = items[i]
            xy = _xy(it, origin)
            if it.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
                shape = ("circle", xy, float(it.param1))
                i += 1
            elif it.command in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
                n = int(it.param1)
                vertices = [_xy(v, origin) for v in items[i:i + n] if v.command == it.command]
                i += max(n, 1)
                if len(vertices) < 3:
                    continue  # a polygon cut short: nothing a vehicle can hold to
                shape = ("polygon", vertices)
            else:  # the return point: not a boundary
                i += 1
                continue
            inclusion = it.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                                       M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
            (self.inclusions if inclusion else self.exclusions).append(shape)

    def __bool__(self) -> bool:
        return bool(self.inclusions or self.exclusions)

    def contains(self, x: float, y: float) -> bool:
        if self.inclusions and not all(_inside(shape, x, y) for shape in self.inclusions):
            return False
        return not any(_inside(shape, x, y) for shape in self.exclusions)


def _xy(item: PlanItem, origin: frames.GeoOrigin) -> tuple:
    n, e, _ = frames.geodetic_to_ned(item.x * DEGE7, item.y * DEGE7, origin.alt_m, origin)
    x, y, _ = frames.ned_to_enu(n, e, 0.0)
    return x, y


def _inside(shape, x: float, y: float) -> bool:
    if shape[0] == "circle":
        (cx, cy), r = shape[1], shape[2]
        return math.hypot(x - cx, y - cy) <= r
    vertices, inside = shape[1], False  # even-odd rule
    for (x1, y1), (x2, y2) in zip(vertices, vertices[1:] + vertices[:1]):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


class Plan:
    """The vehicle's three plans, the mission's progress, and the frame its items are placed in."""

    def __init__(self, origin: frames.GeoOrigin = frames.GeoOrigin()):
        self.items = {t: () for t in PLAN_TYPES}
        self.origin = origin  # the vehicle's (VehicleProtocol sets it): where lat/lon 0 m lies
        self.current_seq = 0  # the mission item flown next (MISSION_CURRENT)
        self.state = M.MISSION_STATE_NO_MISSION
        self.version = 0  # counts mission uploads and clears: a mission being flown starts over
        self.fence = Fence((), origin)
        # objects with on_current(seq), on_reached(seq) and on_stored(plan_type): the protocol, the run log
        self.listeners = []

    def store(self, plan_type: int, items: tuple) -> None:
        self.items[plan_type] = tuple(items)
        if plan_type == MISSION:
            self.current_seq = 0
            self.version += 1
            self.state = M.MISSION_STATE_NOT_STARTED if items else M.MISSION_STATE_NO_MISSION
        elif plan_type == FENCE:
            self.fence = Fence(self.items[FENCE], self.origin)
        for lst in self.listeners:
            lst.on_stored(plan_type)

    def clear(self, plan_type: int) -> None:
        self.store(plan_type, ())

    @property
    def mission(self) -> tuple:
        return self.items[MISSION]

    def local(self, item: PlanItem) -> tuple:
        """(x, y, z): the item's place in the simulator's frame, z above the ground plane
        (home's altitude); x and y None for an item that names no place (:func:`names_no_place`)."""
        if names_no_place(item):
            x = y = None
        else:
            x, y = _xy(item, self.origin)
        z = item.z if item.frame in RELATIVE_ALT_FRAMES or item.frame == M.MAV_FRAME_MISSION \
            else item.z - self.origin.alt_m
        return x, y, z

    # -- progress (the navigator's Mission mode) ---------------------------------------------
    def set_current(self, seq: int) -> None:
        changed = seq != self.current_seq
        self.current_seq = seq
        if changed:
            for lst in self.listeners:
                lst.on_current(seq)

    def reached(self, seq: int) -> None:
        for lst in self.listeners:
            lst.on_reached(seq)

    def set_state(self, state: int) -> None:
        if state != self.state:
            self.state = state
            for lst in self.listeners:
                lst.on_current(self.current_seq)
