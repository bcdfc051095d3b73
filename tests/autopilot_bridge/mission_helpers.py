"""A raw pymavlink ground station's side of the mission protocol, for the tests: items placed
in metres from the vehicle's home, upload (answering each request) and download."""
import math

from pymavlink import mavutil

M = mavutil.mavlink
HOME_LAT, HOME_LON = 473977420, 85455940
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY


def _wp(seq, north_m=0.0, east_m=0.0, alt=2.0, command=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        params=(0.0, 2.0, 0.0, math.nan), mission_type=MISSION):
    lat = HOME_LAT + int(round(north_m / 111_320.0 * 1e7))
    lon = HOME_LON + int(round(east_m / (111_320.0 * math.cos(math.radians(47.397742))) * 1e7))
    return dict(seq=seq, frame=frame, command=command, current=int(seq == 0), autocontinue=1,
                param1=params[0], param2=params[1], param3=params[2], param4=params[3], x=lat, y=lon, z=alt,
                mission_type=mission_type)


def _send_item(c, item):
    c.mav.mission_item_int_send(1, 1, item["seq"], item["frame"], item["command"], item["current"],
                                item["autocontinue"], item["param1"], item["param2"], item["param3"],
                                item["param4"], item["x"], item["y"], item["z"], item["mission_type"])


def upload(c, items, mission_type=MISSION, answer=None):
    """Upload ``items`` as a ground station does: answer each request; ``answer(req)`` may
    replace the item sent for a request (None: the item asked for). Returns the final MISSION_ACK."""
    c.drain()
    c.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        m = c.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=8)
        assert m is not None, "the vehicle stopped answering"
        if m.get_type() == "MISSION_ACK":
            return m
        assert m.mission_type == mission_type
        item = answer(m) if answer is not None else items[m.seq]
        if item is not None:
            _send_item(c, item)


def download(c, mission_type=MISSION):
    c.drain()
    c.mav.mission_request_list_send(1, 1, mission_type)
    count = c.recv("MISSION_COUNT", cond=lambda m: m.mission_type == mission_type)
    items = []
    for seq in range(count.count):
        c.mav.mission_request_int_send(1, 1, seq, mission_type)
        items.append(c.recv("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
    c.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
    return items


