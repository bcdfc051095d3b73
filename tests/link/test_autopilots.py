"""One type per autopilot: what PX4 and ArduCopter do differently lives in link/autopilots.py only."""
import ast
from pathlib import Path

import pytest
from pymavlink import mavutil

from deepflight.link import autopilots, modes
from deepflight.link.modes import Mode

M = mavutil.mavlink
LINK = Path(__file__).resolve().parents[2] / "deepflight" / "link"


class Heartbeat:
    def __init__(self, autopilot):
        self.autopilot = autopilot


@pytest.mark.parametrize("autopilot", [autopilots.Px4(), autopilots.ArduPilot()])
def test_every_mode_the_runner_asks_for_round_trips(autopilot):
    for mode in (Mode.HOLD, Mode.OFFBOARD, Mode.LAND, Mode.RTL, Mode.MISSION):
        params = autopilot.set_mode_params(mode)
        assert params[0] == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        custom = modes.px4_custom_mode(params[1], params[2]) if autopilot.name == autopilots.PX4 else params[1]
        assert autopilot.decode(custom) is mode


def test_the_two_autopilots_differ_where_their_firmware_does():
    px4, copter = autopilots.Px4(), autopilots.ArduPilot()
    assert px4.mode_name(Mode.HOLD) == "AUTO.LOITER" and copter.mode_name(Mode.HOLD) == "LOITER"
    assert px4.mode_name(Mode.OFFBOARD) == "OFFBOARD" and copter.mode_name(Mode.OFFBOARD) == "GUIDED"
    assert px4.set_mode_params(Mode.HOLD) == [1, modes.PX4_MAIN_AUTO, modes.PX4_SUB_LOITER]
    assert copter.set_mode_params(Mode.HOLD) == [1, modes.COPTER_LOITER]
    assert px4.command_mode_needs_stream and not copter.command_mode_needs_stream
    assert copter.takes_off_in_command_mode and not px4.takes_off_in_command_mode
    assert px4.takeoff_altitude(2.0, 488.0) == 490.0  # AMSL
    assert copter.takeoff_altitude(2.0, 488.0) == 2.0  # above home
    assert px4.takeoff_done(Mode.HOLD) and not px4.takeoff_done(Mode.TAKEOFF)
    assert copter.takeoff_done(Mode.OFFBOARD)
    assert px4.decode(modes.px4_custom_mode(modes.PX4_MAIN_MANUAL)) is None  # a mode it does not know


def test_the_heartbeat_names_the_type():
    assert isinstance(autopilots.for_heartbeat(Heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA)), autopilots.ArduPilot)
    assert isinstance(autopilots.for_heartbeat(Heartbeat(M.MAV_AUTOPILOT_PX4)), autopilots.Px4)


def test_no_module_of_the_link_branches_on_the_autopilot():
    """A second autopilot is a second type, not an ``if ardupilot:`` in every method (STYLE.md)."""
    for path in LINK.glob("*.py"):
        if path.name == "autopilots.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                names = {n.id if isinstance(n, ast.Name) else getattr(n, "attr", None)
                         for n in [node.left] + node.comparators}
                assert not names & {"PX4", "ARDUPILOT"}, f"{path.name}:{node.lineno} compares with an autopilot name"
            if isinstance(node, ast.Constant) and node.value in ("px4", "ardupilot"):
                pytest.fail(f"{path.name}:{node.lineno} spells the autopilot name {node.value!r}")
