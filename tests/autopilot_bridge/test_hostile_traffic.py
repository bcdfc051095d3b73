"""Hostile traffic: garbage, mutations, truncation, bad CRCs, foreign ids, NaNs and floods."""
import math
import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as M

ACCEPTED = 0


def _valid_packets(mav):
    nan, inf = math.nan, math.inf
    msgs = [
        mav.heartbeat_encode(6, 8, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, nan, inf, -inf, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1e30),
        mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1e12, -1e12, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, nan, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),  # another system
        mav.command_int_encode(1, 1, 0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, nan, 0, 0, 0, 2 ** 31 - 1, -2 ** 31, inf),
        mav.set_position_target_local_ned_encode(0, 1, 1, 8, 1479, 0, 0, 0, nan, inf, -inf, 0, 0, 0, 0, nan),
        mav.set_position_target_local_ned_encode(0, 1, 1, 8, 1479, 0, 0, 0, 1e38, -1e38, 1e38, 0, 0, 0, 0, 1e38),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0, 1e38, nan, -1e38, 0, 0, 0, 0, 0, 0, inf, 0),
        mav.set_position_target_local_ned_encode(0, 1, 1, 99, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", nan, 9),
        mav.param_set_encode(1, 1, b"\xff\xfe\x00garbage", 1.0, 200),
        mav.param_request_read_encode(1, 1, b"", 30000),
        mav.param_request_read_encode(1, 1, b"", -5),
        mav.mission_request_list_encode(1, 1, 255),
        mav.timesync_encode(0, -1),
        mav.set_mode_encode(1, 1, 0xFFFFFFFF),
    ]
    return [m.pack(mav) for m in msgs]


@pytest.mark.slow
def test_fuzz_then_still_answers(vehicle_factory):
    v, c = vehicle_factory(speed=4.0)
    rng = random.Random(1234)
    sock = c.conn.port
    addr = ("127.0.0.1", v.port)
    good = _valid_packets(c.mav)
    sent = 0
    for i in range(6000):
        kind = rng.random()
        if kind < 0.25:
            pkt = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
        elif kind < 0.35:
            pkt = b"\xfd" + bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 280)))  # plausible start
        else:
            pkt = bytearray(rng.choice(good))
            op = rng.random()
            if op < 0.3:
                for _ in range(rng.randint(1, 4)):
                    pkt[rng.randrange(len(pkt))] = rng.getrandbits(8)  # bit rot, bad CRC mostly
            elif op < 0.5:
                pkt = pkt[:rng.randrange(len(pkt))]  # truncated
            elif op < 0.6:
                pkt = pkt + bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 40)))
            elif op < 0.7:
                pkt = pkt * rng.randint(2, 5)
            pkt = bytes(pkt)
        try:
            sock.sendto(pkt, addr)
            sent += 1
        except OSError:
            pass
        if i % 200 == 0:
            time.sleep(0.002)
    assert sent > 5000
    # A 1 kHz setpoint flood with non-finite and huge values for a second.
    t_end = time.monotonic() + 1.0
    n = 0
    while time.monotonic() < t_end:
        vals = rng.choice([(math.nan, 0.0), (1e38, -1e38), (math.inf, 1.0), (0.5, 0.0)])
        c.setpoint(forward=vals[0], right=vals[1], yaw_rate_frd=vals[0])
        n += 1
        time.sleep(0.001)
    assert n > 500
    # Still alive: heartbeats keep coming at the simulated 1 Hz, and commands are answered.
    c.drain()
    hbs, t0 = [], time.monotonic()
    att_times = []
    while time.monotonic() - t0 < 4.0 / v.speed + 0.5:
        m = c.conn.recv_match(type=["HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.2)
        if m is None:
            continue
        (hbs if m.get_type() == "HEARTBEAT" else att_times).append(m)
    sim_span = (att_times[-1].time_boot_ms - att_times[0].time_boot_ms) / 1000
    assert len(hbs) >= int(sim_span) - 1 and sim_span > 3.0
    ack = c.command(M.MAV_CMD_USER_1)
    assert ack is not None and ack.result == 3
    c.mav.param_request_read_send(1, 1, b"MPC_XY_VEL_MAX", -1)
    pv = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_VEL_MAX")
    assert pv.param_value == pytest.approx(5.0)  # the NaN set did not stick
    # The vehicle stayed inside its limits whatever it was told.
    g = c.recv("GLOBAL_POSITION_INT")
    assert math.hypot(g.vx, g.vy) / 100 <= 5.2 and abs(g.vz) / 100 <= 3.1
    assert v.proc.poll() is None
    out, err = v.stop()
    assert "Traceback" not in err
