"""The commands of PX4's usual set that this vehicle answers UNSUPPORTED, as
docs/README_additions_issue11.md lists them (issue 11), and the ones it supports.

One COMMAND_LONG each over real UDP: each gets its COMMAND_ACK (SPEC §4), and a command
this vehicle cannot carry out is never claimed ACCEPTED.
"""
import pytest
from pymavlink.dialects.v20 import common as M

UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED

# as the README addition lists them
NOT_HERE = [
    M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_ORBIT, M.MAV_CMD_NAV_VTOL_TAKEOFF, M.MAV_CMD_NAV_VTOL_LAND,
    M.MAV_CMD_NAV_GUIDED_ENABLE, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_SET_SERVO,
    M.MAV_CMD_DO_FLIGHTTERMINATION, M.MAV_CMD_DO_CHANGE_ALTITUDE, M.MAV_CMD_DO_SET_ACTUATOR,
    M.MAV_CMD_DO_PAUSE_CONTINUE, M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_SET_ROI_NONE, M.MAV_CMD_DO_PARACHUTE,
    M.MAV_CMD_DO_MOTOR_TEST, M.MAV_CMD_DO_GRIPPER, M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_CMD_PREFLIGHT_STORAGE,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, M.MAV_CMD_ACTUATOR_TEST,
    M.MAV_CMD_RUN_PREARM_CHECKS, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_CMD_IMAGE_START_CAPTURE,
    M.MAV_CMD_DO_TRIGGER_CONTROL, M.MAV_CMD_DO_VTOL_TRANSITION,
]
SUPPORTED = [
    M.MAV_CMD_COMPONENT_ARM_DISARM,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_DO_SET_MODE,
    M.MAV_CMD_DO_REPOSITION,
    M.MAV_CMD_SET_MESSAGE_INTERVAL,
    M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    M.MAV_CMD_GET_HOME_POSITION,
]
NAMES = {v: k for k, v in vars(M).items() if k.startswith("MAV_CMD_") and isinstance(v, int)}


@pytest.mark.slow
def test_px4_commands_not_supported_here_are_answered_unsupported(vehicle_factory):
    v, c = vehicle_factory()
    answers = {}
    for command in NOT_HERE:
        ack = c.command(command, 0, 0, 0, 0, 0, 0, 0)
        answers[NAMES[command]] = None if ack is None else ack.result
    assert answers == {NAMES[command]: UNSUPPORTED for command in NOT_HERE}
    # ...and the supported ones are not (the README's other list): each answers something else
    for command in SUPPORTED:
        ack = c.command(command, 0, 0, 0, 0, 0, 0, 0)
        assert ack is not None and ack.result != UNSUPPORTED, NAMES[command]
