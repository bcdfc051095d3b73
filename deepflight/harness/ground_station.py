"""The harness as a ground station: the missions it plans and uploads, and their plan files.

A :class:`GroundMission` is what a user plans in QGroundControl: waypoints in the simulator's
frame (ENU metres), each reached within ``radius_m`` at the flight's altitude, then a LAND.
:meth:`GroundMission.items` turns it into the MISSION_ITEM_INTs a ground station writes,
placed on the earth with the vehicle's HOME_POSITION (``link/mission.py`` ``Home.to_global``,
the inverse of the runner's ``Home.to_local``; MISSION_ITEM_INT's 1e-7 degrees place a point
within 0.6 cm): NAV_WAYPOINT items in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT with the acceptance
radius in param2, and NAV_LAND at the last one. On ArduPilot item 0 is home (what Mission
Planner and QGC write there; the vehicle and the runner skip it).

:func:`upload` stores them through a real client (``link/mission.py`` ``Mission.upload``:
MISSION_COUNT, each MISSION_REQUEST_INT answered, MISSION_ACK); :func:`goal_mission` is the
env's goal task as a mission (one waypoint at the goal, the env's arrival radius and
altitude); :func:`forest_mission` the demo's three legs. ``ground/planfile.py`` keeps a
mission as a QGroundControl ``.plan`` file, which ``deepflight view --mission`` draws.
"""
import math
from typing import NamedTuple

from deepflight.link.mav import M
from deepflight.link.mission import Home, MissionItem

NAN = float("nan")


class GroundMission(NamedTuple):
    waypoints: tuple  # ((x, y), ...) ENU metres, the simulator's (and the vehicle's local) frame
    radius_m: float  # each waypoint's acceptance radius (param2)
    alt_m: float  # above home (the flight's altitude)

    def first_seq(self, item0_is_home):
        return 1 if item0_is_home else 0

    def waypoint_seq(self, k, item0_is_home):
        """The item seq of waypoint ``k``."""
        return self.first_seq(item0_is_home) + k

    def land_seq(self, item0_is_home):
        """The LAND item's seq: MISSION_CURRENT there means the runner handed the landing back."""
        return self.first_seq(item0_is_home) + len(self.waypoints)

    def items(self, home, item0_is_home=False):
        """The mission's MissionItems, placed on the earth with ``home`` (a link.mission.Home)."""
        out = []
        if item0_is_home:
            out.append(_item(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, NAN),
                             home.lat_deg, home.lon_deg, home.alt_m))
        for x, y in self.waypoints:
            lat, lon = home.to_global(x, y)
            out.append(_item(len(out), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                             (0.0, self.radius_m, 0.0, NAN), lat, lon, self.alt_m))
        lat, lon = home.to_global(*self.waypoints[-1])
        out.append(_item(len(out), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, NAN),
                         lat, lon, 0.0))
        return tuple(out)


def _item(seq, frame, command, params, lat_deg, lon_deg, z):
    return MissionItem(seq, frame, command, int(seq == 0), 1, params[0], params[1], params[2], params[3],
                       int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(z))


def goal_mission(goal, env_config):
    """The env's goal task as a mission: one waypoint at ``goal`` (x, y) within the env's arrival
    radius, at the env's altitude, then LAND."""
    return GroundMission(((float(goal[0]), float(goal[1])),), env_config.goal.arrival_radius_m,
                         env_config.altitude_m)


def forest_mission(start, legs_m=(25.0, 25.0, 25.0), turns_rad=(0.0, 0.6, -0.6), radius_m=2.0, alt_m=2.0):
    """Waypoints through the forest from ``start`` (x, y, yaw): leg ``i`` is ``legs_m[i]`` long and
    turns ``turns_rad[i]`` from the one before (the first from the start heading)."""
    if len(legs_m) != len(turns_rad) or not legs_m:
        raise ValueError("forest_mission: one turn per leg, and one leg at least")
    x, y, heading = start
    points = []
    for length, turn in zip(legs_m, turns_rad):
        heading += turn
        x, y = x + length * math.cos(heading), y + length * math.sin(heading)
        points.append((x, y))
    return GroundMission(tuple(points), radius_m, alt_m)


def upload(client, mission, feed=None):
    """Upload ``mission`` to the vehicle ``client`` (a link.client.VehicleClient that has heard
    its heartbeat), placed with the vehicle's HOME_POSITION; returns the items uploaded.
    ``link.errors.LinkError`` (or its MissionError) when the vehicle does not take it."""
    home = client.mission.home(feed=feed)
    items = mission.items(home, client.connection.autopilot.mission_item0_is_home)
    client.mission.upload(items, feed=feed)
    return items


__all__ = ["GroundMission", "Home", "goal_mission", "forest_mission", "upload"]
