"""The vehicle's MAVLink endpoint in process, over a SimClock: no sockets.

Datagrams go straight into :meth:`VehicleProtocol.handle_datagram` and what it sends is
collected and decoded: the stream table (every registered message encodes, is requestable
and is scheduled at its default rate), the ACK cache at its boundary, and the personality's
wire identity.
"""
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from deepflight.autopilot_bridge.personality import personality_for
from deepflight.autopilot_bridge.protocol import ACK_CACHE_S, DEFAULT_RATES_HZ, STREAMS, VehicleProtocol
from deepflight.autopilot_bridge.vehicle import Autopilot
from deepflight.common.clock import SimClock
from deepflight.sim.vehicle import VehicleState

GCS = ("127.0.0.1", 14550)


def said(got):
    return [m.text for m in got if m.get_type() == "STATUSTEXT"]


class Endpoint:
    def __init__(self, name="px4"):
        self.clock = SimClock(1.0)
        self.out = []  # (addr or None for broadcast, message)
        self.ap = Autopilot(personality_for(name), clock=self.clock,
                            notify=lambda sev, text: self.proto.statustext(sev, text))
        self.proto = VehicleProtocol(self.ap, self.clock, lambda buf, addr: self._got(buf, addr),
                                     lambda buf: self._got(buf, None))
        self.client = M.MAVLink(None, 255, 190)
        self._parser = M.MAVLink(None, 0, 0)
        self.tick()

    def _got(self, buf, addr):
        for m in self._parser.parse_buffer(buf) or []:
            self.out.append((addr, m))

    def state(self):
        return VehicleState(self.clock.now_s(), 1.0, 2.0, 0.125, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def tick(self):
        s = self.state()
        self.ap.update(s)
        self.proto.tick(s)

    def run(self, seconds, dt=0.01):
        for _ in range(int(round(seconds / dt))):
            self.clock.advance(dt)
            self.tick()

    def send(self, msg):
        self.out.clear()
        self.proto.handle_datagram(msg.pack(self.client), GCS)
        return [m for _, m in self.out]

    def command(self, command, *params, confirmation=0):
        p = (list(params) + [0.0] * 7)[:7]
        got = self.send(self.client.command_long_encode(1, 1, command, confirmation, *p))
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == command, got
        return acks[0].result, got


@pytest.mark.parametrize("name", ["px4", "ardupilot"])
def test_every_registered_stream_encodes_and_is_requestable(name):
    e = Endpoint(name)
    for mid, stream in STREAMS.items():
        msg = e.proto.message(mid)
        assert msg.get_msgId() == mid, stream.name
        result, got = e.command(M.MAV_CMD_REQUEST_MESSAGE, mid)
        assert result == M.MAV_RESULT_ACCEPTED and [m.get_msgId() for m in got][-1] == mid, stream.name
    result, _ = e.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_WIND_COV)  # not one it has
    assert result == M.MAV_RESULT_DENIED
    assert e.proto.counters.errors == 0


def test_streams_go_out_at_their_default_rates():
    e = Endpoint()
    e.out.clear()
    e.run(4.0)
    counts = {}
    for addr, m in e.out:
        if addr is None:
            counts[m.get_msgId()] = counts.get(m.get_msgId(), 0) + 1
    for mid, hz in DEFAULT_RATES_HZ.items():
        if mid == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            continue
        assert counts.get(mid, 0) == pytest.approx(4.0 * hz, abs=1.01), (STREAMS[mid].name, counts.get(mid))
    assert M.MAVLINK_MSG_ID_AUTOPILOT_VERSION not in counts  # on request only


def test_set_message_interval_changes_one_stream():
    e = Endpoint()
    assert e.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100000)[0] == 0  # 10 Hz
    assert e.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 100000)[0] == \
        M.MAV_RESULT_DENIED  # not streamed
    e.out.clear()
    e.run(2.0)
    n = sum(1 for addr, m in e.out if addr is None and m.get_type() == "BATTERY_STATUS")
    assert 19 <= n <= 21, n
    _, got = e.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert [m.interval_us for m in got if m.get_type() == "MESSAGE_INTERVAL"] == [100000]


def test_ack_cache_answers_a_retransmission_within_ack_cache_s_only():
    """A retransmitted NAV_LAND (confirmation 1, same parameters) within ACK_CACHE_S gets the
    cached answer and is not done again; after ACK_CACHE_S it is a new request."""
    e = Endpoint()
    result, got = e.command(M.MAV_CMD_NAV_LAND)
    assert result == M.MAV_RESULT_ACCEPTED and e.ap.mode.name == "LAND" and said(got) == ["Landing at current position"]
    assert e.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0] == M.MAV_RESULT_ACCEPTED and e.ap.mode.name == "HOLD"
    e.clock.advance(ACK_CACHE_S - 0.1)
    result, got = e.command(M.MAV_CMD_NAV_LAND, confirmation=1)
    assert result == M.MAV_RESULT_ACCEPTED and e.ap.mode.name == "HOLD" and said(got) == []  # not done again
    e.clock.advance(0.2)
    result, got = e.command(M.MAV_CMD_NAV_LAND, confirmation=1)
    assert result == M.MAV_RESULT_ACCEPTED and e.ap.mode.name == "LAND" and said(got) == ["Landing at current position"]


@pytest.mark.parametrize("name,autopilot,version_major", [("px4", M.MAV_AUTOPILOT_PX4, 1),
                                                          ("ardupilot", M.MAV_AUTOPILOT_ARDUPILOTMEGA, 4)])
def test_heartbeat_and_version_say_the_personality(name, autopilot, version_major):
    e = Endpoint(name)
    hb = e.proto.message(M.MAVLINK_MSG_ID_HEARTBEAT)
    assert hb.autopilot == autopilot and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == e.ap.personality.encode_mode(e.ap.personality.BOOT_MODE)
    ver = e.proto.message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ver.flight_sw_version >> 24 == version_major
    assert ver.capabilities & e.ap.personality.PARAM_ENCODE_CAPABILITY


def test_set_mode_message_goes_through_the_personality():
    """The deprecated SET_MODE (no ACK): PX4 custom_mode packing, ArduCopter's plain number."""
    px4 = Endpoint("px4")
    px4.send(px4.client.set_mode_encode(1, 1, (4 << 16) | (6 << 24)))  # AUTO.LAND
    assert px4.ap.mode.name == "LAND"
    copter = Endpoint("ardupilot")
    copter.send(copter.client.set_mode_encode(1, 1, 4))  # GUIDED
    assert copter.ap.mode.name == "OFFBOARD"
    got = copter.send(copter.client.set_mode_encode(1, 1, 42))
    assert said(got) == ["No such mode 42"]
    assert copter.proto.counters.errors == 0
