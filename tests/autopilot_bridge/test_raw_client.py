"""The SITL vehicle against a raw pymavlink client over loopback UDP (SPEC §4)."""
import json
import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as M

from deepflight.link.modes import px4_custom_mode
from deepflight.sim.config import VehicleConfig

LOITER = px4_custom_mode(4, 3)
TAKEOFF = px4_custom_mode(4, 2)
OFFBOARD = px4_custom_mode(6)
ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3


def arm_and_take_off(c, alt=2.0):
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == ACCEPTED
    m = c.wait_until(lambda m: m.custom_mode == LOITER and m.base_mode & 128, 20)
    assert m is not None, "takeoff never completed"
    g = c.recv("GLOBAL_POSITION_INT")
    assert g.relative_alt / 1000 == pytest.approx(alt, abs=0.1)


def test_heartbeat_fields_and_mode_encoding(vehicle_factory):
    v, c = vehicle_factory()
    hb = c.recv("HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == LOITER
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    hb = c.recv("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == ACCEPTED
    assert c.wait_until(lambda m: m.custom_mode == TAKEOFF, 5) is not None
    st = c.recv("EXTENDED_SYS_STATE", cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF)
    assert st is not None
    assert c.wait_until(lambda m: m.custom_mode == LOITER, 20) is not None
    assert c.recv("EXTENDED_SYS_STATE", cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    g = c.recv("GLOBAL_POSITION_INT")
    assert g.relative_alt == pytest.approx(2000, abs=100)  # MIS_TAKEOFF_ALT, the policy's altitude
    sys_status = c.recv("SYS_STATUS")
    for bit in (M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_PREARM_CHECK):
        assert sys_status.onboard_control_sensors_health & bit


def test_command_acks(vehicle_factory):
    v, c = vehicle_factory()
    t0 = time.monotonic()
    ack = c.command(M.MAV_CMD_USER_1, 1, 2, 3)  # MAV_CMD_USER_1: not something this vehicle does
    assert time.monotonic() - t0 < 0.5
    assert ack.result == UNSUPPORTED and (ack.target_system, ack.target_component) == (255, 190)
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(1, 0)).result == ACCEPTED  # component 0: broadcast
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED  # already armed
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == DENIED  # out of range
    c.drain()
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, target=(7, 1), timeout=1.0) is None  # another system's: no ACK
    c.mav.command_int_send(1, 1, 0, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # NAV_LAND as COMMAND_INT
    assert c.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_NAV_LAND).result == ACCEPTED
    # Offboard without a setpoint stream: denied.
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == DENIED
    # A retransmission (confirmation 1) of that request gets the same answer, even though a
    # stream has started since: it is the same request, not a new one.
    c.setpoint()
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6, confirmation=1).result == DENIED
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED  # a new request


def test_duplicate_arm_is_not_done_twice(vehicle_factory):
    v, c = vehicle_factory()
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    c.drain()
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1).result == ACCEPTED
    # One "Armed" notice only: the retransmission was answered from the cache.
    texts = []
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        m = c.recv("STATUSTEXT", timeout=0.1)
        if m is not None:
            texts.append(m.text)
    assert not any("Armed" in t for t in texts)


def test_parameter_protocol(vehicle_factory):
    v, c = vehicle_factory()
    c.mav.param_request_list_send(1, 1)
    seen = {}
    while True:
        m = c.recv("PARAM_VALUE", timeout=2.0)
        if m is None:
            break
        seen[m.param_index] = m
    count = next(iter(seen.values())).param_count
    assert sorted(seen) == list(range(count))
    by_name = {m.param_id: m for m in seen.values()}
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.0)
    assert by_name["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert by_name["MIS_TAKEOFF_ALT"].param_type == M.MAV_PARAM_TYPE_REAL32
    c.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    m = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")
    assert m.param_value == pytest.approx(1.0) and m.param_index == by_name["COM_OF_LOSS_T"].param_index
    # Set: the echo carries exactly the value set.
    value = struct.unpack("<f", struct.pack("<f", 3.3))[0]
    c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", value, M.MAV_PARAM_TYPE_REAL32)
    m = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert struct.pack("<f", m.param_value) == struct.pack("<f", value)
    # INT32 parameters travel bytewise, as PX4 sends them.
    raw = struct.unpack("<f", struct.pack("<i", 2))[0]
    c.mav.param_set_send(1, 1, b"NAV_DLL_ACT", raw, M.MAV_PARAM_TYPE_INT32)
    m = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "NAV_DLL_ACT")
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 2 and m.param_type == M.MAV_PARAM_TYPE_INT32
    # Rejected sets (NaN, out of range) answer with the value still in force.
    for bad in (math.nan, 1e9):
        c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", bad, M.MAV_PARAM_TYPE_REAL32)
        m = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert m.param_value == pytest.approx(3.3)
    # And the vehicle flies by it.
    arm_and_take_off(c, alt=3.3)


