"""The MAVLink enums the simulated autopilot answers in: MAV_RESULT, MAV_LANDED_STATE and the
STATUSTEXT severities (MAV_SEVERITY), named once for the vehicle, its personalities and its
protocol."""
import enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAV_SEVERITY_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_WARNING = mavlink.MAV_SEVERITY_WARNING
MAV_SEVERITY_INFO = mavlink.MAV_SEVERITY_INFO


class Result(enum.IntEnum):
    """Command outcomes; the values are MAV_RESULT's."""

    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED


class Landed(enum.IntEnum):
    """Values are MAV_LANDED_STATE's."""

    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING
