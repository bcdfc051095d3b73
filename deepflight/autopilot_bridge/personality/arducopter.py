"""The ArduCopter personality (4.5): its modes, refusals and timeouts.

Boots in STABILIZE, takes off inside GUIDED to NAV_TAKEOFF's param7 (m above home), and in
GUIDED stops (holds position) when no velocity command came for GUID_TIMEOUT. Refusals are
FAILED with a warning (``mode_change_failed``, "Arm: ..."). Speeds are in its cm/s parameters.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from deepflight.autopilot_bridge.params import COPTER_PARAMS
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_WARNING, Landed, Result
from deepflight.autopilot_bridge.personality.base import Limits, Personality, Transition, int_param
from deepflight.link.modes import (COPTER_AUTO, COPTER_GUIDED, COPTER_LAND, COPTER_LOITER,
                                                   COPTER_NOT_SIMULATED, COPTER_RTL, Mode, copter_decode,
                                                   copter_encode, mode_name)

R = Result
CM_PER_M = 100.0
MS_PER_S = 1000.0
RTL_MIN_CONE_SLOPE = 0.5  # ArduCopter's: a flatter RTL_CONE_SLOPE is no cone
RTL_CONE_MIN_CLIMB_M = 2.5  # within the cone it still climbs this much above the current altitude
GUIDED_FLAGS_MODES = (Mode.OFFBOARD, Mode.TAKEOFF, Mode.RTL, Mode.LAND)  # HEARTBEAT's GUIDED_ENABLED


class ArduCopter(Personality):
    NAME = "ardupilot"
    MAV_AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255  # 4.5.0
    PARAM_ENCODE_CAPABILITY = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    PARAMS = COPTER_PARAMS
    BYTEWISE_INTS = False
    BOOT_MODE = Mode.STABILIZE
    FLYING_MODE = Mode.OFFBOARD  # GUIDED
    GUIDED_MODE = Mode.OFFBOARD
    TAKEOFF_MODE = None  # it climbs inside GUIDED

    REFUSAL_RESULT = Result.FAILED
    REFUSAL_SEVERITY = MAV_SEVERITY_WARNING
    ARM_PREFIX = "Arm: "
    ARM_MODE_NOT_ARMABLE = "Mode not armable"
    DISARM_DENIED_FLYING = "Disarm denied: flying"
    MISSION_REFUSAL = "Mode change to AUTO failed: no mission"
    FENCE_BREACH_TEXT = "Fence breached"
    MISSION_NEEDS_TAKEOFF_TEXT = "Auto: Missing Takeoff Cmd"  # ModeAuto::init
    MISSION_FIRST_ITEM = 1  # item 0 is home: ground stations upload it there, AUTO begins at 1
    ITEM_REACHED_TEXT = "Reached command #{seq}"  # AP_Mission's words
    GUIDED_STOPS_WITHOUT_VELOCITY = True

    TRANSITIONS = (
        Transition("C2", "ground armed", "takeoff", Mode.STABILIZE, R.FAILED, "Takeoff denied: mode must be GUIDED"),
        Transition("C3", "ground", "set_mode", Mode.STABILIZE, R.FAILED,
                   "Mode change to ALT_HOLD failed: not simulated", mode_args=(2,)),
        Transition("C3", "air", "set_mode", Mode.OFFBOARD, R.FAILED, "Mode change to POSHOLD failed: not simulated",
                   mode_args=(16,)),
        Transition("C4", "ground", "set_mode", Mode.STABILIZE, R.FAILED, "No such mode 42", mode_args=(42,)),
        Transition("C5", "ground", "set_mode", Mode.STABILIZE, R.FAILED, "Mode change to AUTO failed: no mission",
                   mode_args=(COPTER_AUTO,)),
        Transition("C6", "ground", "set_mode", Mode.RTL, R.ACCEPTED, None, False, mode_args=(COPTER_RTL,)),
        Transition("C6", "ground", "set_mode", Mode.LAND, R.ACCEPTED, None, False, mode_args=(COPTER_LAND,)),
        Transition("C6", "ground rtl", "arm", Mode.RTL, R.FAILED, "Arm: Mode not armable", False),
        Transition("C7", "ground guided", "takeoff", Mode.OFFBOARD, R.FAILED, "Takeoff denied: disarmed", False),
        Transition("C8", "ground guided armed", "takeoff", Mode.OFFBOARD, R.ACCEPTED, "Takeoff to 2.0 m", True),
        Transition("C8", "air", "takeoff", Mode.OFFBOARD, R.FAILED, "Takeoff denied: already flying", True),
        Transition("C9", "air", "disarm", Mode.OFFBOARD, R.FAILED, "Disarm denied: flying", True),
        Transition("C10", "air", "set_mode", Mode.HOLD, R.ACCEPTED, None, True, mode_args=(COPTER_LOITER,)),
        Transition("C11", "air landing", "set_mode", Mode.OFFBOARD, R.ACCEPTED, None, True,
                   mode_args=(COPTER_GUIDED,)),
        Transition("C12", "air", "disarm forced", Mode.OFFBOARD, R.ACCEPTED, "Disarmed by external command", False),
        Transition("C13", "air", "set_mode", Mode.RTL, R.ACCEPTED, None, True, mode_args=(COPTER_RTL,)),
        Transition("C15", "crashed", "arm", Mode.STABILIZE, R.FAILED, "Arm: crashed, restart the vehicle", False),
        Transition("C15", "crashed", "arm forced", Mode.STABILIZE, R.FAILED, "Arm: crashed, restart the vehicle",
                   False),
        Transition("C16", "air streaming", "silence", Mode.OFFBOARD, None, "Guided: no velocity command, stopping",
                   True),
        Transition("C17", "air landing", "touchdown", Mode.LAND, None, "Landing detected", False),
    )

    def refuse_mode_text(self, name: str) -> str:
        return f"Mode change to {name} failed: not simulated"

    def no_such_mode(self, ap, number) -> Result:
        return ap.refuse("No such mode" if number is None else f"No such mode {number}")

    def takeoff_refusal(self, ap) -> str | None:
        """``do_user_takeoff_start``: only on the ground and in GUIDED."""
        if ap.landed != Landed.ON_GROUND:
            return "Takeoff denied: already flying"
        if ap.mode is not Mode.OFFBOARD:
            return "Takeoff denied: mode must be GUIDED"
        return None

    def reposition_refusal(self, ap, change_mode: bool) -> Result | None:
        if ap.mode is not self.GUIDED_MODE and not change_mode:
            ap.say(MAV_SEVERITY_WARNING, "Reposition denied: mode must be GUIDED")
            return Result.DENIED
        return None

    def fly_reposition(self, ap, point: tuple, speed_m_s: float) -> Result:
        """The point is a GUIDED position target (no GUID_TIMEOUT)."""
        return ap.position_target(point)

    def mission_speed_m_s(self, p) -> float:
        return p("WPNAV_SPEED") / CM_PER_M

    def acceptance_radius_m(self, p, item_radius_m: float) -> float:
        """WPNAV_RADIUS: Copter ignores the item's own radius."""
        return p("WPNAV_RADIUS") / CM_PER_M

    def fence_action(self, p) -> str | None:
        """FENCE_ACTION while FENCE_ENABLE is on (the default action 1: RTL, or Land if RTL
        cannot be flown; 4 brake holds)."""
        if int(p("FENCE_ENABLE")) != 1:
            return None
        return {0: "warn", 1: "rtl", 2: "land", 3: "rtl", 4: "hold", 5: "rtl"}[int(p("FENCE_ACTION"))]

    def limits(self, p) -> Limits:
        return Limits(p("WPNAV_SPEED") / CM_PER_M, p("WPNAV_SPEED_UP") / CM_PER_M, p("WPNAV_SPEED_DN") / CM_PER_M,
                      math.radians(p("ATC_RATE_Y_MAX")))

    def setpoint_loss_timeout_s(self, p) -> float:
        return p("GUID_TIMEOUT")

    def takeoff_climb_m_s(self, p) -> float:
        return self.limits(p).up_m_s

    def land_speed_m_s(self, p) -> float:
        return p("LAND_SPEED") / CM_PER_M

    def auto_disarm_delay_s(self, p, took_off: bool, mode: Mode) -> float:
        if took_off and mode in (Mode.LAND, Mode.RTL, Mode.MISSION):
            return 0.0  # ArduCopter's LAND, RTL and AUTO's land disarm on touchdown
        return p("DISARM_DELAY") or -1.0

    def return_altitude_m(self, p, dist_m, z_m) -> float:
        """ModeRTL: at most distance x RTL_CONE_SLOPE, but at least 2.5 m above the current altitude."""
        if dist_m is None:
            return p("RTL_ALT") / CM_PER_M
        ret = max(p("RTL_ALT") / CM_PER_M, z_m)
        slope = p("RTL_CONE_SLOPE")
        if slope >= RTL_MIN_CONE_SLOPE:
            ret = min(ret, max(dist_m * slope, z_m + RTL_CONE_MIN_CLIMB_M))
        return ret

    def rtl_hover_altitude_m(self, p, return_alt_m: float, rest_z_m: float) -> float:
        return return_alt_m  # it loiters at its return altitude

    def rtl_wait_s(self, p) -> float:
        return p("RTL_LOIT_TIME") / MS_PER_S

    def encode_mode(self, mode: Mode) -> int:
        return copter_encode(mode)

    def mode_name(self, mode: Mode) -> str:
        return mode_name(mode, True)

    def mode_label(self, mode: Mode) -> str:
        return mode_name(mode, True)

    def set_mode_command(self, ap, param2: float, param3: float) -> Result:
        return self._set_mode(ap, int_param(param2, 0, 255))

    def set_mode_message(self, ap, custom_mode: int) -> Result:
        return self._set_mode(ap, custom_mode)

    def _set_mode(self, ap, number) -> Result:
        mode = None if number is None else copter_decode(number)
        if mode is not None:
            return ap.set_mode(mode)
        if number in COPTER_NOT_SIMULATED:
            return ap.refuse_mode(COPTER_NOT_SIMULATED[number])
        return self.no_such_mode(ap, number)

    def heartbeat_base_mode(self, mode: Mode) -> int:
        return mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | (mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                                                          if mode in GUIDED_FLAGS_MODES else 0)

    def fence_bits(self, p):
        """GCS_MAVLINK::update_sensor_status_flags with AC_Fence's sys_status_*: present while a
        fence type is configured (FENCE_TYPE, default 7), enabled while FENCE_ENABLE is on, and
        healthy unless a fence is breached, whether enabled or not. Nothing here breaches a
        fence, so the health bit is always set. A ground station that sees the bit clear reads
        a breach: MAVProxy said "fence breach" at connect when this vehicle left all three bits
        clear. (PX4's SYS_STATUS has no geofence component: none of the bits, ever.)"""
        bit = mavlink.MAV_SYS_STATUS_GEOFENCE
        present = bit if int(p("FENCE_TYPE")) != 0 else 0
        enabled = bit if present and int(p("FENCE_ENABLE")) == 1 else 0
        return present, enabled, bit

    def takeoff_altitude_m(self, param7: float, origin_alt_m: float) -> float | None:
        # param7 is metres above home; NaN is refused (there is no default takeoff altitude).
        return param7 if math.isfinite(param7) else math.nan
