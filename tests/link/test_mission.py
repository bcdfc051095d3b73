"""The companion's side of the mission protocol (link/mission.py) against a real `deepflight
sitl` process over UDP, a raw pymavlink ground station uploading: download, set_current, home,
and the errors of a silent link."""
import math

import pytest
from pymavlink import mavutil

from deepflight.common.clock import MonotonicClock
from deepflight.link import mission as link_mission
from deepflight.link.client import VehicleClient
from deepflight.link.errors import LinkError
from mission_station import item, land, upload
from sitl_helpers import Client, Vehicle, free_udp_port

M = mavutil.mavlink
ITEMS = [item(0, command=M.MAV_CMD_NAV_TAKEOFF, params=(0, 0, 0, math.nan)), item(1, 20.0, 5.0),
         item(2, 20.0, 25.0, params=(3.0, 1.5, 0.0, math.nan)),
         item(3, command=M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, params=(1, 0.8, -1, 0)),
         land(4)]


@pytest.fixture
def pair(empty_scene):
    vehicle = Vehicle("--obstacles", empty_scene, client_ports=2)
    gcs = Client(vehicle.client_ports[1], vehicle.port)
    client = VehicleClient("udpin:127.0.0.1:%d" % vehicle.client_ports[0], MonotonicClock())
    client.connection.conn.last_address = ("127.0.0.1", vehicle.port)
    try:
        client.connection.wait_autopilot(20.0)
        yield vehicle, gcs, client
    finally:
        client.close()
        gcs.close()
        vehicle.stop()


def test_download_returns_the_uploaded_items_and_set_current_moves_mission_current(pair):
    vehicle, gcs, client = pair
    assert client.mission.download() == ()  # nothing stored yet
    assert upload(gcs, ITEMS).type == M.MAV_MISSION_ACCEPTED
    got = client.mission.download()
    assert [i.seq for i in got] == [0, 1, 2, 3, 4]
    for want, have in zip(ITEMS, got):
        assert isinstance(have, link_mission.MissionItem)
        assert (have.frame, have.command, have.x, have.y) == (want["frame"], want["command"], want["x"], want["y"])
        assert have.z == pytest.approx(want["z"])
        for k in ("param1", "param2", "param3"):
            assert getattr(have, k) == pytest.approx(want[k])
    # the ground station sees the item the companion names
    gcs.drain()
    client.mission.set_current(2)
    assert client.mission.current_seq == 2
    cur = gcs.recv("MISSION_CURRENT", cond=lambda m: m.seq == 2)
    assert cur is not None and cur.total == 5
    with pytest.raises(LinkError, match=r"mission.set_current\(9\): .*did not show item 9"):
        client.mission.set_current(9, timeout_s=0.6)  # no such item: the vehicle refuses it
    # home: the vehicle's local frame on the earth; the item 20 m north, 5 m east of the origin is there
    home = client.mission.home()
    x, y = home.to_local(got[1].x / 1e7, got[1].y / 1e7)
    assert (x, y) == pytest.approx((5.0, 20.0), abs=0.02)


def test_a_silent_port_is_a_clear_error_naming_what_did_not_come():
    client = VehicleClient("udpin:127.0.0.1:%d" % free_udp_port(), MonotonicClock())
    client.connection.conn.last_address = ("127.0.0.1", free_udp_port())  # nobody listens there
    client.connection.target_system = 1
    try:
        with pytest.raises(LinkError, match=r"^mission.download\(\): no MISSION_COUNT from the vehicle after 8 "
                                            r"requests 0.25 s apart$"):
            client.mission.download()
        with pytest.raises(LinkError, match=r"^mission.home\(\): no HOME_POSITION"):
            client.mission.home(timeout_s=0.3)
    finally:
        client.close()


class _FakeMsg(object):
    def __init__(self, kind, **fields):
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self):
        return self._kind


def test_a_count_beyond_a_missions_room_is_refused_without_asking_for_items(monkeypatch):
    client = VehicleClient("udpin:127.0.0.1:%d" % free_udp_port(), MonotonicClock())
    client.connection.conn.last_address = ("127.0.0.1", free_udp_port())
    asked = []
    mav = client.connection.conn.mav
    monkeypatch.setattr(mav, "mission_request_list_send", lambda *a: client.mission._handle(
        _FakeMsg("MISSION_COUNT", count=65535, mission_type=0), 0.0))
    monkeypatch.setattr(mav, "mission_request_int_send", lambda *a: asked.append(a))
    try:
        with pytest.raises(LinkError, match=r"holds 65535 items, more than a mission has room for \(500\)"):
            client.mission.download()
        assert asked == []
    finally:
        client.close()
