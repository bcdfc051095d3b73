"""The companion link's one result convention (MAVSDK's): every command of VehicleClient either
succeeds or raises CommandError naming the call and carrying the MAV_RESULT; none returns a
result for the caller to test. Against a real `deepflight sitl` process."""
import pytest
from pymavlink import mavutil

from deepflight.link.client import VehicleClient
from deepflight.link.errors import CommandError, LinkError
from deepflight.link.modes import Mode
from deepflight.common.clock import MonotonicClock
from sitl_helpers import Vehicle, free_udp_port

M = mavutil.mavlink


def test_a_refused_command_raises_one_error_that_names_the_call_and_its_result(empty_scene):
    vehicle = Vehicle("--obstacles", empty_scene)
    client = VehicleClient("udpin:127.0.0.1:%d" % vehicle.client_ports[0], MonotonicClock())
    client.connection.conn.last_address = ("127.0.0.1", vehicle.port)
    try:
        client.connection.wait_autopilot(20.0)
        # OFFBOARD without a live setpoint stream is refused (docs/MODES.md: DENIED on the ground)
        with pytest.raises(CommandError) as e:
            client.action.set_mode(Mode.OFFBOARD)
        assert e.value.call == "set_mode(OFFBOARD) on px4" and e.value.result == M.MAV_RESULT_DENIED
        assert str(e.value) == "set_mode(OFFBOARD) on px4: result 2 (DENIED)"
        assert isinstance(e.value, LinkError)  # callers that catch the link's errors still catch it
        client.action.hold()  # accepted: returns nothing, raises nothing
        client.action.arm()
        with pytest.raises(CommandError, match=r"^user_1\(\): result 3 \(UNSUPPORTED\)$") as e:
            client.connection.command(M.MAV_CMD_USER_1, [0], "user_1()")  # not something this vehicle does
        assert e.value.result == M.MAV_RESULT_UNSUPPORTED
    finally:
        client.close()
        vehicle.stop()


def test_a_command_nobody_answers_raises_with_no_result():
    port = free_udp_port()
    silent = free_udp_port()
    client = VehicleClient("udpin:127.0.0.1:%d" % port, MonotonicClock())
    client.connection.conn.last_address = ("127.0.0.1", silent)  # nothing listens there
    try:
        with pytest.raises(CommandError, match=r"^arm\(\): no answer$") as e:
            client.connection.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm()", timeout_s=0.3)
        assert e.value.result is None
    finally:
        client.close()