def _rate(c, name, seconds_sim):
    """Messages of ``name`` per simulated second, by their time_boot_ms."""
    c.drain()
    times = []
    t_first = None
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        m = c.recv(["ATTITUDE", name], timeout=1.0)
        if m is None:
            break
        if m.get_type() == "ATTITUDE":
            t = m.time_boot_ms / 1000
            t_first = t if t_first is None else t_first
            if t - t_first > seconds_sim:
                break
        if m.get_type() == name:
            times.append(m.time_boot_ms / 1000 if hasattr(m, "time_boot_ms") else None)
    return len(times) / seconds_sim


def test_message_intervals(vehicle_factory):
    v, c = vehicle_factory()
    assert _rate(c, "LOCAL_POSITION_NED", 2.0) == pytest.approx(30, rel=0.15)  # default
    # 5 Hz
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200000).result == ACCEPTED
    assert _rate(c, "LOCAL_POSITION_NED", 2.0) == pytest.approx(5, rel=0.25)
    c.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                            0, 0, 0, 0, 0, 0)
    mi = c.recv("MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200000)
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1).result == ACCEPTED  # off
    assert _rate(c, "LOCAL_POSITION_NED", 1.0) == 0
    # default again
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0).result == ACCEPTED
    assert _rate(c, "LOCAL_POSITION_NED", 1.0) == pytest.approx(30, rel=0.2)
    # heartbeat never stops
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, -1).result == DENIED
    # not a message this vehicle streams
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100000).result == DENIED


