"""The navigator: what each mode flies, one tick at a time (SPEC §4).

PX4's navigator runs one ``NavigatorMode`` at a time (takeoff, loiter, land, RTL, mission),
each with ``on_activation`` (where it starts from) and ``on_active`` (one cycle). Here each
mode is a small class with :meth:`~NavMode.activate` and :meth:`~NavMode.fly`, and
:meth:`Navigator.active` picks the one that flies now from the commander's mode and landed
state: a climb is flown as Takeoff and a descent as Land whatever the mode, because
ArduCopter climbs inside GUIDED, RTL lands without leaving Return and a mission's takeoff
and landing items stay in the mission mode.

What a mode decides about the landed state (the climb is over, touchdown, lift-off) it
reports to the :class:`~deepflight.autopilot_bridge.commander.Commander`, which owns that
state; the navigator never arms, refuses or changes the mode.

The modes share one point, :attr:`Navigator.hold` (x, y, z, yaw ENU), as PX4's modes share
``position_setpoint_triplet.current``: where Hold holds, the column Takeoff climbs and Land
descends, the leg RTL flies now. Every mode ends in :meth:`Navigator.goto` or in the OFFBOARD
setpoint, a :class:`~deepflight.sim.vehicle.ControlCommand` for the quadrotor's velocity /
yaw-rate controller; None is "motors off" (on the ground).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from deepflight.autopilot_bridge import plan as P
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING, Landed, Result
from deepflight.autopilot_bridge.topics import MAX_ALT_M, MAX_RANGE_M, TOUCHDOWN_M, Setpoint
from deepflight.link.frames import heading_to_world, world_to_heading, wrap_pi
from deepflight.link.modes import Mode
from deepflight.sim.vehicle import ControlCommand, VehicleState

if TYPE_CHECKING:
    from deepflight.autopilot_bridge.vehicle import Autopilot

# Guidance gains of the position-holding outer loops (the inner loops are the sim's).
_KP_POS = 1.0  # 1/s
_HOLD_SPEED_M_S = 2.0
_SETTLE_S = 0.28  # Hold's approach: 1/|slow root| of s² + kp_vel s + kp_vel·_KP_POS (kp_vel 5/s)
_KP_YAW = 1.5  # 1/s
_HOLD_YAW_RATE = 1.0  # rad/s
_KP_ALT = 2.0  # 1/s
_LIFTOFF_M = 0.15  # above resting height: airborne
TAKEOFF_DONE_TOLERANCE_M = 0.05  # the climb is over this close below the takeoff altitude
TOUCHDOWN_MAX_VZ_M_S = 0.15  # landing: touched down when this still ...
TOUCHDOWN_TIME_S = 0.3  # ... for this long
RTL_ALT_TOLERANCE_M = 0.1  # RTL's climb and descent are done this close
RTL_HOME_RADIUS_M = 0.3  # RTL is over home this close
CLIMBING_M_S = 0.05  # a setpoint climbing faster than this lifts off
ZERO_CLIMB_M_S = 1e-3  # a slower climb setpoint holds the altitude
MIN_REPOSITION_SPEED_M_S = 0.1


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class Navigator:
    """The modes of one vehicle and the point they share."""

    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.hold = None  # (x, y, z, yaw) the current point (see the module's docstring)
        self.hold_speed = _HOLD_SPEED_M_S  # how fast Hold flies to it (DO_REPOSITION sets it)
        self.takeoff = Takeoff(self)
        self.loiter = Loiter(self)
        self.land = Land(self)
        self.rtl = Rtl(self)
        self.offboard = Offboard(self)
        self.mission = Mission(self)

    def active(self) -> NavMode:
        """The mode that flies now (a climb is Takeoff's: see :class:`Takeoff`)."""
        c = self.ap.commander
        if c.landed == Landed.TAKEOFF:
            return self.takeoff
        if c.landed == Landed.LANDING or (c.mode is Mode.LAND and c.landed == Landed.IN_AIR):
            return self.land
        if c.mode is Mode.RTL and self.rtl.phase is not None:
            return self.rtl
        if c.mode is Mode.OFFBOARD:
            return self.offboard
        if c.mode is Mode.MISSION:
            return self.mission
        return self.loiter  # HOLD, POSCTL, STABILIZE (no sticks), and RTL once it has landed

    def fly(self, s: VehicleState):
        """One tick of the active mode, the commander's checks passed: the ControlCommand, or None."""
        return self.active().fly(s)

    def hold_at(self, point: tuple, speed_m_s: float) -> None:
        """Fly to ``point`` (x, y, z, yaw ENU) at up to ``speed_m_s`` and hold there (Hold-like modes)."""
        self.hold = point
        self.hold_speed = speed_m_s

    def reposition(self, s: VehicleState, target_xy, altitude_m, yaw_enu, speed_m_s) -> Result:
        """DO_REPOSITION's point, the commander's checks passed: None fields keep the current
        position, altitude (never below resting) and heading, no speed is the limit. PX4 holds
        at it, ArduCopter takes it as a GUIDED position target (the personality's ``fly_reposition``)."""
        ap = self.ap
        x, y = target_xy if target_xy is not None else (s.x, s.y)
        z = altitude_m if altitude_m is not None else max(s.z, ap.rest_z_m)
        yaw = yaw_enu if yaw_enu is not None else s.yaw
        xy_max = ap.limits.xy_m_s
        speed = _clip(speed_m_s, MIN_REPOSITION_SPEED_M_S, xy_max) if speed_m_s is not None else xy_max
        return ap.personality.fly_reposition(ap, (x, y, z, yaw), speed)

    def goto(self, s: VehicleState, x: float, y: float, yaw: float, alt=None, up=0.0, speed=_HOLD_SPEED_M_S,
             ff=(0.0, 0.0)) -> ControlCommand:
        """Fly towards (x, y) at up to ``speed``, turning to ``yaw``; hold ``alt`` (None: climb at ``up``)."""
        vx, vy = _KP_POS * (x - s.x) + ff[0], _KP_POS * (y - s.y) + ff[1]
        n = math.hypot(vx, vy)
        if n > speed:
            vx, vy = vx * speed / n, vy * speed / n
        f, l = world_to_heading(vx, vy, s.yaw)
        rate = _clip(_KP_YAW * wrap_pi(yaw - s.yaw), -_HOLD_YAW_RATE, _HOLD_YAW_RATE)
        return ControlCommand(f, l, rate, altitude_m=alt, up_m_s=up)


class NavMode:
    """One mode of the navigator, PX4's ``NavigatorMode``: ``activate`` (its arguments are the
    mode's own: where it starts from) and :meth:`fly`."""

    def __init__(self, nav: Navigator):
        self.nav = nav
        self.ap = nav.ap

    def fly(self, s: VehicleState):
        """One tick: the ControlCommand, or None for motors off."""
        raise NotImplementedError


class Takeoff(NavMode):
    """The climb to the takeoff altitude over where the command found the vehicle."""

    def activate(self, s: VehicleState | None, altitude_m: float, in_air: bool) -> float:
        """Climb to ``altitude_m``; returns the altitude it climbs to. In the air and already
        above it, PX4's navigator says so and holds where it is."""
        if in_air and s is not None and s.z >= altitude_m:
            self.ap.say(MAV_SEVERITY_INFO, "Already higher than takeoff altitude")
            altitude_m = s.z
        altitude_m = float(altitude_m)
        self.nav.hold = (s.x, s.y, altitude_m, s.yaw) if s is not None else None
        self.nav.hold_speed = _HOLD_SPEED_M_S
        return altitude_m

    def fly(self, s: VehicleState):
        hx, hy, hz, hyaw = self.nav.hold
        if s.z >= hz - TAKEOFF_DONE_TOLERANCE_M:
            # In the air: the mode that follows (Hold, or the one commanded) flies this same tick.
            self.ap.commander.takeoff_done()
            return self.nav.fly(s)
        tko = self.ap.personality.takeoff_climb_m_s(self.ap.p)
        return self.nav.goto(s, hx, hy, hyaw, up=_clip(_KP_ALT * (hz - s.z), -tko, tko))


class Loiter(NavMode):
    """Hold (PX4's AUTO.LOITER, ArduCopter's LOITER), and Position / STABILIZE without sticks."""

    def activate(self) -> None:
        """Hold where braking brings the vehicle to rest, as PX4's navigator (Loiter: the
        current position "with braking") and ArduCopter's Loiter do: never back against its
        motion. The stop point is the braking distance at the airframe's acceleration limit,
        v²/2a, plus the travel the position loop needs to settle without overshoot (the slow
        root of its cascade with the velocity loop: 0.28 s at these gains)."""
        ap, s = self.ap, self.ap.state
        self.nav.hold_speed = _HOLD_SPEED_M_S
        if s is not None:
            landed = ap.commander.landed
            airborne = landed in (Landed.IN_AIR, Landed.TAKEOFF)
            z = max(s.z, ap.rest_z_m) if airborne else s.z
            x, y = s.x, s.y
            v = math.hypot(s.vx, s.vy)
            if landed == Landed.IN_AIR and v > 0.05:
                ahead = v / (2.0 * ap.brake_m_s2) + _SETTLE_S
                x, y = x + s.vx * ahead, y + s.vy * ahead
            self.nav.hold = (x, y, z, s.yaw)

    def fly(self, s: VehicleState):
        if self.ap.commander.landed == Landed.ON_GROUND:
            return None
        if self.nav.hold is None:
            self.activate()
        hx, hy, hz, hyaw = self.nav.hold
        return self.nav.goto(s, hx, hy, hyaw, alt=hz, speed=self.nav.hold_speed)


class Land(NavMode):
    """The descent at the personality's landing speed, and touchdown: near the ground and
    still for TOUCHDOWN_TIME_S."""

    def __init__(self, nav: Navigator):
        super().__init__(nav)
        self.touchdown_since = None

    def activate(self, point: tuple | None) -> None:
        """Descend over ``point`` (None: the current one)."""
        if point is not None:
            self.nav.hold = point
        self.touchdown_since = None

    def fly(self, s: VehicleState):
        ap, now = self.ap, s.t_s
        ap.commander.landing()
        if s.z < ap.rest_z_m + TOUCHDOWN_M and abs(s.vz) < TOUCHDOWN_MAX_VZ_M_S:
            self.touchdown_since = now if self.touchdown_since is None else self.touchdown_since
            if now - self.touchdown_since > TOUCHDOWN_TIME_S:
                ap.commander.touched_down(now, "Landing detected")
                return None
        else:
            self.touchdown_since = None
        return self.descend(s)

    def descend(self, s: VehicleState) -> ControlCommand:
        hx, hy, _, hyaw = self.nav.hold
        return self.nav.goto(s, hx, hy, hyaw, up=-self.ap.personality.land_speed_m_s(self.ap.p))


class Rtl(NavMode):
    """Return to launch: climb, return, then (PX4) descend or (ArduCopter) loiter over home,
    wait, and land, still in RTL (the landing itself is :class:`Land`'s)."""

    def __init__(self, nav: Navigator):
        super().__init__(nav)
        self.phase = None  # "climb", "return", "descend", "wait" (then Land), or None: not returning
        self.alt = None  # the return altitude
        self.wait_since = None

    def activate(self, s: VehicleState | None) -> None:
        ap = self.ap
        self.alt = _clip(self._return_altitude(s), ap.rest_z_m, MAX_ALT_M)
        self.phase = "climb"
        self.wait_since = None
        if s is not None:
            self.nav.hold = (s.x, s.y, self.alt, s.yaw)

    def cancel(self) -> None:
        """Another mode, a disarm or a crash ends the return."""
        self.phase = None

    def _return_altitude(self, s) -> float:
        """RTL's return altitude above the ground plane (home), cone included: near home
        neither autopilot climbs all the way (the personality's ``return_altitude_m``)."""
        ap = self.ap
        if s is None:
            return ap.personality.return_altitude_m(ap.p, None, None)
        return ap.personality.return_altitude_m(ap.p, math.hypot(s.x - ap.home[0], s.y - ap.home[1]), s.z)

    def fly(self, s: VehicleState):
        ap, nav, now = self.ap, self.nav, s.t_s
        hx, hy = ap.home[0], ap.home[1]
        if self.phase == "climb":
            x, y, z, yaw = nav.hold
            if s.z < self.alt - RTL_ALT_TOLERANCE_M:
                return nav.goto(s, x, y, yaw, alt=self.alt)
            self.phase = "return"
        if self.phase == "return":
            if math.hypot(hx - s.x, hy - s.y) > RTL_HOME_RADIUS_M:
                return nav.goto(s, hx, hy, s.yaw, alt=self.alt, speed=ap.limits.xy_m_s)
            self.phase = "descend"
            nav.hold = (hx, hy, self.alt, s.yaw)
        _, _, _, yaw = nav.hold
        if self.phase == "descend":
            # PX4 descends to RTL_DESCEND_ALT above home; ArduCopter loiters at its return altitude.
            target = ap.personality.rtl_hover_altitude_m(ap.p, self.alt, ap.rest_z_m)
            if abs(s.z - target) > RTL_ALT_TOLERANCE_M:
                return nav.goto(s, hx, hy, yaw, alt=target)
            self.phase = "wait"
            self.wait_since = now
            nav.hold = (hx, hy, target, yaw)
        wait = ap.personality.rtl_wait_s(ap.p)
        if wait < 0 or now - self.wait_since < wait:  # PX4: RTL_LAND_DELAY < 0 loiters for good
            return nav.goto(s, hx, hy, yaw, alt=nav.hold[2])
        self.phase = None
        nav.land.activate((hx, hy, s.z, yaw))
        ap.commander.landing()
        return nav.land.descend(s)


class Offboard(NavMode):
    """PX4's OFFBOARD and ArduCopter's GUIDED: the setpoints a companion streams, clamped to
    the limits; a zero climb rate holds the altitude it was set at. ArduCopter stops and holds
    when no velocity command came for GUID_TIMEOUT; a climbing setpoint lifts off the ground
    and a descending one at the ground lands (no Land mode: ArduCopter's GUIDED lands so)."""

    def __init__(self, nav: Navigator):
        super().__init__(nav)
        self.setpoint: Setpoint | None = None
        self.last_setpoint_t = -math.inf  # the stream's liveness (the commander's loss failsafe)
        self.last_velocity_t = -math.inf  # GUID_TIMEOUT's
        self.alt_latch = None  # altitude held while a setpoint leaves z uncontrolled

    def activate(self, s: VehicleState | None) -> None:
        self.alt_latch = None
        if s is not None:
            on_ground = self.ap.commander.landed == Landed.ON_GROUND
            self.nav.hold = (s.x, s.y, s.z if not on_ground else self.ap.rest_z_m, s.yaw)

    def take(self, sp: Setpoint) -> bool:
        """Take a setpoint; clamps it to the vehicle's limits (saying so). False: rejected."""
        ap = self.ap
        vals = [v for v in (sp.climb_m_s, sp.altitude_m, sp.yaw_enu, sp.yaw_rate_rad_s) if v is not None]
        vals += list(sp.velocity or ()) + list(sp.position or ())
        if not all(isinstance(v, float) and math.isfinite(v) for v in vals):
            ap.say(MAV_SEVERITY_WARNING, "Setpoint rejected: non-finite field", kind="sp_nan")
            return False
        if sp.velocity is None and sp.position is None and sp.climb_m_s is None and sp.altitude_m is None \
                and sp.yaw_rate_rad_s is None and sp.yaw_enu is None:
            ap.say(MAV_SEVERITY_WARNING, "Setpoint rejected: nothing this vehicle can track", kind="sp_empty")
            return False
        if sp.position is not None and math.hypot(sp.position[0] - ap.home[0],
                                                  sp.position[1] - ap.home[1]) > MAX_RANGE_M:
            ap.say(MAV_SEVERITY_WARNING, "Setpoint rejected: position beyond 10 km of home", kind="sp_range")
            return False
        sp = self._clamped(sp)
        prev = self.setpoint
        self.setpoint = sp
        self.last_setpoint_t = sp.t_s
        if sp.velocity is not None or sp.climb_m_s is not None or sp.yaw_rate_rad_s is not None:
            self.last_velocity_t = sp.t_s
        if prev is None or prev.climb_m_s != sp.climb_m_s or prev.altitude_m != sp.altitude_m:
            self.alt_latch = None
        return True

    def _clamped(self, sp: Setpoint) -> Setpoint:
        ap, lim = self.ap, self.ap.limits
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
        if alt is not None and not ap.rest_z_m <= alt <= MAX_ALT_M:
            clamped.append(f"altitude {alt:.1f} m")
            alt = _clip(alt, ap.rest_z_m, MAX_ALT_M)
        rate = sp.yaw_rate_rad_s
        if rate is not None and abs(rate) > yaw_max:
            clamped.append(f"yaw rate {math.degrees(rate):.0f} deg/s")
            rate = _clip(rate, -yaw_max, yaw_max)
        if not clamped:
            return sp
        ap.say(MAV_SEVERITY_WARNING, "Setpoint clamped to limits: " + ", ".join(clamped), kind="sp_clamp",
               every_s=5.0)
        return Setpoint(sp.t_s, sp.frame, vel, sp.position, climb, alt, sp.yaw_enu, rate)

    def fly(self, s: VehicleState):
        ap, nav, sp, now = self.ap, self.nav, self.setpoint, s.t_s
        commander = ap.commander
        if ap.personality.GUIDED_STOPS_WITHOUT_VELOCITY and \
                (sp is None or now - self.last_velocity_t > ap.p("GUID_TIMEOUT")) \
                and (sp is None or sp.position is None):
            # GUID_TIMEOUT: stop and hold where the vehicle is.
            if sp is not None:
                ap.say(MAV_SEVERITY_WARNING, "Guided: no velocity command, stopping")
                self.setpoint = None
                nav.hold = (s.x, s.y, max(s.z, ap.rest_z_m), s.yaw)
            if commander.landed == Landed.ON_GROUND:
                return None
            hx, hy, hz, hyaw = nav.hold if nav.hold else (s.x, s.y, s.z, s.yaw)
            return nav.goto(s, hx, hy, hyaw, alt=hz)
        airborne_z = ap.rest_z_m + _LIFTOFF_M
        climbing = sp is not None and ((sp.climb_m_s or 0.0) > CLIMBING_M_S or
                                       (sp.altitude_m is not None and sp.altitude_m > airborne_z))
        if commander.landed == Landed.ON_GROUND:
            if not climbing:
                return None
            commander.lifted_off()
        elif s.z < ap.rest_z_m + TOUCHDOWN_M and not climbing and sp is not None and \
                (sp.climb_m_s or 0.0) < 0 and abs(s.vz) < TOUCHDOWN_MAX_VZ_M_S:
            commander.touched_down(now)
            return None
        f, l = self._horizontal(s, sp)
        alt, up = self._vertical(s, sp)
        return ControlCommand(f, l, self._yaw_rate(s, sp), altitude_m=alt, up_m_s=up)

    def _horizontal(self, s: VehicleState, sp: Setpoint) -> tuple:
        """(forward, left) m/s: to the position (the velocity a feed-forward), or the velocity, or
        the held point."""
        if sp.position is not None:
            ff = (0.0, 0.0)
            if sp.velocity is not None:
                ff = sp.velocity if sp.frame == "world" else heading_to_world(sp.velocity[0], sp.velocity[1], s.yaw)
            vx, vy = _KP_POS * (sp.position[0] - s.x) + ff[0], _KP_POS * (sp.position[1] - s.y) + ff[1]
            n, lim = math.hypot(vx, vy), self.ap.limits.xy_m_s
            if n > lim:
                vx, vy = vx * lim / n, vy * lim / n
            return world_to_heading(vx, vy, s.yaw)
        if sp.velocity is not None:
            return sp.velocity if sp.frame == "heading" else world_to_heading(sp.velocity[0], sp.velocity[1], s.yaw)
        hx, hy = self.nav.hold[0], self.nav.hold[1]
        return world_to_heading(_KP_POS * (hx - s.x), _KP_POS * (hy - s.y), s.yaw)

    def _vertical(self, s: VehicleState, sp: Setpoint) -> tuple:
        """(altitude to hold or None, climb m/s): a zero climb rate holds the altitude it was set at."""
        if sp.altitude_m is not None:
            return sp.altitude_m, 0.0
        if sp.climb_m_s is not None and abs(sp.climb_m_s) > ZERO_CLIMB_M_S:
            self.alt_latch = None
            return None, sp.climb_m_s
        if self.alt_latch is None:
            self.alt_latch = max(s.z, self.ap.rest_z_m)
        return self.alt_latch, 0.0

    def _yaw_rate(self, s: VehicleState, sp: Setpoint) -> float:
        if sp.yaw_rate_rad_s is not None:
            return sp.yaw_rate_rad_s
        if sp.yaw_enu is not None:
            yaw_max = self.ap.limits.yaw_rate_rad_s
            return _clip(_KP_YAW * wrap_pi(sp.yaw_enu - s.yaw), -yaw_max, yaw_max)
        return 0.0


class Mission(NavMode):
    """PX4's AUTO.MISSION and ArduCopter's AUTO: the stored mission, item by item, from the
    plan's current item (SPEC §6). Straight legs at the mission speed (PX4 MPC_XY_CRUISE,
    ArduCopter WPNAV_SPEED; DO_CHANGE_SPEED changes it), facing the next waypoint, blind to
    obstacles as both autopilots are: a mission through the forest crashes where a leg meets
    a tree.

    - NAV_TAKEOFF: climb over where the vehicle is to the item's altitude (:class:`Takeoff`),
      still in the mission mode; in the air: the altitude is the item's.
    - NAV_WAYPOINT: reached within the acceptance radius (the personality's: PX4 the item's
      param2, else NAV_ACC_RAD; ArduCopter WPNAV_RADIUS) and the altitude acceptance, then
      held for param1 s. NAV_LOITER_TIME: the same, held param1 s.
    - DO_CHANGE_SPEED: param2 m/s (< 0: unchanged), then on at once.
    - NAV_RETURN_TO_LAUNCH: the return mode takes over (PX4 switches to Return; ArduCopter's
      AUTO flies its RTL, here in RTL); the item is done at the hand-over (the last one: the
      mission is complete).
    - NAV_LAND: fly to the item (at latitude and longitude 0: where the vehicle is) and land
      there (:class:`Land`), in the mission mode; the mission is complete on touchdown.
    - After the last item the mission is complete and the vehicle holds where it is.

    Begun on the ground (armed), PX4 first climbs to the first item's altitude (at least
    MIS_TAKEOFF_ALT), as its navigator's mission takeoff does; ArduCopter leaves the ground
    only at a NAV_TAKEOFF item. Every item reached is MISSION_ITEM_REACHED, every new current
    item MISSION_CURRENT (``plan.reached``, ``plan.set_current``). ArduCopter's item 0 is home,
    as ArduPilot keeps it: AUTO begins at item 1."""

    def __init__(self, nav: Navigator):
        super().__init__(nav)
        self.speed = None
        self.version = None  # the plan's version the mission was begun on
        self.seq = None  # the item begun
        self.arrived_t = None  # when the current item's point was reached (its hold counts from there)
        self.landing = False

    @property
    def plan(self):
        return self.ap.plan

    def activate(self, s: VehicleState | None) -> None:
        self.speed = self.ap.personality.mission_speed_m_s(self.ap.p)
        self.version = self.plan.version
        self.restart_item()
        self.plan.set_state(P.M.MISSION_STATE_ACTIVE)

    def restart_item(self) -> None:
        """The current item is flown from its start (MISSION_SET_CURRENT)."""
        self.seq = None

    def _next(self, seq: int) -> None:
        """Item ``seq`` is done: reached, and the next one current (after the last: complete)."""
        self.plan.reached(seq)
        if seq + 1 < len(self.plan.mission):
            self.plan.set_current(seq + 1)
        else:
            self.plan.set_state(P.M.MISSION_STATE_COMPLETE)
        self.seq = None

    def fly(self, s: VehicleState):
        ap, nav, plan = self.ap, self.nav, self.plan
        commander = ap.commander
        if plan.version != self.version:  # a new upload while flying: from its first item
            self.activate(s)
        items = plan.mission
        if plan.state == P.M.MISSION_STATE_COMPLETE or not items:
            return self._hold(s)
        first = ap.personality.MISSION_FIRST_ITEM
        if len(items) <= first:
            return self._hold(s)
        if plan.current_seq < first:
            plan.set_current(first)
        seq = plan.current_seq
        while items[seq].command == P.M.MAV_CMD_DO_CHANGE_SPEED:  # DO_ items take no time
            self._change_speed(items[seq])
            self._next(seq)
            if plan.state == P.M.MISSION_STATE_COMPLETE:
                return self._hold(s)
            seq = plan.current_seq
        item = items[seq]
        if seq != self.seq:
            self.seq, self.arrived_t, self.landing = seq, None, False
        x, y, z = plan.local(item)
        cmd = item.command
        if self.landing:
            if commander.landed == Landed.ON_GROUND:
                self._next(seq)
                return None
            nav.land.activate(None)
            commander.landing()
            return nav.land.fly(s)
        if cmd == P.M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            # Done at the hand-over, as PX4's navigator does with an item it issues: reached, and
            # the mission moves past it (the last item: COMPLETE). MAVSDK's "return to launch
            # after mission" appends this item and waits for MISSION_STATE_COMPLETE to call the
            # mission finished (mission_impl.cpp is_mission_finished_locked).
            self._next(seq)
            commander.rtl()
            return nav.fly(s)
        if commander.landed == Landed.ON_GROUND:
            climb_to = None
            if cmd == P.M.MAV_CMD_NAV_TAKEOFF:
                climb_to = z
            elif ap.personality.MISSION_CLIMBS_FROM_GROUND and cmd != P.M.MAV_CMD_NAV_LAND:
                climb_to = max(z, ap.p("MIS_TAKEOFF_ALT"))
            if climb_to is None:
                return None  # ArduCopter's AUTO: on the ground until a takeoff item
            nav.takeoff.activate(s, climb_to, False)
            commander.landed = Landed.TAKEOFF
            commander.failsafe.took_off = True
            ap.say(MAV_SEVERITY_INFO, f"Mission takeoff to {climb_to:.1f} m")
            return nav.takeoff.fly(s)
        if cmd == P.M.MAV_CMD_NAV_TAKEOFF:
            if s.z >= z - TAKEOFF_DONE_TOLERANCE_M:
                self._next(seq)
                return self._hold(s)
            return nav.goto(s, s.x, s.y, s.yaw, alt=z)
        if x is None:
            x, y = (nav.hold[0], nav.hold[1]) if nav.hold else (s.x, s.y)
        if cmd == P.M.MAV_CMD_NAV_LAND:
            z = max(s.z, ap.rest_z_m)  # a landing flies to its point at the altitude it is at
        dist = math.hypot(x - s.x, y - s.y)
        radius = ap.personality.acceptance_radius_m(ap.p, item.param2 if cmd == P.M.MAV_CMD_NAV_WAYPOINT
                                                    and math.isfinite(item.param2) else 0.0)
        if cmd == P.M.MAV_CMD_NAV_LAND:
            radius = RTL_HOME_RADIUS_M
        yaw = math.atan2(y - s.y, x - s.x) if dist > 1.0 else (nav.hold[3] if nav.hold else s.yaw)
        nav.hold = (x, y, z, yaw)
        if self.arrived_t is None and dist <= radius and abs(s.z - z) <= ap.personality.altitude_acceptance_m(ap.p):
            self.arrived_t = s.t_s
        if self.arrived_t is not None:
            if cmd == P.M.MAV_CMD_NAV_LAND:
                self.landing = True
                nav.land.activate((x, y, z, yaw))
                commander.landing()
                return nav.land.fly(s)
            hold = item.param1 if cmd in (P.M.MAV_CMD_NAV_WAYPOINT, P.M.MAV_CMD_NAV_LOITER_TIME) \
                and math.isfinite(item.param1) else 0.0
            if s.t_s - self.arrived_t >= hold:
                self._next(seq)
                return self.fly(s) if plan.state != P.M.MISSION_STATE_COMPLETE else self._hold(s)
            return nav.goto(s, x, y, yaw, alt=z)
        return nav.goto(s, x, y, yaw, alt=z, speed=self.speed)

    def _change_speed(self, item) -> None:
        if math.isfinite(item.param2) and item.param2 > 0:
            self.speed = _clip(item.param2, MIN_REPOSITION_SPEED_M_S, self.ap.limits.xy_m_s)
        elif item.param2 == -2:  # "the default"
            self.speed = self.ap.personality.mission_speed_m_s(self.ap.p)

    def _hold(self, s: VehicleState):
        """The mission is over (or empty): hold at the last point, as both autopilots do."""
        if self.ap.commander.landed == Landed.ON_GROUND:
            return None
        if self.nav.hold is None:
            self.nav.hold = (s.x, s.y, max(s.z, self.ap.rest_z_m), s.yaw)
        hx, hy, hz, hyaw = self.nav.hold
        return self.nav.goto(s, hx, hy, hyaw, alt=hz)
