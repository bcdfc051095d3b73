"""Flight modes: the autopilot's own mode names and how each personality encodes them.

PX4 packs its mode into HEARTBEAT.custom_mode: main mode in bits 16–23, sub mode in
bits 24–31 (PX4 ``px4_custom_mode.h``); DO_SET_MODE carries main mode in param2 and sub
mode in param3. ArduCopter uses the plain mode number in custom_mode and in DO_SET_MODE's
param2. Both set param1's MAV_MODE_FLAG_CUSTOM_MODE_ENABLED bit (1).
Python 3.6 compatible: the onboard runner imports it.
"""
import enum


class Mode(enum.Enum):
    """What the simulated autopilot does, independent of the personality's numbering."""

    HOLD = "HOLD"  # PX4 AUTO.LOITER; ArduCopter LOITER
    TAKEOFF = "TAKEOFF"  # PX4 AUTO.TAKEOFF
    LAND = "LAND"  # PX4 AUTO.LAND; ArduCopter LAND
    OFFBOARD = "OFFBOARD"  # PX4 OFFBOARD; ArduCopter GUIDED
    POSCTL = "POSCTL"  # PX4 POSCTL: with no sticks, holds position
    STABILIZE = "STABILIZE"  # ArduCopter STABILIZE (boot mode): with no sticks, holds
    RTL = "RTL"  # return to home at the current altitude, then land
    MISSION = "MISSION"  # never entered: the vehicle has no mission


# -- PX4 -------------------------------------------------------------------------------
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION = 1, 2, 3, 4
PX4_SUB_RTL, PX4_SUB_LAND = 5, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return ((main & 0xFF) << 16) | ((sub & 0xFF) << 24)


def px4_split(custom_mode: int):
    """custom_mode -> (main, sub)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


_PX4 = {
    Mode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_LOITER),
    Mode.TAKEOFF: (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
    Mode.LAND: (PX4_MAIN_AUTO, PX4_SUB_LAND),
    Mode.RTL: (PX4_MAIN_AUTO, PX4_SUB_RTL),
    Mode.MISSION: (PX4_MAIN_AUTO, PX4_SUB_MISSION),
    Mode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
    Mode.POSCTL: (PX4_MAIN_POSCTL, 0),
}


# PX4 modes this vehicle does not fly, by (main, sub), with the names PX4's commander uses
# when it refuses them ("Switching to Altitude is currently not possible"); sub 0 matches any.
PX4_NOT_SIMULATED = {
    (PX4_MAIN_MANUAL, 0): "Manual", (PX4_MAIN_ALTCTL, 0): "Altitude", (PX4_MAIN_ACRO, 0): "Acro",
    (PX4_MAIN_STABILIZED, 0): "Stabilized", (PX4_MAIN_AUTO, 8): "Follow Target",
    (PX4_MAIN_AUTO, 9): "Precision Land",
}


def px4_not_simulated(main: int, sub: int):
    """The PX4 name of a real PX4 mode this vehicle does not fly, or None."""
    return PX4_NOT_SIMULATED.get((main, sub)) or (PX4_NOT_SIMULATED.get((main, 0)) if main != PX4_MAIN_AUTO else None)


def px4_encode(mode: Mode) -> int:
    main, sub = _PX4.get(mode, _PX4[Mode.HOLD])
    return px4_custom_mode(main, sub)


def px4_decode(main: int, sub: int):
    """A DO_SET_MODE request (main, sub) -> Mode, or None if this vehicle has no such mode."""
    for mode, (m, s) in _PX4.items():
        if m == main and (s == sub or (s == 0 and m != PX4_MAIN_AUTO)):
            return mode
    return None


# -- ArduCopter ------------------------------------------------------------------------
COPTER_STABILIZE, COPTER_AUTO, COPTER_GUIDED, COPTER_LOITER = 0, 3, 4, 5
COPTER_RTL, COPTER_LAND = 6, 9

_COPTER = {
    Mode.STABILIZE: COPTER_STABILIZE,
    Mode.MISSION: COPTER_AUTO,
    Mode.OFFBOARD: COPTER_GUIDED,
    Mode.HOLD: COPTER_LOITER,
    Mode.RTL: COPTER_RTL,
    Mode.LAND: COPTER_LAND,
    # ArduCopter takes off inside GUIDED; the internal TAKEOFF phase reports GUIDED.
    Mode.TAKEOFF: COPTER_GUIDED,
}


# ArduCopter modes this vehicle does not fly (mode number -> name, as ArduCopter names them).
COPTER_NOT_SIMULATED = {
    1: "ACRO", 2: "ALT_HOLD", 7: "CIRCLE", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
    23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE",
}


def copter_encode(mode: Mode) -> int:
    return _COPTER.get(mode, COPTER_LOITER)


def copter_decode(number: int):
    for mode, n in _COPTER.items():
        if n == number and mode is not Mode.TAKEOFF:
            return mode
    return None


def mode_name(mode: Mode, ardupilot: bool) -> str:
    """The name a ground station shows for ``mode``."""
    if ardupilot:
        return {Mode.STABILIZE: "STABILIZE", Mode.MISSION: "AUTO", Mode.OFFBOARD: "GUIDED",
                Mode.TAKEOFF: "GUIDED", Mode.HOLD: "LOITER", Mode.RTL: "RTL", Mode.LAND: "LAND"}[mode]
    return {Mode.HOLD: "AUTO.LOITER", Mode.TAKEOFF: "AUTO.TAKEOFF", Mode.LAND: "AUTO.LAND",
            Mode.RTL: "AUTO.RTL", Mode.MISSION: "AUTO.MISSION", Mode.OFFBOARD: "OFFBOARD",
            Mode.POSCTL: "POSCTL", Mode.STABILIZE: "STABILIZED"}[mode]
