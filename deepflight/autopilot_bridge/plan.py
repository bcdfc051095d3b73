"""What the vehicle has been told to fly: the mission, the fence and the rally points (SPEC §4).

A ground station uploads each of the three plans of MAVLink's mission protocol
(MAV_MISSION_TYPE MISSION, FENCE, RALLY) on its own; the vehicle keeps the last complete
upload of each, never a partial one (``protocol/missions.py`` hands over a plan only when its
last item has arrived and every item passed :func:`check_item`). Items stay as the wire
gave them (MISSION_ITEM_INT fields, latitude and longitude in 1e-7 degrees), so a download
returns exactly what was uploaded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M  # the dialect protocol/wire.py speaks (importing it here would loop)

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


class Plan:
    """The vehicle's three plans and the mission's current item."""

    def __init__(self):
        self.items = {t: () for t in PLAN_TYPES}
        self.current_seq = 0  # the mission item flown next (MISSION_CURRENT)

    def store(self, plan_type: int, items: tuple) -> None:
        self.items[plan_type] = tuple(items)
        if plan_type == MISSION:
            self.current_seq = 0

    def clear(self, plan_type: int) -> None:
        self.store(plan_type, ())

    @property
    def mission(self) -> tuple:
        return self.items[MISSION]