def test_requests_mission_and_timesync(vehicle_factory):
    v, c = vehicle_factory()
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == ACCEPTED
    av = c.recv("AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == ACCEPTED
    home = c.recv("HOME_POSITION")
    assert home.latitude == pytest.approx(473977420, abs=2) and home.longitude == pytest.approx(85455940, abs=2)
    c.mav.mission_request_list_send(1, 1)
    mc = c.recv("MISSION_COUNT")
    assert mc.count == 0 and mc.target_system == 255
    c.mav.timesync_send(0, 123456789)
    ts = c.recv("TIMESYNC", cond=lambda m: m.ts1 == 123456789)
    assert ts is not None and ts.tc1 > 0


def _boot_time_tracker(c):
    state = {"t": None}

    def feed_msg(m):
        if m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"):
            state["t"] = m.time_boot_ms / 1000
    return state, feed_msg


def test_offboard_refused_then_left_after_loss(vehicle_factory):
    v, c = vehicle_factory()
    arm_and_take_off(c)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == DENIED  # no setpoint stream yet
    # MAVSDK's sequence: one setpoint, then the mode switch at once, then 20 Hz.
    c.setpoint(forward=0.5)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED
    # 20 Hz, for timing
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 50000).result == ACCEPTED
    last = {"wall": 0.0}

    def stream():
        if time.monotonic() - last["wall"] > 0.05 / v.speed * 2:
            c.setpoint(forward=0.5)
            last["wall"] = time.monotonic()
    assert c.wait_until(lambda m: m.custom_mode == OFFBOARD, 5, feed=stream) is not None
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        stream()
        c.conn.recv_match(blocking=True, timeout=0.01)
    # The last one, with a value of its own: the first POSITION_TARGET_LOCAL_NED that carries it
    # is its reflection, stamped at the first tick after it arrived (the stream that follows,
    # and the reflections of the earlier ones, carry 0.5 or come later).
    c.setpoint(forward=0.6)
    pt = c.recv("POSITION_TARGET_LOCAL_NED", cond=lambda m: m.vx == pytest.approx(0.6))
    t_last = pt.time_boot_ms / 1000
    # The switch lies between the ATTITUDE before the heartbeat that shows it and the one after.
    t_before = t_after = switched = None
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and t_after is None:
        m = c.conn.recv_match(type=["ATTITUDE", "HEARTBEAT"], blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "ATTITUDE":
            if switched is None:
                t_before = m.time_boot_ms / 1000
            else:
                t_after = m.time_boot_ms / 1000
        elif switched is None and m.custom_mode != OFFBOARD:
            switched = m.custom_mode
    assert switched == LOITER and t_after is not None
    tick = 1 / VehicleConfig().physics_hz  # the reflection may be stamped one tick after the setpoint arrived
    assert t_after - t_last >= 1.0 - tick  # COM_OF_LOSS_T: not before 1 s without a setpoint
    assert t_before - t_last <= 1.5


def test_setpoints_clamped_and_rejected(vehicle_factory):
    v, c = vehicle_factory()
    arm_and_take_off(c)
    c.setpoint(forward=1.0)  # within the limits: the stream OFFBOARD needs, nothing to say
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED
    c.drain()
    texts, speeds = [], []
    t0 = t_sim = None
    wall_end = time.monotonic() + 60.0
    # 4 s of vehicle time (the clamp is said at most once in 5 s), however fast the machine runs it
    while (t_sim is None or t_sim - t0 < 4.0) and time.monotonic() < wall_end:
        c.setpoint(forward=40.0)  # 8x the limit, at ~1 kHz wall
        m = c.conn.recv_match(type=["STATUSTEXT", "GLOBAL_POSITION_INT"], blocking=False)
        while m is not None:
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            else:
                speeds.append(math.hypot(m.vx, m.vy) / 100)
                t_sim = m.time_boot_ms / 1000
                t0 = t_sim if t0 is None else t0
            m = c.conn.recv_match(type=["STATUSTEXT", "GLOBAL_POSITION_INT"], blocking=False)
        time.sleep(0.001)
    clamps = [t for t in texts if "clamped" in t]
    assert len(clamps) == 1, texts  # said once
    assert max(speeds) <= 5.2 and max(speeds) > 3.0
    c.setpoint(forward=math.nan)
    st = c.recv("STATUSTEXT", cond=lambda m: "non-finite" in m.text)
    assert st is not None


def test_body_velocity_signs(vehicle_factory):
    """Forward goes where the nose points; FRD yaw rate > 0 turns clockwise (heading grows)."""
    v, c = vehicle_factory()
    arm_and_take_off(c)
    g0 = c.recv("GLOBAL_POSITION_INT")
    assert g0.hdg == pytest.approx(0, abs=200)  # facing north
    c.setpoint(forward=1.0)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED
    last = {"w": 0.0}

    def feed(sp):
        def f():
            if time.monotonic() - last["w"] > 0.02:
                c.setpoint(**sp)
                last["w"] = time.monotonic()
        return f
    lp0 = c.recv("LOCAL_POSITION_NED")
    c.wait_until(lambda m: m.time_boot_ms / 1000 > lp0.time_boot_ms / 1000 + 3, 10, "LOCAL_POSITION_NED",
                 feed({"forward": 1.0}))
    lp1 = c.recv("LOCAL_POSITION_NED")
    assert lp1.x - lp0.x > 2.0 and abs(lp1.y - lp0.y) < 0.3  # north
    c.wait_until(lambda m: m.time_boot_ms / 1000 > lp1.time_boot_ms / 1000 + 2, 10, "LOCAL_POSITION_NED",
                 feed({"right": 1.0}))
    lp2 = c.recv("LOCAL_POSITION_NED")
    assert lp2.y - lp1.y > 1.0  # right of north is east
    att0 = c.recv("ATTITUDE")
    c.wait_until(lambda m: m.time_boot_ms / 1000 > att0.time_boot_ms / 1000 + 1.0, 10, "ATTITUDE",
                 feed({"yaw_rate_frd": 0.5}))
    att = c.recv("ATTITUDE")
    assert att.yawspeed == pytest.approx(0.5, abs=0.05)
    g = c.recv("GLOBAL_POSITION_INT")
    assert 20 < g.hdg / 100 < 60  # clockwise from north: towards east


def test_collision_reported_and_disarms(vehicle_factory, tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"obstacles": [[0.0, 4.0, 0.5]], "start": [0, 0, 0]}))
    log = tmp_path / "run.jsonl"
    v, c = vehicle_factory("--obstacles", str(scene), log=log)
    arm_and_take_off(c)
    c.setpoint(forward=1.0)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 6).result == ACCEPTED
    last = {"w": 0.0}

    def feed():
        if time.monotonic() - last["w"] > 0.02:
            c.setpoint(forward=1.0)
            last["w"] = time.monotonic()
    st = c.wait_until(lambda m: "collision" in m.text, 15, "STATUSTEXT", feed)
    assert st is not None and st.severity == M.MAV_SEVERITY_CRITICAL
    hb = c.recv("HEARTBEAT")
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    lp = c.recv("LOCAL_POSITION_NED")
    assert 2.0 < lp.x < 3.0  # the obstacle's surface is 3.5 m ahead; the laser says crash below 0.75 m
    v.stop()
    records = [json.loads(line) for line in log.read_text().splitlines()]
    hits = [r for r in records if r["type"] == "collision"]
    assert len(hits) == 1 and hits[0]["d_obs_m"] < 0.75 and hits[0]["mode"] == "OFFBOARD"
    states = [r for r in records if r["type"] == "state"]
    assert states and {"t_s", "pose", "mode", "setpoint"} <= set(states[-1])


def test_several_clients(vehicle_factory):
    v, c = vehicle_factory(client_ports=2)
    from sitl_helpers import Client, free_udp_port
    second = Client(v.client_ports[1], v.port, sysid=254)
    try:
        assert second.recv("HEARTBEAT") is not None  # a fixed target
        third = Client(free_udp_port(), v.port, sysid=253)  # nobody told the vehicle about this one
        try:
            third.mav.heartbeat_send(6, 8, 0, 0, 0)
            assert third.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED  # answered
            assert third.recv("HEARTBEAT") is not None  # and now streamed to
        finally:
            third.close()
    finally:
        second.close()
