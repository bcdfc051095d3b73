"""The mission protocol against the real vehicle over UDP, with a raw pymavlink ground station:
upload, download, clear, the current item, each plan type, and bad uploads that change nothing."""
import math
import time

import pytest
from pymavlink import mavutil

M = mavutil.mavlink
from mission_helpers import FENCE, MISSION, RALLY, _send_item, _wp, download, upload


MISSION_ITEMS = [_wp(0, command=M.MAV_CMD_NAV_TAKEOFF, params=(0, 0, 0, math.nan)), _wp(1, 20, 0),
                 _wp(2, 20, 20, params=(3.0, 1.5, 0, math.nan)),
                 _wp(3, command=M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, params=(1, 0.8, -1, 0)),
                 _wp(4, 0, 20, command=M.MAV_CMD_NAV_LOITER_TIME, params=(5, 0, 0, math.nan)),
                 _wp(5, command=M.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=M.MAV_FRAME_MISSION, params=(0, 0, 0, 0)),
                 _wp(6, command=M.MAV_CMD_NAV_LAND, params=(0, 0, 0, math.nan))]


def _fields(m):
    return (m.seq, m.frame, m.command, m.param1, m.param2, m.param3, m.x, m.y, m.z)


def _same(items, got):
    for want, m in zip(items, got):
        for k in ("seq", "frame", "command", "x", "y", "autocontinue"):
            assert getattr(m, k) == want[k], (k, want, m)
        for k in ("param1", "param2", "param3", "param4", "z"):
            a, b = getattr(m, k), want[k]
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b), (k, want, m)
    assert len(got) == len(items)


def test_a_mission_uploads_downloads_and_clears(vehicle_factory):
    v, c = vehicle_factory()
    assert download(c) == []
    ack = upload(c, MISSION_ITEMS)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    got = download(c)
    _same(MISSION_ITEMS, got)
    assert [m.current for m in got] == [1, 0, 0, 0, 0, 0, 0]
    cur = c.recv("MISSION_CURRENT", cond=lambda m: m.total == 7)
    assert cur.seq == 0 and cur.mission_state == M.MISSION_STATE_NOT_STARTED
    c.mav.mission_set_current_send(1, 1, 2)
    assert c.recv("MISSION_CURRENT", cond=lambda m: m.seq == 2) is not None
    c.mav.mission_set_current_send(1, 1, 7)  # no such item: said, nothing changes
    assert c.recv("STATUSTEXT", cond=lambda m: "does not exist" in m.text) is not None
    assert c.recv("MISSION_CURRENT").seq == 2
    c.mav.mission_clear_all_send(1, 1, MISSION)
    assert c.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(c) == []
    assert c.recv("MISSION_CURRENT", cond=lambda m: m.total == 0).mission_state == M.MISSION_STATE_NO_MISSION


def test_the_three_plans_are_kept_apart(vehicle_factory):
    v, c = vehicle_factory()
    fence = [_wp(i, n, e, command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, params=(4, 0, 0, 0),
                 mission_type=FENCE) for i, (n, e) in enumerate([(-50, -50), (-50, 50), (50, 50), (50, -50)])]
    fence.append(_wp(4, 10, 10, command=M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, params=(5, 0, 0, 0), mission_type=FENCE))
    rally = [_wp(0, 5, 5, command=M.MAV_CMD_NAV_RALLY_POINT, params=(0, 0, 0, 0), mission_type=RALLY)]
    assert upload(c, MISSION_ITEMS).type == M.MAV_MISSION_ACCEPTED
    assert upload(c, fence, FENCE).type == M.MAV_MISSION_ACCEPTED
    assert upload(c, rally, RALLY).type == M.MAV_MISSION_ACCEPTED
    _same(fence, download(c, FENCE))
    _same(rally, download(c, RALLY))
    _same(MISSION_ITEMS, download(c))
    c.mav.mission_clear_all_send(1, 1, FENCE)
    assert c.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(c, FENCE) == [] and len(download(c, RALLY)) == 1 and len(download(c)) == 7
    c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    assert c.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(c, RALLY) == [] and download(c) == []


@pytest.mark.parametrize("bad, result", [
    (dict(command=31010), M.MAV_MISSION_UNSUPPORTED),  # MAV_CMD_USER_1: not an item this vehicle flies
    (dict(frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(x=950_000_000), M.MAV_MISSION_INVALID_PARAM5_X),  # latitude beyond 90°
    (dict(y=-1_900_000_000), M.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(z=1e6), M.MAV_MISSION_INVALID_PARAM7),
    (dict(param2=-1.0), M.MAV_MISSION_INVALID_PARAM2),  # a negative acceptance radius
    (dict(param1=math.inf), M.MAV_MISSION_INVALID_PARAM1),
])
def test_a_bad_item_ends_the_upload_with_its_error_and_keeps_the_stored_mission(vehicle_factory, bad, result):
    v, c = vehicle_factory()
    assert upload(c, MISSION_ITEMS).type == M.MAV_MISSION_ACCEPTED
    items = [dict(_wp(0)), dict(_wp(1, 10, 10), **bad)]
    ack = upload(c, items)
    assert ack.type == result, ack
    _same(MISSION_ITEMS, download(c))  # the mission stored before is untouched


def test_out_of_sequence_items_are_asked_for_again_and_too_many_are_refused(vehicle_factory):
    v, c = vehicle_factory()
    items = [_wp(i, 5 * i, 0) for i in range(4)]
    sent = []

    def skip_ahead(req):  # answer the first request for item 1 with item 2 (a gap), and repeat item 0
        sent.append(req.seq)
        if sent.count(1) == 1 and req.seq == 1:
            return items[2]
        if sent.count(2) == 1 and req.seq == 2:
            _send_item(c, items[0])  # a stale repeat first: ignored
        return items[req.seq]

    assert upload(c, items, answer=skip_ahead).type == M.MAV_MISSION_ACCEPTED
    assert sent.count(1) >= 2  # item 1 was asked for again after the gap
    _same(items, download(c))
    c.drain()
    c.mav.mission_count_send(1, 1, 65535, MISSION)  # the most a count can say: room is never sized from it
    ack = c.recv("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_NO_SPACE
    assert c.recv("MISSION_REQUEST_INT", timeout=0.5) is None
    _same(items, download(c))


def test_a_silent_station_is_asked_again_then_the_upload_is_given_up(vehicle_factory):
    v, c = vehicle_factory()
    c.drain()
    c.mav.mission_count_send(1, 1, 3, MISSION)
    t0 = time.monotonic()
    reqs = []
    while time.monotonic() - t0 < 12:
        m = c.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=1)
        if m is not None and m.get_type() == "MISSION_ACK":
            break
        if m is not None:
            reqs.append(m.seq)
    assert m is not None and m.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert len(reqs) >= 5 and set(reqs) == {0}  # retried every 0.25 s of simulated time, then given up at 5 s
    assert download(c) == []


def test_a_flood_of_stray_items_is_dropped_unanswered(vehicle_factory):
    v, c = vehicle_factory()
    assert upload(c, MISSION_ITEMS).type == M.MAV_MISSION_ACCEPTED
    c.drain()
    for i in range(2000):
        _send_item(c, _wp(i % 50, 1, 1))
    assert c.recv(["MISSION_ACK", "MISSION_REQUEST_INT"], timeout=1.0) is None
    _same(MISSION_ITEMS, download(c))
    assert c.recv("HEARTBEAT") is not None  # still answering
