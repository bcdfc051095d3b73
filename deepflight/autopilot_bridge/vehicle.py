"""The simulated autopilot (SPEC §4): a commander and a navigator behind one surface.

In the simulator's frames (ENU world, FLU body) and simulated time; it knows nothing of the
MAVLink wire (``protocol/`` decodes into it and encodes out of it). As PX4 splits its
autopilot, :class:`~deepflight.autopilot_bridge.commander.Commander` (``commander.py``)
arms and disarms, switches modes and refuses what cannot be done now, runs the failsafes and
keeps the landed state and home; :class:`~deepflight.autopilot_bridge.navigator.Navigator`
(``navigator.py``) flies the mode, one class per mode. Each physics tick
:meth:`Autopilot.update` runs the commander's checks and then the navigator's active mode,
which turns mode, setpoint and vehicle state into the
:class:`~deepflight.sim.vehicle.ControlCommand` the quadrotor's velocity / yaw-rate
controller tracks, or into "motors off".

:class:`Autopilot` is the surface the protocol, the SITL loop, the personalities and the
tests use, and what the two parts share: the personality, the parameters, the clock, the
operator messages and the last vehicle state. Its commands are the commander's, its setpoints
the navigator's.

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
from dataclasses import replace
from typing import TYPE_CHECKING

from deepflight.autopilot_bridge.commander import Commander
from deepflight.autopilot_bridge.mav_enums import Landed, Result
from deepflight.autopilot_bridge.navigator import Navigator
from deepflight.autopilot_bridge.params import ParamStore
from deepflight.autopilot_bridge.plan import Plan
from deepflight.autopilot_bridge.topics import Setpoint, Status
from deepflight.link.modes import Mode
from deepflight.sim.vehicle import VehicleState

if TYPE_CHECKING:
    from deepflight.autopilot_bridge.personality import Personality

FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2 that forces (dis)arming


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
        self.state: VehicleState | None = None  # the last one seen
        self.plan = Plan()  # the mission, fence and rally points uploaded (protocol/missions.py)
        self._said: dict = {}  # statustext kind -> last time said
        self.navigator = Navigator(self)
        self.commander = Commander(self, self.navigator)

    # -- what both parts share ----------------------------------------------------------
    def now_s(self) -> float:
        return self._clock.now_s() if self._clock is not None else (self.state.t_s if self.state else 0.0)

    def say(self, severity: int, text: str, kind: str | None = None, every_s: float = 1.0) -> None:
        """Tell the operator; with ``kind``, at most once per ``every_s`` of simulated time."""
        if kind is not None:
            now = self.now_s()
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

    # -- what the commander decides, what the navigator tracks --------------------------
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def mode(self) -> Mode:
        return self.commander.mode

    @property
    def landed(self) -> Landed:
        return self.commander.landed

    @property
    def crashed(self) -> bool:
        return self.commander.crashed

    @property
    def home(self) -> tuple:
        """(x, y, z, yaw) ENU, where the vehicle armed."""
        return self.commander.home

    @property
    def setpoint(self) -> Setpoint | None:
        """The OFFBOARD / GUIDED setpoint being tracked."""
        return self.navigator.offboard.setpoint

    def offboard_live(self, now: float | None = None) -> bool:
        return self.commander.offboard_live(now)

    def status(self) -> Status:
        return Status(self.armed, self.mode, self.landed, self.home, self.setpoint, self.offboard_live(),
                      self.crashed)

    # -- the start ----------------------------------------------------------------------
    def reset_home(self, s: VehicleState) -> None:
        self.state = s
        self.commander.reset_home(s)

    def spawn_in_flight(self, s: VehicleState, in_command_mode: bool = False, stream: Setpoint | None = None) -> None:
        """Begin already airborne at ``s`` (``sitl --in-flight``); see :meth:`Commander.spawn_in_flight`.
        ``stream``: in the command mode, the setpoint a companion's live stream last brought (the
        run before's), taken now: its stream goes on into this run, so the offboard loss
        failsafe (PX4 COM_OF_LOSS_T) does not see a stream that never started."""
        self.state = s
        self.commander.spawn_in_flight(s, in_command_mode)
        if in_command_mode and stream is not None:
            self.navigator.offboard.take(replace(stream, t_s=s.t_s))

    # -- commands: the commander's --------------------------------------------------------
    def refuse(self, text: str) -> Result:
        return self.commander.refuse(text)

    def refuse_mode(self, name: str) -> Result:
        return self.commander.refuse_mode(name)

    def arm(self, force: bool = False) -> Result:
        return self.commander.arm(force)

    def disarm(self, force: bool = False, reason: str = "Disarmed by external command") -> Result:
        return self.commander.disarm(force, reason)

    def takeoff(self, altitude_m: float | None = None) -> Result:
        return self.commander.takeoff(altitude_m)

    def land(self, command: bool = False) -> Result:
        return self.commander.land(command)

    def rtl(self, command: bool = False) -> Result:
        return self.commander.rtl(command)

    def set_mode(self, mode: Mode) -> Result:
        return self.commander.set_mode(mode)

    def reposition(self, target_xy, altitude_m, yaw_enu, speed_m_s, change_mode: bool) -> Result:
        return self.commander.reposition(target_xy, altitude_m, yaw_enu, speed_m_s, change_mode)

    def on_collision(self) -> None:
        self.commander.on_collision()

    # -- setpoints and points: the navigator's ------------------------------------------
    def on_setpoint(self, sp: Setpoint) -> bool:
        """Take a setpoint; clamps it to the vehicle's limits (saying so). False: rejected."""
        return self.navigator.offboard.take(sp)

    def hold_at(self, point: tuple, speed_m_s: float) -> None:
        """Fly to ``point`` (x, y, z, yaw ENU) at up to ``speed_m_s`` and hold there (Hold-like modes)."""
        self.navigator.hold_at(point, speed_m_s)

    def position_target(self, point: tuple) -> Result:
        """A world position target (x, y, z, yaw ENU) as a setpoint (GUIDED)."""
        x, y, z, yaw = point
        return Result.ACCEPTED if self.on_setpoint(Setpoint(self.now_s(), "world", None, (x, y), None, z, yaw)) \
            else Result.DENIED

    # -- the tick -----------------------------------------------------------------------
    def update(self, s: VehicleState):
        """Advance to ``s``: the commander's failsafes, then the navigator's mode; returns the
        ControlCommand, or None for motors off."""
        self.state = s
        return self.navigator.fly(s) if self.commander.failsafe.check(s) else None
