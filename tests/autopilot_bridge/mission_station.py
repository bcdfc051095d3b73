"""A ground station's mission upload over raw pymavlink, for the companion side's mission tests
(tests/link/test_mission.py, tests/onboard/test_fly_mission.py): items placed in metres north
and east of the vehicle's fixed geodetic origin (link/frames.py GeoOrigin, SPEC §4)."""
import math

from pymavlink import mavutil

from deepflight.link.frames import GeoOrigin, ned_to_geodetic

M = mavutil.mavlink
NAN = math.nan


def item(seq, north_m=0.0, east_m=0.0, alt_m=2.0, command=M.MAV_CMD_NAV_WAYPOINT,
         frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=(0.0, 0.0, 0.0, NAN), origin=GeoOrigin()):
    """One MISSION_ITEM_INT's fields, at (north_m, east_m) of the local frame's origin."""
    lat, lon, _ = ned_to_geodetic(north_m, east_m, 0.0, origin)
    return dict(seq=seq, frame=frame, command=command, current=int(seq == 0), autocontinue=1,
                param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt_m)


def land(seq):
    return item(seq, command=M.MAV_CMD_NAV_LAND, params=(0, 0, 0, NAN))


def upload(client, items, timeout_s=8.0):
    """Upload ``items`` (MISSION_COUNT, then answer each MISSION_REQUEST_INT); the final MISSION_ACK."""
    client.drain()
    client.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = client.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=timeout_s)
        assert m is not None, "the vehicle stopped answering the upload"
        if m.get_type() == "MISSION_ACK":
            return m
        it = items[m.seq]
        client.mav.mission_item_int_send(1, 1, it["seq"], it["frame"], it["command"], it["current"],
                                         it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                         it["param4"], it["x"], it["y"], it["z"], M.MAV_MISSION_TYPE_MISSION)
