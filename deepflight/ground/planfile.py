"""A mission as a QGroundControl ``.plan`` file (its JSON format, version 1): written by
``deepflight demo --mission`` beside its logs, read by ``deepflight view --mission FILE`` (the
view sends nothing, so it cannot download the mission; the file is what the user planned),
and the waypoints placed in the local frame with the vehicle's HOME_POSITION.
"""
import json
import math

from deepflight.link.mav import M


def write_plan(path, items, home):
    """``items`` as a QGroundControl ``.plan`` file (its JSON format, version 1), home as its
    planned home position."""
    plan = {"fileType": "Plan", "version": 1, "groundStation": "deepflight",
            "mission": {"version": 2, "firmwareType": M.MAV_AUTOPILOT_PX4, "vehicleType": M.MAV_TYPE_QUADROTOR,
                        "cruiseSpeed": 1.0, "hoverSpeed": 1.0,
                        "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
                        "items": [{"type": "SimpleItem", "autoContinue": bool(it.autocontinue), "command": it.command,
                                   "doJumpId": it.seq + 1, "frame": it.frame,
                                   "params": [None if math.isnan(p) else p for p in
                                              (it.param1, it.param2, it.param3, it.param4)]
                                   + [it.x / 1e7, it.y / 1e7, it.z]} for it in items]},
            "geoFence": {"version": 2, "circles": [], "polygons": []},
            "rallyPoints": {"version": 2, "points": []}}
    with open(path, "w") as f:
        json.dump(plan, f, indent=1)


def read_plan(path):
    """The (seq, command, lat_deg, lon_deg, radius_m) of each item of a QGroundControl ``.plan``
    file (simple items; ValueError, one line naming the file, for anything else)."""
    try:
        with open(path) as f:
            plan = json.load(f)
        items = plan["mission"]["items"]
        out = []
        for seq, it in enumerate(items):
            if it.get("type") != "SimpleItem":
                raise ValueError("item %d is a %s: only simple items are read" % (seq, it.get("type")))
            p = it["params"]
            out.append((seq, int(it["command"]), p[4], p[5], p[1] if p[1] is not None else 0.0))
        return out
    except OSError as e:
        raise ValueError("%s: cannot read it (%s)" % (path, e.strerror or e)) from None
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise ValueError("%s: not a QGroundControl plan file (%s)" % (path, e)) from None


def plan_waypoints(plan_items, home):
    """The waypoints of :func:`read_plan`'s items in the local frame of ``home``: ((seq, x, y,
    radius_m), ...), the NAV_WAYPOINT and NAV_LOITER_TIME items (ArduPilot's item 0, home, is
    the caller's to leave out)."""
    out = []
    for seq, command, lat, lon, radius in plan_items:
        if command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) and lat is not None and lon is not None:
            x, y = home.to_local(lat, lon)
            out.append((seq, x, y, radius if radius > 0 else 2.0))
    return tuple(out)
