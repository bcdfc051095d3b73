"""The simulated autopilot: arming, takeoff, landing, modes and offboard rules (SPEC §4).

A state machine of its own, in the simulator's frames (ENU world, FLU body) and simulated
time; it knows nothing of the MAVLink wire (``protocol.py`` decodes into it and encodes
out of it). Each physics tick :meth:`Autopilot.update` turns the current mode, setpoint
and vehicle state into the :class:`~deepflight.sim.vehicle.ControlCommand` the quadrotor's
velocity / yaw-rate controller tracks, or into "motors off".

Landed states: ON_GROUND (disarmed, or armed and idle), TAKEOFF (climbing to the takeoff
altitude), IN_AIR, LANDING. Altitudes are of the body centre above the ground plane, so a
vehicle resting on the ground reads half its box height.

Every mode change, with its COMMAND_ACK result and STATUSTEXT, is tabled in docs/MODES.md
(one test a row). Two personalities share the machine. PX4: boots in Hold, takes off in AUTO.TAKEOFF to
MIS_TAKEOFF_ALT and then holds; OFFBOARD needs a live setpoint stream (one within
COM_OF_LOSS_T) and falls back to Hold when the stream stops. ArduCopter: boots in
STABILIZE, takes off inside GUIDED to NAV_TAKEOFF's param7, and in GUIDED stops (holds
position) when no velocity command came for GUID_TIMEOUT.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from deepflight.autopilot_bridge.frames import heading_to_world, world_to_heading, wrap_pi
from deepflight.autopilot_bridge.params import COPTER_PARAMS, PX4_PARAMS, ParamStore
from deepflight.autopilot_bridge.px4_modes import Mode, mode_name
from deepflight.sim.vehicle import ControlCommand, VehicleState

FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2 that forces (dis)arming


class Result(enum.IntEnum):
    """Command outcomes; the values are MAV_RESULT's."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Landed(enum.IntEnum):
    """Values are MAV_LANDED_STATE's."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class Setpoint:
    """One offboard / guided setpoint, already in the simulator's frames.

    ``frame`` "world": ``velocity`` is (east, north) m/s; "heading": (forward, left) m/s
    in the heading frame (yaw only, as PX4's and ArduPilot's body frames are). ``position``
    is world (x, y) m; ``altitude_m`` above the ground plane; ``climb_m_s`` > 0 climbs;
    ``yaw_enu`` absolute; ``yaw_rate_rad_s`` FLU (> 0 counter-clockwise seen from above).
    A field left None is not controlled by this setpoint.
    """

    t_s: float
    frame: str = "heading"
    velocity: tuple | None = None
    position: tuple | None = None
    climb_m_s: float | None = None
    altitude_m: float | None = None
    yaw_enu: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class Status:
    """What telemetry reports about the autopilot."""

    armed: bool
    mode: Mode
    landed: Landed
    home: tuple  # (x, y, z, yaw) ENU
    setpoint: Setpoint | None
    offboard_live: bool
    crashed: bool


# Guidance gains of the position-holding outer loops (the inner loops are the sim's).
_KP_POS = 1.0  # 1/s
_HOLD_SPEED_M_S = 2.0
_KP_YAW = 1.5  # 1/s
_HOLD_YAW_RATE = 1.0  # rad/s
_KP_ALT = 2.0  # 1/s
_LIFTOFF_M = 0.15  # above resting height: airborne
_TOUCHDOWN_M = 0.05
_MAX_ALT_M = 50.0
_MAX_RANGE_M = 10000.0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class Autopilot:
    """The autopilot of one simulated vehicle."""

    def __init__(self, ardupilot: bool = False, rest_z_m: float = 0.125, notify=None, clock=None):
        """``notify(severity, text)`` receives operator messages (MAV_SEVERITY numbers);
        ``clock`` has ``now_s()`` (simulated time)."""
        self.ardupilot = ardupilot
        self.params = ParamStore(COPTER_PARAMS if ardupilot else PX4_PARAMS, bytewise_ints=not ardupilot)
        self.rest_z_m = rest_z_m
        self._notify = notify or (lambda severity, text: None)
        self._clock = clock
        self.armed = False
        self.mode = Mode.STABILIZE if ardupilot else Mode.HOLD
        self.landed = Landed.ON_GROUND
        self.crashed = False
        self.home = (0.0, 0.0, rest_z_m, 0.0)
        self.setpoint: Setpoint | None = None
        self._last_setpoint_t = -math.inf
        self._last_velocity_t = -math.inf
        self._hold = None  # (x, y, z, yaw) held in HOLD-like modes
        self._hold_speed = _HOLD_SPEED_M_S  # how fast Hold flies to its point (DO_REPOSITION sets it)
        self._rtl_phase = None  # "climb", "return", "descend", "wait" (then LANDING), or None
        self._rtl_alt = None
        self._rtl_wait_since = None
        self._alt_latch = None  # altitude held while a setpoint leaves z uncontrolled
        self._takeoff_z = None
        self._armed_t = 0.0
        self._landed_t = 0.0
        self._touchdown_since = None
        self._took_off = False
        self._state: VehicleState | None = None
        self._said: dict = {}  # statustext kind -> last time said

    # -- helpers ------------------------------------------------------------------------
    def _now(self) -> float:
        return self._clock.now_s() if self._clock is not None else (self._state.t_s if self._state else 0.0)

    def say(self, severity: int, text: str, kind: str | None = None, every_s: float = 1.0) -> None:
        """Tell the operator; with ``kind``, at most once per ``every_s`` of simulated time."""
        if kind is not None:
            now = self._now()
            if now - self._said.get(kind, -math.inf) < every_s:
                return
            self._said[kind] = now
        self._notify(severity, text)

    def p(self, name: str) -> float:
        return self.params.value(name)

    @property
    def limits(self):
        """(horizontal m/s, climb m/s, descent m/s, yaw rate rad/s)."""
        if self.ardupilot:
            return (self.p("WPNAV_SPEED") / 100, self.p("WPNAV_SPEED_UP") / 100, self.p("WPNAV_SPEED_DN") / 100,
                    math.radians(self.p("ATC_RATE_Y_MAX")))
        return (self.p("MPC_XY_VEL_MAX"), self.p("MPC_Z_VEL_MAX_UP"), self.p("MPC_Z_VEL_MAX_DN"),
                math.radians(self.p("MC_YAWRATE_MAX")))

    def offboard_live(self, now: float | None = None) -> bool:
        now = self._now() if now is None else now
        return now - self._last_setpoint_t <= self._loss_timeout()

    def _loss_timeout(self) -> float:
        return self.p("GUID_TIMEOUT") if self.ardupilot else self.p("COM_OF_LOSS_T")

    def status(self) -> Status:
        return Status(self.armed, self.mode, self.landed, self.home, self.setpoint, self.offboard_live(),
                      self.crashed)

    def _enter_hold(self, mode: Mode = Mode.HOLD) -> None:
        s = self._state
        self.mode = mode
        self._hold_speed = _HOLD_SPEED_M_S
        if s is not None:
            z = max(s.z, self.rest_z_m) if self.landed in (Landed.IN_AIR, Landed.TAKEOFF) else s.z
            self._hold = (s.x, s.y, z, s.yaw)

    def reset_home(self, s: VehicleState) -> None:
        self._state = s
        self.home = (s.x, s.y, s.z, s.yaw)

    # -- refusals -----------------------------------------------------------------------
    def refuse(self, text: str) -> Result:
        """A command the vehicle cannot carry out now, answered as each autopilot answers it:
        PX4's commander TEMPORARILY_REJECTED with a critical message (``printRejectMode``,
        "Arming denied: ..."), ArduCopter FAILED with a warning (``mode_change_failed``,
        "Arm: ...")."""
        self.say(4 if self.ardupilot else 2, text)
        return Result.FAILED if self.ardupilot else Result.TEMPORARILY_REJECTED

    def refuse_mode(self, name: str) -> Result:
        """DO_SET_MODE to a mode the real autopilot has but this vehicle does not fly (PX4's
        Altitude, Manual, Stabilized, Acro, ...; ArduCopter's ALT_HOLD, POSHOLD, ...)."""
        if self.ardupilot:
            return self.refuse(f"Mode change to {name} failed: not simulated")
        return self.refuse(f"Switching to {name} is currently not possible")

    def no_such_mode(self, number) -> Result:
        """DO_SET_MODE to a mode number the autopilot does not have. ArduCopter: FAILED and
        "No such mode N". PX4 1.15 answers an unknown main mode ACCEPTED and does nothing; an
        ACCEPTED that changes nothing misleads a client, so this vehicle answers DENIED."""
        if self.ardupilot:
            return self.refuse("No such mode" if number is None else f"No such mode {number}")
        self.say(2, "Mode change denied: no such mode")
        return Result.DENIED

    def _mode_label(self, mode: Mode) -> str:
        """The mode's name in the personality's refusal messages."""
        if self.ardupilot:
            return mode_name(mode, True)
        return {Mode.HOLD: "Hold", Mode.TAKEOFF: "Takeoff", Mode.LAND: "Land", Mode.OFFBOARD: "Offboard",
                Mode.POSCTL: "Position", Mode.RTL: "Return", Mode.MISSION: "Mission",
                Mode.STABILIZE: "Stabilized"}[mode]

    # -- commands -----------------------------------------------------------------------
    def arm(self, force: bool = False) -> Result:
        """COMPONENT_ARM_DISARM(1). Refused after a collision, even forced: PX4 runs its
        arming checks for every external arm request, forced or not, and a crashed airframe
        has to be inspected (here: the vehicle restarted). Refused in modes the autopilot
        does not arm in: PX4 Land and Return (mode_req_prevent_arming), ArduCopter LAND, RTL
        and AUTO."""
        if self.armed:
            return Result.ACCEPTED
        prefix = "Arm: " if self.ardupilot else "Arming denied: "
        if self.crashed:
            return self.refuse(prefix + "crashed, restart the vehicle")
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse(prefix + "not landed")
        if not force and self.mode in (Mode.MISSION, Mode.RTL, Mode.LAND):
            return self.refuse(prefix + ("Mode not armable" if self.ardupilot else "mode not suitable for arming"))
        self.armed = True
        self._armed_t = self._now()
        self._took_off = False
        if self._state is not None:
            self.home = (self._state.x, self._state.y, self._state.z, self._state.yaw)
        self.say(6, "Armed by external command")
        return Result.ACCEPTED

    def disarm(self, force: bool = False, reason: str = "Disarmed by external command") -> Result:
        """COMPONENT_ARM_DISARM(0). In the air only forced (param2 = 21196), as PX4 and
        ArduPilot: the motors stop and the vehicle falls."""
        if not self.armed:
            return Result.ACCEPTED
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse("Disarm denied: flying" if self.ardupilot else "Disarming denied: not landed")
        self.armed = False
        self._takeoff_z = None
        self._rtl_phase = None
        if not self.ardupilot and self.mode in (Mode.LAND, Mode.TAKEOFF, Mode.RTL):
            self.mode = Mode.HOLD  # PX4 leaves the auto modes that ended in a landing
        if self.landed in (Landed.TAKEOFF, Landed.LANDING):
            self.landed = Landed.IN_AIR
        self.say(6, reason)
        return Result.ACCEPTED

    def takeoff(self, altitude_m: float | None = None) -> Result:
        """Climb to ``altitude_m`` above the ground plane (None: the personality's default).

        PX4: refused disarmed (PX4 1.15 would switch to Takeoff and wait for arming); in the
        air accepted, as PX4's navigator takes it: climb to the takeoff altitude, or, when
        already above it, "Already higher than takeoff altitude" and hold where it is.
        ArduCopter: only armed, on the ground and in GUIDED (``do_user_takeoff_start``)."""
        if not self.armed:
            return self.refuse("Takeoff denied: disarmed")
        if self.ardupilot and self.landed != Landed.ON_GROUND:
            return self.refuse("Takeoff denied: already flying")
        if self.ardupilot and self.mode is not Mode.OFFBOARD:
            return self.refuse("Takeoff denied: mode must be GUIDED")
        if altitude_m is None:
            altitude_m = self.p("MIS_TAKEOFF_ALT") if not self.ardupilot else None
        if altitude_m is None or not math.isfinite(altitude_m) or not 0.5 <= altitude_m <= _MAX_ALT_M:
            return self.refuse(f"Takeoff denied: altitude {altitude_m!r} m outside [0.5, {_MAX_ALT_M:g}]")
        s = self._state
        if self.landed != Landed.ON_GROUND and s is not None and s.z >= altitude_m:
            self.say(6, "Already higher than takeoff altitude")
            altitude_m = float(s.z)
        self._takeoff_z = float(altitude_m)
        self._rtl_phase = None
        if not self.ardupilot:
            self.mode = Mode.TAKEOFF
        self._hold = (s.x, s.y, self._takeoff_z, s.yaw) if s is not None else None
        self._hold_speed = _HOLD_SPEED_M_S
        if self.landed == Landed.ON_GROUND:
            self._took_off = True
        self.landed = Landed.TAKEOFF
        self.say(6, f"Takeoff to {altitude_m:.1f} m")
        return Result.ACCEPTED

    def land(self, command: bool = False) -> Result:
        """Land where the vehicle is. Always accepted, as PX4 ("always allow to switch into it
        [...] as emergency mode") and ArduCopter do, on the ground too (the mode changes; a
        vehicle in Land does not arm). ``command``: NAV_LAND, which PX4 announces."""
        self.mode = Mode.LAND
        self._takeoff_z = None
        self._rtl_phase = None
        if command and not self.ardupilot:
            self.say(6, "Landing at current position")
        if self.landed == Landed.ON_GROUND:
            return Result.ACCEPTED
        s = self._state
        self._hold = (s.x, s.y, s.z, s.yaw) if s is not None else self._hold
        self.landed = Landed.LANDING
        self._touchdown_since = None
        return Result.ACCEPTED

    def rtl(self, command: bool = False) -> Result:
        """Return to launch: climb to the return altitude (PX4 RTL_RETURN_ALT, ArduCopter
        RTL_ALT; the current one if higher), fly home, then PX4 descends to RTL_DESCEND_ALT,
        waits RTL_LAND_DELAY and lands, ArduCopter loiters RTL_LOIT_TIME and lands; the mode
        stays RTL throughout and the vehicle disarms on the ground (PX4 after
        COM_DISARM_LAND, ArduCopter at once). On the ground PX4 refuses it (the navigator has
        nowhere to return from); ArduCopter enters RTL and stays put. ``command``:
        NAV_RETURN_TO_LAUNCH, which PX4 announces."""
        if self.landed == Landed.ON_GROUND:
            if not self.ardupilot:
                return self.refuse("Switching to Return is currently not possible")
            self.mode = Mode.RTL
            self._rtl_phase = None
            return Result.ACCEPTED
        if self.mode is Mode.RTL and self._rtl_phase is not None:
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        s = self._state
        self.mode = Mode.RTL
        self._rtl_alt = _clip(self._return_altitude(s), self.rest_z_m, _MAX_ALT_M)
        self._rtl_phase = "climb"
        self._rtl_wait_since = None
        if s is not None:
            self._hold = (s.x, s.y, self._rtl_alt, s.yaw)
        if command and not self.ardupilot:
            self.say(6, "Returning to launch")
        return Result.ACCEPTED

    def _return_altitude(self, s) -> float:
        """RTL's return altitude above the ground plane (home), cone included: near home
        neither autopilot climbs all the way. PX4 (RtlDirect): within RTL_MIN_DIST of home at
        most distance / tan(RTL_CONE_ANG); ArduCopter (ModeRTL): at most distance x
        RTL_CONE_SLOPE, but at least 2.5 m above the current altitude. Never below the
        current altitude."""
        if s is None:
            return self.p("RTL_ALT") / 100 if self.ardupilot else self.p("RTL_RETURN_ALT")
        dist = math.hypot(s.x - self.home[0], s.y - self.home[1])
        if self.ardupilot:
            ret = max(self.p("RTL_ALT") / 100, s.z)
            slope = self.p("RTL_CONE_SLOPE")
            if slope >= 0.5:  # ArduCopter's RTL_MIN_CONE_SLOPE
                ret = min(ret, max(dist * slope, s.z + 2.5))
            return ret
        ret = self.p("RTL_RETURN_ALT")
        cone = self.p("RTL_CONE_ANG")
        if cone > 0 and dist <= self.p("RTL_MIN_DIST"):
            ret = min(ret, dist / math.tan(math.radians(_clip(cone, 1.0, 89.0))))
        return max(ret, s.z)

    def set_mode(self, mode: Mode) -> Result:
        """DO_SET_MODE to a mode this vehicle flies; see :meth:`refuse_mode` and
        :meth:`no_such_mode` for the others."""
        if mode is self.mode and mode is not Mode.RTL:
            return Result.ACCEPTED
        if mode is Mode.MISSION:
            if self.ardupilot:
                return self.refuse("Mode change to AUTO failed: no mission")
            return self.refuse("Switching to Mission is currently not possible: no mission")
        if mode is Mode.OFFBOARD:
            if not self.ardupilot and not self.offboard_live():
                # PX4 answers TEMPORARILY_REJECTED here; SPEC §4 fixes DENIED for this vehicle.
                self.say(2, "Switching to Offboard is currently not possible")
                return Result.DENIED
            self.mode = Mode.OFFBOARD
            self._alt_latch = None
            self._rtl_phase = None
            self._end_takeoff_or_landing()
            s = self._state
            if s is not None:
                self._hold = (s.x, s.y, s.z if self.landed != Landed.ON_GROUND else self.rest_z_m, s.yaw)
            return Result.ACCEPTED
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.LAND:
            return self.land()
        if mode is Mode.RTL:
            return self.rtl()
        self._rtl_phase = None
        self._end_takeoff_or_landing()
        self._enter_hold(mode)
        return Result.ACCEPTED

    def reposition(self, target_xy, altitude_m, yaw_enu, speed_m_s, change_mode: bool) -> Result:
        """MAV_CMD_DO_REPOSITION, already in the simulator's frames: fly to ``target_xy`` (world
        x, y; None: stay) at ``altitude_m`` above the ground plane (None: the current one),
        facing ``yaw_enu`` (None: keep the heading), at ``speed_m_s`` (None: the default), and
        hold there.

        PX4 (commander + navigator): with the change-mode flag the vehicle switches to
        AUTO.LOITER and the reposition point becomes the loiter point; without it the mode
        stays and the point applies only in Hold. Disarmed or on the ground the command is
        accepted and the point ignored (PX4's navigator only repositions an armed vehicle in
        the air). ArduCopter: the point is a GUIDED position target; outside GUIDED without
        the change-mode flag it is DENIED.
        """
        if target_xy is not None and math.hypot(target_xy[0] - self.home[0],
                                                target_xy[1] - self.home[1]) > _MAX_RANGE_M:
            self.say(4, "Reposition denied: beyond 10 km of home")
            return Result.DENIED
        if altitude_m is not None and not self.rest_z_m <= altitude_m <= _MAX_ALT_M:
            self.say(4, f"Reposition denied: altitude {altitude_m:.1f} m outside [0, {_MAX_ALT_M:g}]")
            return Result.DENIED
        guided = Mode.OFFBOARD if self.ardupilot else Mode.HOLD
        if self.mode is not guided and not change_mode:
            if self.ardupilot:
                self.say(4, "Reposition denied: mode must be GUIDED")
                return Result.DENIED
            return Result.ACCEPTED  # PX4: the point waits for Hold; this vehicle does not keep it
        if self.mode is not guided:
            result = self.set_mode(guided)
            if result != Result.ACCEPTED:
                return result
        s = self._state
        if not self.armed or self.landed == Landed.ON_GROUND or s is None:
            self.say(6, "Reposition: not flying, position ignored")
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        x, y = target_xy if target_xy is not None else (s.x, s.y)
        z = altitude_m if altitude_m is not None else max(s.z, self.rest_z_m)
        yaw = yaw_enu if yaw_enu is not None else s.yaw
        xy_max = self.limits[0]
        speed = _clip(speed_m_s, 0.1, xy_max) if speed_m_s is not None else xy_max
        if self.ardupilot:
            return Result.ACCEPTED if self.on_setpoint(Setpoint(self._now(), "world", None, (x, y), None, z, yaw)) \
                else Result.DENIED
        self._hold = (x, y, z, yaw)
        self._hold_speed = speed
        return Result.ACCEPTED

    def _end_takeoff_or_landing(self) -> None:
        """A mode commanded while climbing or landing ends the climb or the landing, as PX4's
        commander and ArduCopter do (SPEC §4): the vehicle is simply in the air, and the new
        mode flies it from where it is. Without this, the tick's takeoff branch kept climbing
        and then overrode the new mode with Hold (issue 11: MAVSDK's offboard.start() during
        the climb was ACCEPTED, then lost to "Takeoff complete, holding")."""
        if self.landed in (Landed.TAKEOFF, Landed.LANDING):
            self.landed = Landed.IN_AIR
        self._takeoff_z = None

    # -- setpoints ----------------------------------------------------------------------
    def on_setpoint(self, sp: Setpoint) -> bool:
        """Take a setpoint; clamps it to the vehicle's limits (saying so). False: rejected."""
        vals = [v for v in (sp.climb_m_s, sp.altitude_m, sp.yaw_enu, sp.yaw_rate_rad_s) if v is not None]
        vals += list(sp.velocity or ()) + list(sp.position or ())
        if not all(isinstance(v, float) and math.isfinite(v) for v in vals):
            self.say(4, "Setpoint rejected: non-finite field", kind="sp_nan")
            return False
        if sp.velocity is None and sp.position is None and sp.climb_m_s is None and sp.altitude_m is None \
                and sp.yaw_rate_rad_s is None and sp.yaw_enu is None:
            self.say(4, "Setpoint rejected: nothing this vehicle can track", kind="sp_empty")
            return False
        if sp.position is not None and math.hypot(sp.position[0] - self.home[0],
                                                  sp.position[1] - self.home[1]) > _MAX_RANGE_M:
            self.say(4, "Setpoint rejected: position beyond 10 km of home", kind="sp_range")
            return False
        xy_max, up_max, dn_max, yaw_max = self.limits
        clamped = []
        vel = sp.velocity
        if vel is not None:
            n = math.hypot(vel[0], vel[1])
            if n > xy_max:
                vel = (vel[0] * xy_max / n, vel[1] * xy_max / n)
                clamped.append(f"speed {n:.1f}>{xy_max:.1f} m/s")
        climb = sp.climb_m_s
        if climb is not None and not -dn_max <= climb <= up_max:
            clamped.append(f"climb {climb:.1f} m/s")
            climb = _clip(climb, -dn_max, up_max)
        alt = sp.altitude_m
        if alt is not None and not self.rest_z_m <= alt <= _MAX_ALT_M:
            clamped.append(f"altitude {alt:.1f} m")
            alt = _clip(alt, self.rest_z_m, _MAX_ALT_M)
        rate = sp.yaw_rate_rad_s
        if rate is not None and abs(rate) > yaw_max:
            clamped.append(f"yaw rate {math.degrees(rate):.0f} deg/s")
            rate = _clip(rate, -yaw_max, yaw_max)
        if clamped:
            self.say(4, "Setpoint clamped to limits: " + ", ".join(clamped), kind="sp_clamp", every_s=5.0)
            sp = Setpoint(sp.t_s, sp.frame, vel, sp.position, climb, alt, sp.yaw_enu, rate)
        prev = self.setpoint
        self.setpoint = sp
        self._last_setpoint_t = sp.t_s
        if sp.velocity is not None or sp.climb_m_s is not None or sp.yaw_rate_rad_s is not None:
            self._last_velocity_t = sp.t_s
        if prev is None or prev.climb_m_s != sp.climb_m_s or prev.altitude_m != sp.altitude_m:
            self._alt_latch = None
        return True

    def on_collision(self) -> None:
        """The airframe hit something: motors stop, as a crashed aircraft's do."""
        self.crashed = True
        self._rtl_phase = None
        if self.armed:
            self.armed = False
            self._takeoff_z = None

    # -- the tick -----------------------------------------------------------------------
    def update(self, s: VehicleState):
        """Advance the state machine to ``s``; returns the ControlCommand, or None for motors off."""
        self._state = s
        now = s.t_s
        airborne_z = self.rest_z_m + _LIFTOFF_M
        if self.mode is Mode.OFFBOARD and not self.ardupilot and not self.offboard_live(now):
            self.say(4, "Failsafe: no offboard setpoints, holding")
            self._enter_hold(Mode.HOLD)
        if not self.armed:
            self.landed = Landed.ON_GROUND if (s.z < self.rest_z_m + _TOUCHDOWN_M and abs(s.vz) < 0.2) \
                else Landed.IN_AIR
            return None
        if self.landed == Landed.ON_GROUND:
            p_disarm = -1.0 if self.ardupilot else self.p("COM_DISARM_PRFLT")
            if self.ardupilot:
                p_disarm = self.p("DISARM_DELAY") or -1.0
            since = now - (self._landed_t if self._took_off else self._armed_t)
            delay = self.p("COM_DISARM_LAND") if (self._took_off and not self.ardupilot) else p_disarm
            if self.ardupilot and self._took_off and self.mode in (Mode.LAND, Mode.RTL):
                delay = 0.0  # ArduCopter's LAND and RTL disarm on touchdown
            if delay >= 0 and since > delay:
                self.disarm(reason="Disarmed by auto disarm on land" if self._took_off else
                            "Disarmed by auto preflight disarming")
                return None
        if self.landed == Landed.TAKEOFF:
            hx, hy, hz, hyaw = self._hold
            if s.z >= hz - 0.05:
                self.landed = Landed.IN_AIR
                self._takeoff_z = None
                # Hold only if still in Takeoff: a mode commanded during the climb stands
                # (set_mode ends the takeoff, so this guards what it does not cover).
                if not self.ardupilot and self.mode is Mode.TAKEOFF:
                    self.mode = Mode.HOLD
                    self.say(6, "Takeoff complete, holding")
                self._hold = (hx, hy, hz, hyaw)
            else:
                tko = self.p("MPC_TKO_SPEED") if not self.ardupilot else self.limits[1]
                return self._goto(s, hx, hy, hyaw, up=_clip(_KP_ALT * (hz - s.z), -tko, tko))
        if self.landed == Landed.LANDING or (self.mode is Mode.LAND and self.landed == Landed.IN_AIR):
            self.landed = Landed.LANDING
            if s.z < self.rest_z_m + _TOUCHDOWN_M and abs(s.vz) < 0.15:
                self._touchdown_since = now if self._touchdown_since is None else self._touchdown_since
                if now - self._touchdown_since > 0.3:
                    self.landed = Landed.ON_GROUND
                    self._landed_t = now
                    self.say(6, "Landing detected")
                    return None
            else:
                self._touchdown_since = None
            hx, hy, _, hyaw = self._hold
            return self._goto(s, hx, hy, hyaw, up=-self._land_speed())
        if self.mode is Mode.RTL and self._rtl_phase is not None:
            return self._rtl(s, now)
        if self.mode is Mode.OFFBOARD:
            return self._offboard(s, now, airborne_z)
        # HOLD, POSCTL, STABILIZE (no sticks): hold position.
        if self.landed == Landed.ON_GROUND:
            return None
        if self._hold is None:
            self._enter_hold(self.mode)
        hx, hy, hz, hyaw = self._hold
        return self._goto(s, hx, hy, hyaw, alt=hz, speed=self._hold_speed)

    def _rtl(self, s: VehicleState, now: float):
        """One tick of RTL's climb, return and (PX4) descent or (ArduCopter) loiter; the landing
        itself is the LANDING branch of :meth:`update`, still in RTL."""
        hx, hy = self.home[0], self.home[1]
        xy_max = self.limits[0]
        if self._rtl_phase == "climb":
            x, y, z, yaw = self._hold
            if s.z < self._rtl_alt - 0.1:
                return self._goto(s, x, y, yaw, alt=self._rtl_alt)
            self._rtl_phase = "return"
        if self._rtl_phase == "return":
            if math.hypot(hx - s.x, hy - s.y) > 0.3:
                return self._goto(s, hx, hy, s.yaw, alt=self._rtl_alt, speed=xy_max)
            self._rtl_phase = "descend"
            self._hold = (hx, hy, self._rtl_alt, s.yaw)
        _, _, _, yaw = self._hold
        if self._rtl_phase == "descend":
            # PX4 descends to RTL_DESCEND_ALT above home; ArduCopter loiters at its return altitude.
            target = self._rtl_alt if self.ardupilot else min(self._rtl_alt, max(self.p("RTL_DESCEND_ALT"),
                                                                               self.rest_z_m))
            if abs(s.z - target) > 0.1:
                return self._goto(s, hx, hy, yaw, alt=target)
            self._rtl_phase = "wait"
            self._rtl_wait_since = now
            self._hold = (hx, hy, target, yaw)
        wait = self.p("RTL_LOIT_TIME") / 1000 if self.ardupilot else self.p("RTL_LAND_DELAY")
        if wait < 0 or now - self._rtl_wait_since < wait:  # PX4: RTL_LAND_DELAY < 0 loiters for good
            return self._goto(s, hx, hy, yaw, alt=self._hold[2])
        self._rtl_phase = None
        self.landed = Landed.LANDING
        self._touchdown_since = None
        self._hold = (hx, hy, s.z, yaw)
        return self._goto(s, hx, hy, yaw, up=-self._land_speed())

    def _land_speed(self) -> float:
        return (self.p("LAND_SPEED") / 100) if self.ardupilot else self.p("MPC_LAND_SPEED")

    def _goto(self, s: VehicleState, x: float, y: float, yaw: float, alt=None, up=0.0, speed=_HOLD_SPEED_M_S,
              ff=(0.0, 0.0)) -> ControlCommand:
        vx, vy = _KP_POS * (x - s.x) + ff[0], _KP_POS * (y - s.y) + ff[1]
        n = math.hypot(vx, vy)
        if n > speed:
            vx, vy = vx * speed / n, vy * speed / n
        f, l = world_to_heading(vx, vy, s.yaw)
        rate = _clip(_KP_YAW * wrap_pi(yaw - s.yaw), -_HOLD_YAW_RATE, _HOLD_YAW_RATE)
        return ControlCommand(f, l, rate, altitude_m=alt, up_m_s=up)

    def _offboard(self, s: VehicleState, now: float, airborne_z: float):
        sp = self.setpoint
        if self.ardupilot and (sp is None or now - self._last_velocity_t > self.p("GUID_TIMEOUT")) \
                and (sp is None or sp.position is None):
            # GUID_TIMEOUT: stop and hold where the vehicle is.
            if sp is not None:
                self.say(4, "Guided: no velocity command, stopping")
                self.setpoint = None
                self._hold = (s.x, s.y, max(s.z, self.rest_z_m), s.yaw)
            if self.landed == Landed.ON_GROUND:
                return None
            hx, hy, hz, hyaw = self._hold if self._hold else (s.x, s.y, s.z, s.yaw)
            return self._goto(s, hx, hy, hyaw, alt=hz)
        climbing = sp is not None and ((sp.climb_m_s or 0.0) > 0.05 or
                                       (sp.altitude_m is not None and sp.altitude_m > airborne_z))
        if self.landed == Landed.ON_GROUND:
            if not climbing:
                return None
            self.landed = Landed.IN_AIR
            self._took_off = True
        elif s.z < self.rest_z_m + _TOUCHDOWN_M and not climbing and sp is not None and \
                (sp.climb_m_s or 0.0) < 0 and abs(s.vz) < 0.15:
            self.landed = Landed.ON_GROUND
            self._landed_t = now
            return None
        # Horizontal.
        if sp.position is not None:
            ff = (0.0, 0.0)
            if sp.velocity is not None:
                ff = sp.velocity if sp.frame == "world" else heading_to_world(sp.velocity[0], sp.velocity[1], s.yaw)
            vx, vy = _KP_POS * (sp.position[0] - s.x) + ff[0], _KP_POS * (sp.position[1] - s.y) + ff[1]
            n, lim = math.hypot(vx, vy), self.limits[0]
            if n > lim:
                vx, vy = vx * lim / n, vy * lim / n
            f, l = world_to_heading(vx, vy, s.yaw)
        elif sp.velocity is not None:
            f, l = sp.velocity if sp.frame == "heading" else world_to_heading(sp.velocity[0], sp.velocity[1], s.yaw)
        else:
            hx, hy = self._hold[0], self._hold[1]
            f, l = world_to_heading(_KP_POS * (hx - s.x), _KP_POS * (hy - s.y), s.yaw)
        # Vertical: a zero climb rate holds the altitude it was set at.
        alt, up = None, 0.0
        if sp.altitude_m is not None:
            alt = sp.altitude_m
        elif sp.climb_m_s is not None and abs(sp.climb_m_s) > 1e-3:
            up = sp.climb_m_s
            self._alt_latch = None
        else:
            if self._alt_latch is None:
                self._alt_latch = max(s.z, self.rest_z_m)
            alt = self._alt_latch
        # Yaw.
        if sp.yaw_rate_rad_s is not None:
            rate = sp.yaw_rate_rad_s
        elif sp.yaw_enu is not None:
            rate = _clip(_KP_YAW * wrap_pi(sp.yaw_enu - s.yaw), -self.limits[3], self.limits[3])
        else:
            rate = 0.0
        return ControlCommand(f, l, rate, altitude_m=alt, up_m_s=up)
