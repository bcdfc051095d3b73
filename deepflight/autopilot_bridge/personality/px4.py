"""The PX4 personality (1.15): its commander's and navigator's modes, refusals and timeouts.

Boots in Hold (AUTO.LOITER), takes off in AUTO.TAKEOFF to MIS_TAKEOFF_ALT and then holds;
OFFBOARD needs a live setpoint stream (one within COM_OF_LOSS_T) and falls back to Hold when
the stream stops. Refusals are TEMPORARILY_REJECTED with a critical STATUSTEXT
(``printRejectMode``, "Arming denied: ...").
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from deepflight.autopilot_bridge.params import PX4_PARAMS
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_CRITICAL, Result
from deepflight.autopilot_bridge.personality.base import Limits, Personality, Transition, int_param
from deepflight.link.modes import (PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD, PX4_MAIN_POSCTL,
                                                   PX4_SUB_MISSION, Mode, mode_name, px4_decode, px4_encode,
                                                   px4_not_simulated, px4_split)

R = Result
# RTL's return cone (RtlDirect): its half angle is clipped to this range, deg.
RTL_CONE_MIN_DEG, RTL_CONE_MAX_DEG = 1.0, 89.0


class PX4(Personality):
    NAME = "px4"
    MAV_AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4
    FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # 1.15.0 release
    PARAM_ENCODE_CAPABILITY = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    PARAMS = PX4_PARAMS
    BYTEWISE_INTS = True
    BOOT_MODE = Mode.HOLD
    FLYING_MODE = Mode.HOLD
    GUIDED_MODE = Mode.HOLD
    TAKEOFF_MODE = Mode.TAKEOFF

    REFUSAL_RESULT = Result.TEMPORARILY_REJECTED
    REFUSAL_SEVERITY = MAV_SEVERITY_CRITICAL
    ARM_PREFIX = "Arming denied: "
    ARM_MODE_NOT_ARMABLE = "mode not suitable for arming"
    DISARM_DENIED_FLYING = "Disarming denied: not landed"
    MISSION_REFUSAL = "Switching to Mission is currently not possible: no mission"
    MISSION_CLIMBS_FROM_GROUND = True  # the navigator's mission takeoff
    FENCE_BREACH_TEXT = "Geofence violation"
    RTL_ON_GROUND_REFUSAL = "Switching to Return is currently not possible"
    LAND_COMMAND_TEXT = "Landing at current position"
    RTL_COMMAND_TEXT = "Returning to launch"
    MODES_LEFT_ON_DISARM = (Mode.LAND, Mode.TAKEOFF, Mode.RTL)  # PX4 leaves the auto modes that ended
    OFFBOARD_NEEDS_STREAM = True
    OFFBOARD_LOSS_HOLDS = True
    HOLDS_AFTER_TAKEOFF = True

    # The rows of docs/MODES.md that one command or one wait decides (the others need flight:
    # tests/autopilot_bridge/test_mode_transitions.py flies them over UDP).
    TRANSITIONS = (
        Transition("P2", "ground", "takeoff", Mode.HOLD, R.TEMPORARILY_REJECTED, "Takeoff denied: disarmed", False),
        Transition("P3", "ground armed", "rtl", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Return is currently not possible"),
        Transition("P4", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Mission is currently not possible: no mission", mode_args=(4, 4)),
        Transition("P4", "air", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Mission is currently not possible: no mission", mode_args=(4, 0)),
        Transition("P5", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Altitude is currently not possible", mode_args=(2, 0)),
        Transition("P5", "air", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Manual is currently not possible", mode_args=(1, 0)),
        Transition("P5", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Stabilized is currently not possible", mode_args=(7, 0)),
        Transition("P5", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Acro is currently not possible", mode_args=(5, 0)),
        Transition("P5", "air", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Follow Target is currently not possible", mode_args=(4, 8)),
        Transition("P5", "air", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Switching to Precision Land is currently not possible", mode_args=(4, 9)),
        Transition("P6", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED, "Unsupported auto mode",
                   mode_args=(4, 1)),
        Transition("P6", "air", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED, "Unsupported auto mode",
                   mode_args=(4, 7)),
        Transition("P6", "ground", "set_mode", Mode.HOLD, R.TEMPORARILY_REJECTED, "Unsupported auto mode",
                   mode_args=(4, 10)),
        Transition("P7", "ground", "set_mode", Mode.HOLD, R.DENIED, "Mode change denied: no such mode",
                   mode_args=(42, 0)),
        Transition("P8", "ground", "land", Mode.LAND, R.ACCEPTED, "Landing at current position", False),
        Transition("P9", "ground", "arm", Mode.HOLD, R.ACCEPTED, "Armed by external command", True),
        Transition("P10", "ground armed", "takeoff", Mode.TAKEOFF, R.ACCEPTED, "Takeoff to 2.0 m", True),
        Transition("P11", "air", "disarm", Mode.HOLD, R.TEMPORARILY_REJECTED, "Disarming denied: not landed", True),
        Transition("P12", "air", "set_mode", Mode.HOLD, R.DENIED, "Switching to Offboard is currently not possible",
                   mode_args=(PX4_MAIN_OFFBOARD, 0)),
        Transition("P13", "air streaming", "set_mode", Mode.OFFBOARD, R.ACCEPTED, None,
                   mode_args=(PX4_MAIN_OFFBOARD, 0)),
        Transition("P14", "offboard", "silence", Mode.HOLD, None, "Failsafe: no offboard setpoints, holding", True),
        Transition("P15", "air", "set_mode", Mode.POSCTL, R.ACCEPTED, None, True, mode_args=(PX4_MAIN_POSCTL, 0)),
        Transition("P16", "air high", "takeoff", Mode.TAKEOFF, R.ACCEPTED, "Already higher than takeoff altitude"),
        Transition("P17", "air", "land", Mode.LAND, R.ACCEPTED, "Landing at current position", True),
        Transition("P17", "air", "set_mode", Mode.LAND, R.ACCEPTED, None, True, mode_args=(4, 6)),
        Transition("P19", "air landing", "set_mode", Mode.HOLD, R.ACCEPTED, None, True, mode_args=(4, 3)),
        Transition("P20", "air landing streaming", "set_mode", Mode.OFFBOARD, R.ACCEPTED, None, True,
                   mode_args=(PX4_MAIN_OFFBOARD, 0)),
        Transition("P21", "air landing", "touchdown", Mode.HOLD, None, "Disarmed by auto disarm on land", False),
        Transition("P22", "air", "disarm forced", Mode.HOLD, R.ACCEPTED, "Disarmed by external command", False),
        Transition("P23", "air", "rtl", Mode.RTL, R.ACCEPTED, "Returning to launch", True),
        Transition("P23", "offboard", "set_mode", Mode.RTL, R.ACCEPTED, None, True, mode_args=(4, 5)),
        Transition("P26", "crashed", "arm", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Arming denied: crashed, restart the vehicle", False),
        Transition("P26", "crashed", "arm forced", Mode.HOLD, R.TEMPORARILY_REJECTED,
                   "Arming denied: crashed, restart the vehicle", False),
    )

    def refuse_mode_text(self, name: str) -> str:
        return f"Switching to {name} is currently not possible"

    def no_such_mode(self, ap, number) -> Result:
        """PX4 1.15 answers an unknown main mode ACCEPTED and does nothing; an ACCEPTED that
        changes nothing misleads a client, so this vehicle answers DENIED."""
        ap.say(MAV_SEVERITY_CRITICAL, "Mode change denied: no such mode")
        return Result.DENIED

    def default_takeoff_altitude_m(self, p) -> float | None:
        return p("MIS_TAKEOFF_ALT")

    def reposition_refusal(self, ap, change_mode: bool) -> Result | None:
        if ap.mode is not self.GUIDED_MODE and not change_mode:
            return Result.ACCEPTED  # PX4: the point waits for Hold; this vehicle does not keep it
        return None

    def fly_reposition(self, ap, point: tuple, speed_m_s: float) -> Result:
        ap.hold_at(point, speed_m_s)
        return Result.ACCEPTED

    def mission_speed_m_s(self, p) -> float:
        return min(p("MPC_XY_CRUISE"), p("MPC_XY_VEL_MAX"))

    def acceptance_radius_m(self, p, item_radius_m: float) -> float:
        """The item's own radius, or NAV_ACC_RAD (the navigator's default)."""
        return item_radius_m if item_radius_m > 0 else p("NAV_ACC_RAD")

    def altitude_acceptance_m(self, p) -> float:
        return p("NAV_MC_ALT_RAD")

    def fence_action(self, p) -> str | None:
        """GF_ACTION (PX4-Autopilot dea15f6, src/modules/navigator/geofence_params.c:
        ``PARAM_DEFINE_INT32(GF_ACTION, 2)``, Hold mode)."""
        return {0: None, 1: "warn", 2: "hold", 3: "rtl", 4: "terminate", 5: "land"}[int(p("GF_ACTION"))]

    def limits(self, p) -> Limits:
        return Limits(p("MPC_XY_VEL_MAX"), p("MPC_Z_VEL_MAX_UP"), p("MPC_Z_VEL_MAX_DN"),
                      math.radians(p("MC_YAWRATE_MAX")))

    def setpoint_loss_timeout_s(self, p) -> float:
        return p("COM_OF_LOSS_T")

    def takeoff_climb_m_s(self, p) -> float:
        return p("MPC_TKO_SPEED")

    def land_speed_m_s(self, p) -> float:
        return p("MPC_LAND_SPEED")

    def auto_disarm_delay_s(self, p, took_off: bool, mode: Mode) -> float:
        return p("COM_DISARM_LAND") if took_off else p("COM_DISARM_PRFLT")

    def return_altitude_m(self, p, dist_m, z_m) -> float:
        """RtlDirect: within RTL_MIN_DIST of home at most distance / tan(RTL_CONE_ANG)."""
        ret = p("RTL_RETURN_ALT")
        if dist_m is None:
            return ret
        cone = p("RTL_CONE_ANG")
        if cone > 0 and dist_m <= p("RTL_MIN_DIST"):
            ret = min(ret, dist_m / math.tan(math.radians(min(max(cone, RTL_CONE_MIN_DEG), RTL_CONE_MAX_DEG))))
        return max(ret, z_m)

    def rtl_hover_altitude_m(self, p, return_alt_m: float, rest_z_m: float) -> float:
        return min(return_alt_m, max(p("RTL_DESCEND_ALT"), rest_z_m))

    def rtl_wait_s(self, p) -> float:
        return p("RTL_LAND_DELAY")

    def encode_mode(self, mode: Mode) -> int:
        return px4_encode(mode)

    def mode_name(self, mode: Mode) -> str:
        return mode_name(mode, False)

    def mode_label(self, mode: Mode) -> str:
        return {Mode.HOLD: "Hold", Mode.TAKEOFF: "Takeoff", Mode.LAND: "Land", Mode.OFFBOARD: "Offboard",
                Mode.POSCTL: "Position", Mode.RTL: "Return", Mode.MISSION: "Mission",
                Mode.STABILIZE: "Stabilized"}[mode]

    def set_mode_command(self, ap, param2: float, param3: float) -> Result:
        main, sub = int_param(param2, 0, 255), int_param(param3 if math.isfinite(param3) else 0.0, 0, 255)
        return self._set_mode(ap, main, sub)

    def set_mode_message(self, ap, custom_mode: int) -> Result:
        return self._set_mode(ap, *px4_split(custom_mode))

    def _set_mode(self, ap, main, sub) -> Result:
        if main == PX4_MAIN_AUTO and sub == 0:
            sub = PX4_SUB_MISSION  # PX4: AUTO without a sub mode is AUTO.MISSION
        mode = None if main is None or sub is None else px4_decode(main, sub)
        if mode is not None:
            return ap.set_mode(mode)
        name = None if main is None or sub is None else px4_not_simulated(main, sub)
        if name is not None:
            return ap.refuse_mode(name)
        if main == PX4_MAIN_AUTO:  # an AUTO sub mode PX4 does not have: its commander's own words
            return ap.refuse("Unsupported auto mode")
        return self.no_such_mode(ap, main)

    def takeoff_altitude_m(self, param7: float, origin_alt_m: float) -> float | None:
        # param7 is the AMSL altitude; NaN means MIS_TAKEOFF_ALT.
        return param7 - origin_alt_m if math.isfinite(param7) else None

