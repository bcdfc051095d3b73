"""The commands of PX4's usual set that this vehicle answers UNSUPPORTED, as
docs/README_additions_issue11.md lists them (issue 11), and the ones it supports.

One COMMAND_LONG each over real UDP: each gets its COMMAND_ACK (SPEC §4), and a command
this vehicle cannot carry out is never claimed ACCEPTED.
"""
import pytest

UNSUPPORTED = 3

# (command, name) as the README addition lists them
NOT_HERE = [
    (17, "NAV_LOITER_UNLIM"), (34, "DO_ORBIT"), (84, "NAV_VTOL_TAKEOFF"), (85, "NAV_VTOL_LAND"),
    (92, "NAV_GUIDED_ENABLE"), (178, "DO_CHANGE_SPEED"), (179, "DO_SET_HOME"), (183, "DO_SET_SERVO"),
    (185, "DO_FLIGHTTERMINATION"), (186, "DO_CHANGE_ALTITUDE"), (187, "DO_SET_ACTUATOR"),
    (193, "DO_PAUSE_CONTINUE"), (195, "DO_SET_ROI_LOCATION"), (197, "DO_SET_ROI_NONE"), (208, "DO_PARACHUTE"),
    (209, "DO_MOTOR_TEST"), (211, "DO_GRIPPER"), (241, "PREFLIGHT_CALIBRATION"), (245, "PREFLIGHT_STORAGE"),
    (246, "PREFLIGHT_REBOOT_SHUTDOWN"), (300, "MISSION_START"), (310, "ACTUATOR_TEST"),
    (401, "RUN_PREARM_CHECKS"), (1000, "DO_GIMBAL_MANAGER_PITCHYAW"), (2000, "IMAGE_START_CAPTURE"),
    (2003, "DO_TRIGGER_CONTROL"), (3000, "DO_VTOL_TRANSITION"),
]


@pytest.mark.slow
def test_px4_commands_not_supported_here_are_answered_unsupported(vehicle_factory):
    v, c = vehicle_factory()
    answers = {}
    for command, name in NOT_HERE:
        ack = c.command(command, 0, 0, 0, 0, 0, 0, 0)
        answers[name] = None if ack is None else ack.result
    assert answers == {name: UNSUPPORTED for _, name in NOT_HERE}
    # ...and the supported ones are not (the README's other list): each answers something else
    for command in (400, 22, 21, 20, 176, 192, 511, 512, 520, 410):
        ack = c.command(command, 0, 0, 0, 0, 0, 0, 0)
        assert ack is not None and ack.result != UNSUPPORTED, command
