"""The simulated autopilot: arming, takeoff, landing, modes and offboard rules (SPEC §4).

A state machine of its own, in the simulator's frames (ENU world, FLU body) and simulated
time; it knows nothing of the MAVLink wire (``protocol/`` decodes into it and encodes
out of it). Each physics tick :meth:`Autopilot.update` turns the current mode, setpoint
and vehicle state into the :class:`~deepflight.sim.vehicle.ControlCommand` the quadrotor's
velocity / yaw-rate controller tracks, or into "motors off".

Landed states: ON_GROUND (disarmed, or armed and idle), TAKEOFF (climbing to the takeoff
altitude), IN_AIR, LANDING. Altitudes are of the body centre above the ground plane, so a
vehicle resting on the ground reads half its box height.

Every mode change, with its COMMAND_ACK result and STATUSTEXT, is tabled in docs/MODES.md
(one test a row). Two personalities share the machine; wherever they differ it asks its
:class:`~deepflight.autopilot_bridge.personality.Personality` (``personality/px4.py``,
``personality/arducopter.py``), which owns its modes, refusals, timeouts and transition table.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from deepflight.link.frames import heading_to_world, world_to_heading, wrap_pi
from deepflight.autopilot_bridge.mav_enums import (MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING,
                                                   Landed, Result)
from deepflight.autopilot_bridge.params import ParamStore
from deepflight.autopilot_bridge.topics import MAX_ALT_M, MAX_RANGE_M, TOUCHDOWN_M, Setpoint, Status
from deepflight.link.modes import Mode
from deepflight.sim.vehicle import ControlCommand, VehicleState

if TYPE_CHECKING:
    from deepflight.autopilot_bridge.personality import Personality

FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2 that forces (dis)arming


# Guidance gains of the position-holding outer loops (the inner loops are the sim's).
_KP_POS = 1.0  # 1/s
_HOLD_SPEED_M_S = 2.0
_SETTLE_S = 0.28  # Hold's approach: 1/|slow root| of s² + kp_vel s + kp_vel·_KP_POS (kp_vel 5/s)
_KP_YAW = 1.5  # 1/s
_HOLD_YAW_RATE = 1.0  # rad/s
_KP_ALT = 2.0  # 1/s
_LIFTOFF_M = 0.15  # above resting height: airborne
_MIN_TAKEOFF_ALT_M = 0.5
TAKEOFF_DONE_TOLERANCE_M = 0.05  # the climb is over this close below the takeoff altitude
RESTING_MAX_VZ_M_S = 0.2  # disarmed: on the ground when this still
TOUCHDOWN_MAX_VZ_M_S = 0.15  # landing: touched down when this still ...
TOUCHDOWN_TIME_S = 0.3  # ... for this long
RTL_ALT_TOLERANCE_M = 0.1  # RTL's climb and descent are done this close
RTL_HOME_RADIUS_M = 0.3  # RTL is over home this close
CLIMBING_M_S = 0.05  # a setpoint climbing faster than this lifts off
ZERO_CLIMB_M_S = 1e-3  # a slower climb setpoint holds the altitude
MIN_REPOSITION_SPEED_M_S = 0.1


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class Autopilot:
    """The autopilot of one simulated vehicle."""

    def __init__(self, personality: Personality, rest_z_m: float = 0.125, notify=None, clock=None,
                 brake_m_s2: float = 4.0):
        """``personality``: PX4 or ArduCopter (``personality.personality_for``);
        ``notify(severity, text)`` receives operator messages (MAV_SEVERITY numbers);
        ``clock`` has ``now_s()`` (simulated time); ``brake_m_s2``: the airframe's horizontal
        acceleration limit (the sim's ``VehicleConfig.max_accel_m_s2``), for Hold's stop point."""
        self.personality = personality
        self.brake_m_s2 = brake_m_s2
        self.params = ParamStore(personality.PARAMS, bytewise_ints=personality.BYTEWISE_INTS)
        self.rest_z_m = rest_z_m
        self._notify = notify or (lambda severity, text: None)
        self._clock = clock
        self.armed = False
        self.mode = personality.BOOT_MODE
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
        """The personality's :class:`~deepflight.autopilot_bridge.personality.Limits` (m/s, rad/s)."""
        return self.personality.limits(self.p)

    def offboard_live(self, now: float | None = None) -> bool:
        now = self._now() if now is None else now
        return now - self._last_setpoint_t <= self._loss_timeout()

    def _loss_timeout(self) -> float:
        return self.personality.setpoint_loss_timeout_s(self.p)

    def status(self) -> Status:
        return Status(self.armed, self.mode, self.landed, self.home, self.setpoint, self.offboard_live(),
                      self.crashed)

    def _enter_hold(self, mode: Mode = Mode.HOLD) -> None:
        """Hold where braking brings the vehicle to rest, as PX4's navigator (Loiter: the
        current position "with braking") and ArduCopter's Loiter do: never back against its
        motion. The stop point is the braking distance at the airframe's acceleration limit,
        v²/2a, plus the travel the position loop needs to settle without overshoot (the slow
        root of its cascade with the velocity loop: 0.28 s at these gains)."""
        s = self._state
        self.mode = mode
        self._hold_speed = _HOLD_SPEED_M_S
        if s is not None:
            airborne = self.landed in (Landed.IN_AIR, Landed.TAKEOFF)
            z = max(s.z, self.rest_z_m) if airborne else s.z
            x, y = s.x, s.y
            v = math.hypot(s.vx, s.vy)
            if self.landed == Landed.IN_AIR and v > 0.05:
                ahead = v / (2.0 * self.brake_m_s2) + _SETTLE_S
                x, y = x + s.vx * ahead, y + s.vy * ahead
            self._hold = (x, y, z, s.yaw)

    def reset_home(self, s: VehicleState) -> None:
        self._state = s
        self.home = (s.x, s.y, s.z, s.yaw)

    def spawn_in_flight(self, s: VehicleState) -> None:
        """Begin already airborne at ``s`` (``sitl --in-flight``): armed, in the air, in the
        personality's flying mode (PX4 Hold, ArduCopter GUIDED), home below the vehicle."""
        self._state = s
        self.home = (s.x, s.y, self.rest_z_m, s.yaw)
        self.armed, self.landed, self._took_off = True, Landed.IN_AIR, True
        self._armed_t = s.t_s
        self.mode = self.personality.FLYING_MODE
        self._hold = (s.x, s.y, s.z, s.yaw)

    # -- refusals -----------------------------------------------------------------------
    def refuse(self, text: str) -> Result:
        """A command the vehicle cannot carry out now, answered as its autopilot answers it
        (the personality's REFUSAL_RESULT and REFUSAL_SEVERITY)."""
        self.say(self.personality.REFUSAL_SEVERITY, text)
        return self.personality.REFUSAL_RESULT

    def refuse_mode(self, name: str) -> Result:
        """DO_SET_MODE to a mode the real autopilot has but this vehicle does not fly (PX4's
        Altitude, Manual, Stabilized, Acro, ...; ArduCopter's ALT_HOLD, POSHOLD, ...)."""
        return self.refuse(self.personality.refuse_mode_text(name))

    # -- commands -----------------------------------------------------------------------
    def arm(self, force: bool = False) -> Result:
        """COMPONENT_ARM_DISARM(1). Refused after a collision, even forced: PX4 runs its
        arming checks for every external arm request, forced or not, and a crashed airframe
        has to be inspected (here: the vehicle restarted). Refused in modes the autopilot
        does not arm in: PX4 Land and Return (mode_req_prevent_arming), ArduCopter LAND, RTL
        and AUTO."""
        if self.armed:
            return Result.ACCEPTED
        prefix = self.personality.ARM_PREFIX
        if self.crashed:
            return self.refuse(prefix + "crashed, restart the vehicle")
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse(prefix + "not landed")
        if not force and self.mode in (Mode.MISSION, Mode.RTL, Mode.LAND):
            return self.refuse(prefix + self.personality.ARM_MODE_NOT_ARMABLE)
        self.armed = True
        self._armed_t = self._now()
        self._took_off = False
        if self._state is not None:
            self.home = (self._state.x, self._state.y, self._state.z, self._state.yaw)
        self.say(MAV_SEVERITY_INFO, "Armed by external command")
        return Result.ACCEPTED

    def disarm(self, force: bool = False, reason: str = "Disarmed by external command") -> Result:
        """COMPONENT_ARM_DISARM(0). In the air only forced (param2 = 21196), as PX4 and
        ArduPilot: the motors stop and the vehicle falls."""
        if not self.armed:
            return Result.ACCEPTED
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse(self.personality.DISARM_DENIED_FLYING)
        self.armed = False
        self._takeoff_z = None
        self._rtl_phase = None
        if self.mode in self.personality.MODES_LEFT_ON_DISARM:
            self.mode = Mode.HOLD  # PX4 leaves the auto modes that ended in a landing
        if self.landed in (Landed.TAKEOFF, Landed.LANDING):
            self.landed = Landed.IN_AIR
        self.say(MAV_SEVERITY_INFO, reason)
        return Result.ACCEPTED

    def takeoff(self, altitude_m: float | None = None) -> Result:
        """Climb to ``altitude_m`` above the ground plane (None: the personality's default).

        PX4: refused disarmed (PX4 1.15 would switch to Takeoff and wait for arming); in the
        air accepted, as PX4's navigator takes it: climb to the takeoff altitude, or, when
        already above it, "Already higher than takeoff altitude" and hold where it is.
        ArduCopter: only armed, on the ground and in GUIDED (``do_user_takeoff_start``)."""
        if not self.armed:
            return self.refuse("Takeoff denied: disarmed")
        why = self.personality.takeoff_refusal(self)
        if why is not None:
            return self.refuse(why)
        if altitude_m is None:
            altitude_m = self.personality.default_takeoff_altitude_m(self.p)
        if altitude_m is None or not math.isfinite(altitude_m) or not _MIN_TAKEOFF_ALT_M <= altitude_m <= MAX_ALT_M:
            return self.refuse(f"Takeoff denied: altitude {altitude_m!r} m outside "
                               f"[{_MIN_TAKEOFF_ALT_M:g}, {MAX_ALT_M:g}]")
        s = self._state
        if self.landed != Landed.ON_GROUND and s is not None and s.z >= altitude_m:
            self.say(MAV_SEVERITY_INFO, "Already higher than takeoff altitude")
            altitude_m = float(s.z)
        self._takeoff_z = float(altitude_m)
        self._rtl_phase = None
        if self.personality.TAKEOFF_MODE is not None:
            self.mode = self.personality.TAKEOFF_MODE
        self._hold = (s.x, s.y, self._takeoff_z, s.yaw) if s is not None else None
        self._hold_speed = _HOLD_SPEED_M_S
        if self.landed == Landed.ON_GROUND:
            self._took_off = True
        self.landed = Landed.TAKEOFF
        self.say(MAV_SEVERITY_INFO, f"Takeoff to {altitude_m:.1f} m")
        return Result.ACCEPTED

    def land(self, command: bool = False) -> Result:
        """Land where the vehicle is. Always accepted, as PX4 ("always allow to switch into it
        [...] as emergency mode") and ArduCopter do, on the ground too (the mode changes; a
        vehicle in Land does not arm). ``command``: NAV_LAND, which PX4 announces."""
        self.mode = Mode.LAND
        self._takeoff_z = None
        self._rtl_phase = None
        if command and self.personality.LAND_COMMAND_TEXT:
            self.say(MAV_SEVERITY_INFO, self.personality.LAND_COMMAND_TEXT)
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
            if self.personality.RTL_ON_GROUND_REFUSAL:
                return self.refuse(self.personality.RTL_ON_GROUND_REFUSAL)
            self.mode = Mode.RTL
            self._rtl_phase = None
            return Result.ACCEPTED
        if self.mode is Mode.RTL and self._rtl_phase is not None:
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        s = self._state
        self.mode = Mode.RTL
        self._rtl_alt = _clip(self._return_altitude(s), self.rest_z_m, MAX_ALT_M)
        self._rtl_phase = "climb"
        self._rtl_wait_since = None
        if s is not None:
            self._hold = (s.x, s.y, self._rtl_alt, s.yaw)
        if command and self.personality.RTL_COMMAND_TEXT:
            self.say(MAV_SEVERITY_INFO, self.personality.RTL_COMMAND_TEXT)
        return Result.ACCEPTED

    def _return_altitude(self, s) -> float:
        """RTL's return altitude above the ground plane (home), cone included: near home
        neither autopilot climbs all the way (the personality's ``return_altitude_m``)."""
        if s is None:
            return self.personality.return_altitude_m(self.p, None, None)
        return self.personality.return_altitude_m(self.p, math.hypot(s.x - self.home[0], s.y - self.home[1]), s.z)

    def set_mode(self, mode: Mode) -> Result:
        """DO_SET_MODE to a mode this vehicle flies; see :meth:`refuse_mode` and
        the personality's ``no_such_mode`` for the others."""
        if mode is self.mode and mode is not Mode.RTL:
            return Result.ACCEPTED
        if mode is Mode.MISSION:
            return self.refuse(self.personality.MISSION_REFUSAL)
        if mode is Mode.OFFBOARD:
            if self.personality.OFFBOARD_NEEDS_STREAM and not self.offboard_live():
                # PX4 answers TEMPORARILY_REJECTED here; SPEC §4 fixes DENIED for this vehicle.
                self.say(MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible")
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
                                                target_xy[1] - self.home[1]) > MAX_RANGE_M:
            self.say(MAV_SEVERITY_WARNING, "Reposition denied: beyond 10 km of home")
            return Result.DENIED
        if altitude_m is not None and not self.rest_z_m <= altitude_m <= MAX_ALT_M:
            self.say(MAV_SEVERITY_WARNING,
                     f"Reposition denied: altitude {altitude_m:.1f} m outside [0, {MAX_ALT_M:g}]")
            return Result.DENIED
        guided = self.personality.GUIDED_MODE
        refused = self.personality.reposition_refusal(self, change_mode)
        if refused is not None:
            return refused
        if self.mode is not guided:
            result = self.set_mode(guided)
            if result != Result.ACCEPTED:
                return result
        s = self._state
        if not self.armed or self.landed == Landed.ON_GROUND or s is None:
            self.say(MAV_SEVERITY_INFO, "Reposition: not flying, position ignored")
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        x, y = target_xy if target_xy is not None else (s.x, s.y)
        z = altitude_m if altitude_m is not None else max(s.z, self.rest_z_m)
        yaw = yaw_enu if yaw_enu is not None else s.yaw
        xy_max = self.limits.xy_m_s
        speed = _clip(speed_m_s, MIN_REPOSITION_SPEED_M_S, xy_max) if speed_m_s is not None else xy_max
        return self.personality.fly_reposition(self, (x, y, z, yaw), speed)

    def hold_at(self, point: tuple, speed_m_s: float) -> None:
        """Fly to ``point`` (x, y, z, yaw ENU) at up to ``speed_m_s`` and hold there (Hold-like modes)."""
        self._hold = point
        self._hold_speed = speed_m_s

    def position_target(self, point: tuple) -> Result:
        """A world position target (x, y, z, yaw ENU) as a setpoint (GUIDED)."""
        x, y, z, yaw = point
        return Result.ACCEPTED if self.on_setpoint(Setpoint(self._now(), "world", None, (x, y), None, z, yaw)) \
            else Result.DENIED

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
            self.say(MAV_SEVERITY_WARNING, "Setpoint rejected: non-finite field", kind="sp_nan")
            return False
        if sp.velocity is None and sp.position is None and sp.climb_m_s is None and sp.altitude_m is None \
                and sp.yaw_rate_rad_s is None and sp.yaw_enu is None:
            self.say(MAV_SEVERITY_WARNING, "Setpoint rejected: nothing this vehicle can track", kind="sp_empty")
            return False
        if sp.position is not None and math.hypot(sp.position[0] - self.home[0],
                                                  sp.position[1] - self.home[1]) > MAX_RANGE_M:
            self.say(MAV_SEVERITY_WARNING, "Setpoint rejected: position beyond 10 km of home", kind="sp_range")
            return False
        lim = self.limits
        xy_max, up_max, dn_max, yaw_max = lim.xy_m_s, lim.up_m_s, lim.down_m_s, lim.yaw_rate_rad_s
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
        if alt is not None and not self.rest_z_m <= alt <= MAX_ALT_M:
            clamped.append(f"altitude {alt:.1f} m")
            alt = _clip(alt, self.rest_z_m, MAX_ALT_M)
        rate = sp.yaw_rate_rad_s
        if rate is not None and abs(rate) > yaw_max:
            clamped.append(f"yaw rate {math.degrees(rate):.0f} deg/s")
            rate = _clip(rate, -yaw_max, yaw_max)
        if clamped:
            self.say(MAV_SEVERITY_WARNING, "Setpoint clamped to limits: " + ", ".join(clamped), kind="sp_clamp",
                     every_s=5.0)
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
        if self.mode is Mode.OFFBOARD and self.personality.OFFBOARD_LOSS_HOLDS and not self.offboard_live(now):
            self.say(MAV_SEVERITY_WARNING, "Failsafe: no offboard setpoints, holding")
            self._enter_hold(Mode.HOLD)
        if not self.armed:
            self.landed = Landed.ON_GROUND if (s.z < self.rest_z_m + TOUCHDOWN_M and abs(s.vz) < RESTING_MAX_VZ_M_S) \
                else Landed.IN_AIR
            return None
        if self.landed == Landed.ON_GROUND:
            since = now - (self._landed_t if self._took_off else self._armed_t)
            delay = self.personality.auto_disarm_delay_s(self.p, self._took_off, self.mode)
            if delay >= 0 and since > delay:
                self.disarm(reason="Disarmed by auto disarm on land" if self._took_off else
                            "Disarmed by auto preflight disarming")
                return None
        if self.landed == Landed.TAKEOFF:
            hx, hy, hz, hyaw = self._hold
            if s.z >= hz - TAKEOFF_DONE_TOLERANCE_M:
                self.landed = Landed.IN_AIR
                self._takeoff_z = None
                # Hold only if still in Takeoff: a mode commanded during the climb stands
                # (set_mode ends the takeoff, so this guards what it does not cover).
                if self.personality.HOLDS_AFTER_TAKEOFF and self.mode is Mode.TAKEOFF:
                    self.mode = Mode.HOLD
                    self.say(MAV_SEVERITY_INFO, "Takeoff complete, holding")
                self._hold = (hx, hy, hz, hyaw)
            else:
                tko = self.personality.takeoff_climb_m_s(self.p)
                return self._goto(s, hx, hy, hyaw, up=_clip(_KP_ALT * (hz - s.z), -tko, tko))
        if self.landed == Landed.LANDING or (self.mode is Mode.LAND and self.landed == Landed.IN_AIR):
            self.landed = Landed.LANDING
            if s.z < self.rest_z_m + TOUCHDOWN_M and abs(s.vz) < TOUCHDOWN_MAX_VZ_M_S:
                self._touchdown_since = now if self._touchdown_since is None else self._touchdown_since
                if now - self._touchdown_since > TOUCHDOWN_TIME_S:
                    self.landed = Landed.ON_GROUND
                    self._landed_t = now
                    self.say(MAV_SEVERITY_INFO, "Landing detected")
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
        xy_max = self.limits.xy_m_s
        if self._rtl_phase == "climb":
            x, y, z, yaw = self._hold
            if s.z < self._rtl_alt - RTL_ALT_TOLERANCE_M:
                return self._goto(s, x, y, yaw, alt=self._rtl_alt)
            self._rtl_phase = "return"
        if self._rtl_phase == "return":
            if math.hypot(hx - s.x, hy - s.y) > RTL_HOME_RADIUS_M:
                return self._goto(s, hx, hy, s.yaw, alt=self._rtl_alt, speed=xy_max)
            self._rtl_phase = "descend"
            self._hold = (hx, hy, self._rtl_alt, s.yaw)
        _, _, _, yaw = self._hold
        if self._rtl_phase == "descend":
            # PX4 descends to RTL_DESCEND_ALT above home; ArduCopter loiters at its return altitude.
            target = self.personality.rtl_hover_altitude_m(self.p, self._rtl_alt, self.rest_z_m)
            if abs(s.z - target) > RTL_ALT_TOLERANCE_M:
                return self._goto(s, hx, hy, yaw, alt=target)
            self._rtl_phase = "wait"
            self._rtl_wait_since = now
            self._hold = (hx, hy, target, yaw)
        wait = self.personality.rtl_wait_s(self.p)
        if wait < 0 or now - self._rtl_wait_since < wait:  # PX4: RTL_LAND_DELAY < 0 loiters for good
            return self._goto(s, hx, hy, yaw, alt=self._hold[2])
        self._rtl_phase = None
        self.landed = Landed.LANDING
        self._touchdown_since = None
        self._hold = (hx, hy, s.z, yaw)
        return self._goto(s, hx, hy, yaw, up=-self._land_speed())

    def _land_speed(self) -> float:
        return self.personality.land_speed_m_s(self.p)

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
        if self.personality.GUIDED_STOPS_WITHOUT_VELOCITY and \
                (sp is None or now - self._last_velocity_t > self.p("GUID_TIMEOUT")) \
                and (sp is None or sp.position is None):
            # GUID_TIMEOUT: stop and hold where the vehicle is.
            if sp is not None:
                self.say(MAV_SEVERITY_WARNING, "Guided: no velocity command, stopping")
                self.setpoint = None
                self._hold = (s.x, s.y, max(s.z, self.rest_z_m), s.yaw)
            if self.landed == Landed.ON_GROUND:
                return None
            hx, hy, hz, hyaw = self._hold if self._hold else (s.x, s.y, s.z, s.yaw)
            return self._goto(s, hx, hy, hyaw, alt=hz)
        climbing = sp is not None and ((sp.climb_m_s or 0.0) > CLIMBING_M_S or
                                       (sp.altitude_m is not None and sp.altitude_m > airborne_z))
        if self.landed == Landed.ON_GROUND:
            if not climbing:
                return None
            self.landed = Landed.IN_AIR
            self._took_off = True
        elif s.z < self.rest_z_m + TOUCHDOWN_M and not climbing and sp is not None and \
                (sp.climb_m_s or 0.0) < 0 and abs(s.vz) < TOUCHDOWN_MAX_VZ_M_S:
            self.landed = Landed.ON_GROUND
            self._landed_t = now
            return None
        # Horizontal.
        if sp.position is not None:
            ff = (0.0, 0.0)
            if sp.velocity is not None:
                ff = sp.velocity if sp.frame == "world" else heading_to_world(sp.velocity[0], sp.velocity[1], s.yaw)
            vx, vy = _KP_POS * (sp.position[0] - s.x) + ff[0], _KP_POS * (sp.position[1] - s.y) + ff[1]
            n, lim = math.hypot(vx, vy), self.limits.xy_m_s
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
        elif sp.climb_m_s is not None and abs(sp.climb_m_s) > ZERO_CLIMB_M_S:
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
            yaw_max = self.limits.yaw_rate_rad_s
            rate = _clip(_KP_YAW * wrap_pi(sp.yaw_enu - s.yaw), -yaw_max, yaw_max)
        else:
            rate = 0.0
        return ControlCommand(f, l, rate, altitude_m=alt, up_m_s=up)
