"""The commander: arming, the mode and what it refuses, the failsafes, the landed state (SPEC §4).

As PX4's commander, :class:`Commander` decides whether the vehicle is armed, which mode it
is in and which requests it refuses, and keeps home and the landed state (ON_GROUND,
TAKEOFF, IN_AIR, LANDING); its :class:`Failsafe` runs before each tick (the offboard stream
lost, the auto-disarm on the ground). What a mode then flies is the
:class:`~deepflight.autopilot_bridge.navigator.Navigator`'s: a mode the commander accepts
starts with that navigator mode's ``activate``, and the navigator reports back what only
flight decides (the climb is over, touchdown, lift-off).

Every mode change, with its COMMAND_ACK result and STATUSTEXT, is tabled in docs/MODES.md
(one test a row). Wherever PX4 and ArduCopter differ it asks the
:class:`~deepflight.autopilot_bridge.personality.Personality`.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from deepflight.autopilot_bridge import plan as P
from deepflight.autopilot_bridge.mav_enums import (MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING,
                                                   Landed, Result)
from deepflight.autopilot_bridge.topics import MAX_ALT_M, MAX_RANGE_M, TOUCHDOWN_M
from deepflight.link.modes import Mode
from deepflight.sim.vehicle import VehicleState

if TYPE_CHECKING:
    from deepflight.autopilot_bridge.navigator import Navigator
    from deepflight.autopilot_bridge.vehicle import Autopilot

_MIN_TAKEOFF_ALT_M = 0.5
RESTING_MAX_VZ_M_S = 0.2  # disarmed: on the ground when this still


class Commander:
    """Arming and modes of one vehicle; ``ap`` gives the personality, the parameters, the
    clock, the operator messages and the last vehicle state."""

    def __init__(self, ap: Autopilot, nav: Navigator):
        self.ap = ap
        self.nav = nav
        self.armed = False
        self.mode = ap.personality.BOOT_MODE
        self.landed = Landed.ON_GROUND
        self.crashed = False
        self.home = (0.0, 0.0, ap.rest_z_m, 0.0)
        self.failsafe = Failsafe(self)

    # -- refusals -----------------------------------------------------------------------
    def refuse(self, text: str) -> Result:
        """A command the vehicle cannot carry out now, answered as its autopilot answers it
        (the personality's REFUSAL_RESULT and REFUSAL_SEVERITY)."""
        self.ap.say(self.ap.personality.REFUSAL_SEVERITY, text)
        return self.ap.personality.REFUSAL_RESULT

    def refuse_mode(self, name: str) -> Result:
        """DO_SET_MODE to a mode the real autopilot has but this vehicle does not fly (PX4's
        Altitude, Manual, Stabilized, Acro, ...; ArduCopter's ALT_HOLD, POSHOLD, ...)."""
        return self.refuse(self.ap.personality.refuse_mode_text(name))

    # -- arming -------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Result:
        """COMPONENT_ARM_DISARM(1). Refused after a collision, even forced: PX4 runs its
        arming checks for every external arm request, forced or not, and a crashed airframe
        has to be inspected (here: the vehicle restarted). Refused in modes the autopilot
        does not arm in: PX4 Land and Return (mode_req_prevent_arming), ArduCopter LAND, RTL
        and AUTO."""
        if self.armed:
            return Result.ACCEPTED
        pers = self.ap.personality
        if self.crashed:
            return self.refuse(pers.ARM_PREFIX + "crashed, restart the vehicle")
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse(pers.ARM_PREFIX + "not landed")
        if not force and self.mode in (Mode.MISSION, Mode.RTL, Mode.LAND):
            return self.refuse(pers.ARM_PREFIX + pers.ARM_MODE_NOT_ARMABLE)
        self.armed = True
        self.failsafe.armed_at(self.ap.now_s())
        s = self.ap.state
        if s is not None:
            self.home = (s.x, s.y, s.z, s.yaw)
        self.ap.say(MAV_SEVERITY_INFO, "Armed by external command")
        return Result.ACCEPTED

    def disarm(self, force: bool = False, reason: str = "Disarmed by external command") -> Result:
        """COMPONENT_ARM_DISARM(0). In the air only forced (param2 = 21196), as PX4 and
        ArduPilot: the motors stop and the vehicle falls."""
        if not self.armed:
            return Result.ACCEPTED
        if self.landed != Landed.ON_GROUND and not force:
            return self.refuse(self.ap.personality.DISARM_DENIED_FLYING)
        self.armed = False
        self.nav.rtl.cancel()
        if self.mode in self.ap.personality.MODES_LEFT_ON_DISARM:
            self.mode = Mode.HOLD  # PX4 leaves the auto modes that ended in a landing
        if self.landed in (Landed.TAKEOFF, Landed.LANDING):
            self.landed = Landed.IN_AIR
        self.ap.say(MAV_SEVERITY_INFO, reason)
        return Result.ACCEPTED

    def on_collision(self) -> None:
        """The airframe hit something: motors stop, as a crashed aircraft's do."""
        self.crashed = True
        self.nav.rtl.cancel()
        self.armed = False

    # -- modes --------------------------------------------------------------------------
    def takeoff(self, altitude_m: float | None = None) -> Result:
        """Climb to ``altitude_m`` above the ground plane (None: the personality's default).

        PX4: refused disarmed (PX4 1.15 would switch to Takeoff and wait for arming); in the
        air accepted, as PX4's navigator takes it: climb to the takeoff altitude, or, when
        already above it, "Already higher than takeoff altitude" and hold where it is.
        ArduCopter: only armed, on the ground and in GUIDED (``do_user_takeoff_start``)."""
        ap, pers = self.ap, self.ap.personality
        if not self.armed:
            return self.refuse("Takeoff denied: disarmed")
        why = pers.takeoff_refusal(ap)
        if why is not None:
            return self.refuse(why)
        if altitude_m is None:
            altitude_m = pers.default_takeoff_altitude_m(ap.p)
        if altitude_m is None or not math.isfinite(altitude_m) or not _MIN_TAKEOFF_ALT_M <= altitude_m <= MAX_ALT_M:
            return self.refuse(f"Takeoff denied: altitude {altitude_m!r} m outside "
                               f"[{_MIN_TAKEOFF_ALT_M:g}, {MAX_ALT_M:g}]")
        altitude_m = self.nav.takeoff.activate(ap.state, altitude_m, self.landed != Landed.ON_GROUND)
        self.nav.rtl.cancel()
        if pers.TAKEOFF_MODE is not None:
            self.mode = pers.TAKEOFF_MODE
        if self.landed == Landed.ON_GROUND:
            self.failsafe.took_off = True
        self.landed = Landed.TAKEOFF
        ap.say(MAV_SEVERITY_INFO, f"Takeoff to {altitude_m:.1f} m")
        return Result.ACCEPTED

    def land(self, command: bool = False) -> Result:
        """Land where the vehicle is. Always accepted, as PX4 ("always allow to switch into it
        [...] as emergency mode") and ArduCopter do, on the ground too (the mode changes; a
        vehicle in Land does not arm). ``command``: NAV_LAND, which PX4 announces."""
        self.mode = Mode.LAND
        self.nav.rtl.cancel()
        text = self.ap.personality.LAND_COMMAND_TEXT
        if command and text:
            self.ap.say(MAV_SEVERITY_INFO, text)
        if self.landed == Landed.ON_GROUND:
            return Result.ACCEPTED
        s = self.ap.state
        self.nav.land.activate((s.x, s.y, s.z, s.yaw) if s is not None else None)
        self.landed = Landed.LANDING
        return Result.ACCEPTED

    def rtl(self, command: bool = False) -> Result:
        """Return to launch: climb to the return altitude (PX4 RTL_RETURN_ALT, ArduCopter
        RTL_ALT; the current one if higher), fly home, then PX4 descends to RTL_DESCEND_ALT,
        waits RTL_LAND_DELAY and lands, ArduCopter loiters RTL_LOIT_TIME and lands; the mode
        stays RTL throughout and the vehicle disarms on the ground (PX4 after
        COM_DISARM_LAND, ArduCopter at once). On the ground PX4 refuses it (the navigator has
        nowhere to return from); ArduCopter enters RTL and stays put. ``command``:
        NAV_RETURN_TO_LAUNCH, which PX4 announces."""
        pers = self.ap.personality
        if self.landed == Landed.ON_GROUND:
            if pers.RTL_ON_GROUND_REFUSAL:
                return self.refuse(pers.RTL_ON_GROUND_REFUSAL)
            self.mode = Mode.RTL
            self.nav.rtl.cancel()
            return Result.ACCEPTED
        if self.mode is Mode.RTL and self.nav.rtl.phase is not None:
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        self.mode = Mode.RTL
        self.nav.rtl.activate(self.ap.state)
        if command and pers.RTL_COMMAND_TEXT:
            self.ap.say(MAV_SEVERITY_INFO, pers.RTL_COMMAND_TEXT)
        return Result.ACCEPTED

    def set_mode(self, mode: Mode) -> Result:
        """DO_SET_MODE to a mode this vehicle flies; see :meth:`refuse_mode` and
        the personality's ``no_such_mode`` for the others."""
        if mode is self.mode and mode is not Mode.RTL:
            return Result.ACCEPTED
        if mode is Mode.MISSION:
            return self.mission()
        if mode is Mode.OFFBOARD:
            if self.ap.personality.OFFBOARD_NEEDS_STREAM and not self.offboard_live():
                # PX4 answers TEMPORARILY_REJECTED here; SPEC §4 fixes DENIED for this vehicle.
                self.ap.say(MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible")
                return Result.DENIED
            self.mode = Mode.OFFBOARD
            self.nav.rtl.cancel()
            self._end_takeoff_or_landing()
            self.nav.offboard.activate(self.ap.state)
            return Result.ACCEPTED
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.LAND:
            return self.land()
        if mode is Mode.RTL:
            return self.rtl()
        self.nav.rtl.cancel()
        self._end_takeoff_or_landing()
        self.enter_hold(mode)
        return Result.ACCEPTED

    def mission(self, first: int | None = None) -> Result:
        """PX4's AUTO.MISSION, ArduCopter's AUTO (DO_SET_MODE, or MISSION_START from item
        ``first``): fly the stored mission from its current item. Refused without one. Entered
        disarmed on the ground it waits; armed on the ground PX4 climbs to the first item,
        ArduCopter takes off only at a NAV_TAKEOFF item (:class:`~deepflight.autopilot_bridge.navigator.Mission`)."""
        plan = self.ap.plan
        if len(plan.mission) <= self.ap.personality.MISSION_FIRST_ITEM:  # ArduPilot: home alone is no mission
            return self.refuse(self.ap.personality.MISSION_REFUSAL)
        pers = self.ap.personality
        start = max(first if first is not None else plan.current_seq, pers.MISSION_FIRST_ITEM)
        if pers.MISSION_NEEDS_TAKEOFF_TEXT and self.armed and self.landed == Landed.ON_GROUND and \
                plan.mission[start].command != P.M.MAV_CMD_NAV_TAKEOFF:
            self.ap.say(MAV_SEVERITY_CRITICAL, pers.MISSION_NEEDS_TAKEOFF_TEXT)
            return pers.REFUSAL_RESULT
        if first is not None:
            plan.set_current(first)
        if self.mode is Mode.MISSION and first is None:
            return Result.ACCEPTED
        self.nav.rtl.cancel()
        self._end_takeoff_or_landing()
        self.mode = Mode.MISSION
        self.nav.mission.activate(self.ap.state)
        return Result.ACCEPTED

    def fence_breached(self, action: str) -> None:
        """The vehicle left the uploaded fence: the personality's breach action (PX4
        GF_ACTION, ArduCopter FENCE_ACTION), said as a critical message."""
        ap = self.ap
        what = {"warn": "", "hold": ", holding", "rtl": ", returning", "land": ", landing",
                "terminate": ", flight terminated"}[action]
        ap.say(MAV_SEVERITY_CRITICAL, ap.personality.FENCE_BREACH_TEXT + what)
        if action == "hold":
            self.nav.rtl.cancel()
            self._end_takeoff_or_landing()
            self.enter_hold(Mode.HOLD)  # PX4 Hold; ArduCopter's brake, then LOITER
        elif action == "rtl":
            self.rtl()
        elif action == "land":
            self.land()
        elif action == "terminate":
            self.disarm(force=True, reason="Flight terminated: geofence")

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
        ap = self.ap
        if target_xy is not None and math.hypot(target_xy[0] - self.home[0],
                                                target_xy[1] - self.home[1]) > MAX_RANGE_M:
            ap.say(MAV_SEVERITY_WARNING, "Reposition denied: beyond 10 km of home")
            return Result.DENIED
        if altitude_m is not None and not ap.rest_z_m <= altitude_m <= MAX_ALT_M:
            ap.say(MAV_SEVERITY_WARNING,
                   f"Reposition denied: altitude {altitude_m:.1f} m outside [0, {MAX_ALT_M:g}]")
            return Result.DENIED
        guided = ap.personality.GUIDED_MODE
        refused = ap.personality.reposition_refusal(ap, change_mode)
        if refused is not None:
            return refused
        if self.mode is not guided:
            result = self.set_mode(guided)
            if result != Result.ACCEPTED:
                return result
        s = ap.state
        if not self.armed or self.landed == Landed.ON_GROUND or s is None:
            ap.say(MAV_SEVERITY_INFO, "Reposition: not flying, position ignored")
            return Result.ACCEPTED
        self._end_takeoff_or_landing()
        return self.nav.reposition(s, target_xy, altitude_m, yaw_enu, speed_m_s)

    def enter_hold(self, mode: Mode) -> None:
        """``mode`` (Hold, Position, STABILIZE), flown as a hold where braking stops the vehicle."""
        self.mode = mode
        self.nav.loiter.activate()

    def _end_takeoff_or_landing(self) -> None:
        """A mode commanded while climbing or landing ends the climb or the landing, as PX4's
        commander and ArduCopter do (SPEC §4): the vehicle is simply in the air, and the new
        mode flies it from where it is. Without this, the tick's takeoff branch kept climbing
        and then overrode the new mode with Hold (issue 11: MAVSDK's offboard.start() during
        the climb was ACCEPTED, then lost to "Takeoff complete, holding")."""
        if self.landed in (Landed.TAKEOFF, Landed.LANDING):
            self.landed = Landed.IN_AIR

    def offboard_live(self, now: float | None = None) -> bool:
        """Whether a setpoint came within the personality's loss timeout (PX4 COM_OF_LOSS_T)."""
        now = self.ap.now_s() if now is None else now
        return now - self.nav.offboard.last_setpoint_t <= self.ap.personality.setpoint_loss_timeout_s(self.ap.p)

    # -- the landed state, as the navigator finds it ----------------------------------------
    def takeoff_done(self) -> None:
        """The climb reached the takeoff altitude. Hold only if still in Takeoff: a mode
        commanded during the climb stands (set_mode ends the takeoff, so this guards what it
        does not cover)."""
        self.landed = Landed.IN_AIR
        if self.ap.personality.HOLDS_AFTER_TAKEOFF and self.mode is Mode.TAKEOFF:
            self.mode = Mode.HOLD
            self.ap.say(MAV_SEVERITY_INFO, "Takeoff complete, holding")

    def landing(self) -> None:
        """A descent to the ground began (Land, or RTL's end)."""
        self.landed = Landed.LANDING

    def touched_down(self, now: float, text: str | None = None) -> None:
        """On the ground, armed: the auto-disarm delay counts from ``now``."""
        self.landed = Landed.ON_GROUND
        self.failsafe.landed_t = now
        if text:
            self.ap.say(MAV_SEVERITY_INFO, text)

    def lifted_off(self) -> None:
        """An OFFBOARD / GUIDED setpoint climbed off the ground."""
        self.landed = Landed.IN_AIR
        self.failsafe.took_off = True

    # -- home and the start ---------------------------------------------------------------
    def reset_home(self, s: VehicleState) -> None:
        self.home = (s.x, s.y, s.z, s.yaw)

    def spawn_in_flight(self, s: VehicleState, in_command_mode: bool = False) -> None:
        """Begin already airborne at ``s`` (``sitl --in-flight``): armed, in the air, in the
        personality's flying mode (PX4 Hold, ArduCopter GUIDED), home below the vehicle;
        ``in_command_mode``: in OFFBOARD / GUIDED, as just after a companion switched to it
        (the next lockstep episode of a runner that flew the one before)."""
        self.home = (s.x, s.y, self.ap.rest_z_m, s.yaw)
        self.armed, self.landed = True, Landed.IN_AIR
        self.failsafe.armed_at(s.t_s)
        self.failsafe.took_off = True
        self.mode = self.ap.personality.FLYING_MODE
        self.nav.hold = (s.x, s.y, s.z, s.yaw)
        if in_command_mode and self.mode is not Mode.OFFBOARD:
            self.mode = Mode.OFFBOARD  # what set_mode(OFFBOARD) does, without the stream it asks for first
            self.nav.offboard.activate(s)


class Failsafe:
    """What the commander checks each tick before the navigator flies, as PX4's commander
    runs its failsafes and auto-disarm every cycle: the offboard stream lost (PX4 holds), and
    armed but idle on the ground too long (the vehicle disarms itself: PX4 COM_DISARM_LAND /
    COM_DISARM_PRFLT, ArduCopter DISARM_DELAY). Disarmed, it also tells resting from falling."""

    def __init__(self, commander: Commander):
        self.c = commander
        self.armed_t = 0.0
        self.landed_t = 0.0  # the last touchdown
        self.took_off = False  # since arming: the auto-disarm delay then counts from touchdown
        self.inside_fence = True  # the fence's breach acts once, on leaving it

    def _fence(self, s: VehicleState) -> None:
        """The uploaded fence (the personality's ``fence_action``), flying only: the action
        runs once as the vehicle leaves it, and again only after it came back inside."""
        c, ap = self.c, self.c.ap
        fence = ap.plan.fence
        if not fence or not c.armed or c.landed == Landed.ON_GROUND:
            return
        inside = fence.contains(s.x, s.y)
        if not inside and self.inside_fence:
            action = ap.personality.fence_action(ap.p)
            if action is not None:
                c.fence_breached(action)
        self.inside_fence = inside

    def armed_at(self, now: float) -> None:
        self.armed_t = now
        self.took_off = False

    def check(self, s: VehicleState) -> bool:
        """This tick's checks; False: motors off, the navigator does not fly."""
        c, ap, now = self.c, self.c.ap, s.t_s
        if c.mode is Mode.OFFBOARD and ap.personality.OFFBOARD_LOSS_HOLDS and not c.offboard_live(now):
            ap.say(MAV_SEVERITY_WARNING, "Failsafe: no offboard setpoints, holding")
            c.enter_hold(Mode.HOLD)
        self._fence(s)
        if not c.armed:
            resting = s.z < ap.rest_z_m + TOUCHDOWN_M and abs(s.vz) < RESTING_MAX_VZ_M_S
            c.landed = Landed.ON_GROUND if resting else Landed.IN_AIR
            return False
        if c.landed == Landed.ON_GROUND:
            since = now - (self.landed_t if self.took_off else self.armed_t)
            delay = ap.personality.auto_disarm_delay_s(ap.p, self.took_off, c.mode)
            if delay >= 0 and since > delay:
                c.disarm(reason="Disarmed by auto disarm on land" if self.took_off else
                         "Disarmed by auto preflight disarming")
                return False
        return True
