"""What differs between the autopilots the simulated vehicle can pass for (SPEC §4).

:class:`~deepflight.autopilot_bridge.vehicle.Autopilot` is one state machine shared by the
personalities; wherever PX4 and ArduCopter differ it asks its :class:`Personality`, as
PX4's land detector asks its one subclass per vehicle type. A personality owns its modes
(boot mode, wire numbering, names), its refusals (result, severity, words), its limits and
timeouts (in its own parameters), its transition table (:attr:`Personality.TRANSITIONS`,
the rows of docs/MODES.md that one command or one wait decides, each driven by
tests/autopilot_bridge/test_autopilot_unit.py), and what it puts on the wire about itself
(HEARTBEAT's autopilot and base mode, AUTOPILOT_VERSION, SYS_STATUS's fence bits).
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass

from deepflight.autopilot_bridge.mav_enums import Result
from deepflight.link.modes import Mode


@dataclass(frozen=True)
class Limits:
    """The vehicle's speed limits, from the personality's parameters."""

    xy_m_s: float
    up_m_s: float
    down_m_s: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class Transition:
    """One row of docs/MODES.md: from ``start``, ``trigger`` leads to ``to`` with the ACK ``result``
    (None: no command, no ACK) and the STATUSTEXT ``text`` (None: nothing said).

    ``start`` and ``trigger`` are words of a small vocabulary that the unit tests know how to
    reach and to do (tests/autopilot_bridge/test_autopilot_unit.py): starts "ground" (as
    booted) with "guided", "rtl" (in that mode) and "armed" added; "air" (armed, hovering in
    :attr:`Personality.FLYING_MODE`) with "high" (above the takeoff altitude), "landing" and
    "streaming" (setpoints live) added; "offboard"; "crashed"; triggers "arm", "arm forced", "disarm", "disarm forced",
    "takeoff", "land", "rtl", "set_mode" (with DO_SET_MODE's param2 and param3 as
    ``mode_args``), "silence" (no setpoint for longer than the loss timeout) and "touchdown"
    (resting on the ground for longer than the auto-disarm delay). ``armed`` None: not checked.
    """

    id: str
    start: str
    trigger: str
    to: Mode
    result: Result | None
    text: str | None
    armed: bool | None = None
    mode_args: tuple = ()


class Personality(abc.ABC):
    """One autopilot's behaviour; subclasses :class:`~.px4.PX4` and :class:`~.arducopter.ArduCopter`."""

    NAME: str  # the --autopilot option's word
    MAV_AUTOPILOT: int  # HEARTBEAT.autopilot
    FLIGHT_SW_VERSION: int  # AUTOPILOT_VERSION.flight_sw_version
    PARAM_ENCODE_CAPABILITY: int  # how PARAM_VALUE carries an INT32
    PARAMS: tuple  # ParamSpec rows
    BYTEWISE_INTS: bool
    BOOT_MODE: Mode
    FLYING_MODE: Mode  # the mode it hovers in after a takeoff
    GUIDED_MODE: Mode  # where DO_REPOSITION's point is flown
    TAKEOFF_MODE: Mode | None  # the mode of the climb (None: the mode stays)
    TRANSITIONS: tuple = ()

    # -- refusals: what the vehicle cannot do now ----------------------------------------
    REFUSAL_RESULT: Result
    REFUSAL_SEVERITY: int
    ARM_PREFIX: str
    ARM_MODE_NOT_ARMABLE: str
    DISARM_DENIED_FLYING: str
    MISSION_REFUSAL: str
    RTL_ON_GROUND_REFUSAL: str | None = None  # None: RTL is entered on the ground too
    LAND_COMMAND_TEXT: str | None = None  # what NAV_LAND says (DO_SET_MODE Land says nothing)
    RTL_COMMAND_TEXT: str | None = None
    MODES_LEFT_ON_DISARM: tuple = ()  # modes that end with the disarm (in Hold)
    OFFBOARD_NEEDS_STREAM = False  # entering OFFBOARD needs a live setpoint stream
    OFFBOARD_LOSS_HOLDS = False  # leaving the stream leaves OFFBOARD for Hold
    GUIDED_STOPS_WITHOUT_VELOCITY = False  # GUID_TIMEOUT
    HOLDS_AFTER_TAKEOFF = False  # Takeoff ends in Hold, "Takeoff complete, holding"
    MISSION_FIRST_ITEM = 0  # ArduPilot: item 0 is home, flown never (AP_MISSION_FIRST_REAL_COMMAND)
    MISSION_CLIMBS_FROM_GROUND = False
    MISSION_NEEDS_TAKEOFF_TEXT: str | None = None  # entered armed on the ground without a takeoff item: refused so  # a mission begun on the ground climbs to its first item
    FENCE_BREACH_TEXT = "Geofence breached"
    ITEM_REACHED_TEXT: str | None = None  # said for each mission item reached ("{seq}": its number)

    @abc.abstractmethod
    def refuse_mode_text(self, name: str) -> str:
        """The words for a DO_SET_MODE to a real mode this vehicle does not fly."""

    @abc.abstractmethod
    def no_such_mode(self, ap, number) -> Result:
        """DO_SET_MODE to a mode number the autopilot does not have."""

    def takeoff_refusal(self, ap) -> str | None:
        """Why an armed vehicle cannot take off now (None: it can)."""
        return None

    def default_takeoff_altitude_m(self, p) -> float | None:
        """NAV_TAKEOFF's altitude when the command gives none (None: refused)."""
        return None

    @abc.abstractmethod
    def reposition_refusal(self, ap, change_mode: bool) -> Result | None:
        """DO_REPOSITION's answer before anything moves, or None to go on."""

    @abc.abstractmethod
    def fly_reposition(self, ap, point: tuple, speed_m_s: float) -> Result:
        """Fly to ``point`` (x, y, z, yaw ENU) at ``speed_m_s`` and hold there."""

    # -- limits and timeouts --------------------------------------------------------------
    @abc.abstractmethod
    def limits(self, p) -> Limits:
        """``p(name)``: a parameter's value."""

    @abc.abstractmethod
    def setpoint_loss_timeout_s(self, p) -> float:
        """How long a setpoint stream stays live without a new setpoint."""

    @abc.abstractmethod
    def takeoff_climb_m_s(self, p) -> float:
        pass

    @abc.abstractmethod
    def land_speed_m_s(self, p) -> float:
        pass

    @abc.abstractmethod
    def mission_speed_m_s(self, p) -> float:
        """How fast the mission mode flies a leg (DO_CHANGE_SPEED changes it in flight)."""

    @abc.abstractmethod
    def acceptance_radius_m(self, p, item_radius_m: float) -> float:
        """Within how far of a waypoint it counts as reached; ``item_radius_m`` is the item's
        param2 (0 or NaN: it gives none)."""

    def altitude_acceptance_m(self, p) -> float:
        """Within how far of a waypoint's altitude it counts as reached."""
        return 0.8

    def fence_action(self, p) -> str | None:
        """What a breach of the uploaded fence does: "warn", "hold", "rtl", "land",
        "terminate", or None (the fence is not enforced)."""
        return None

    @abc.abstractmethod
    def auto_disarm_delay_s(self, p, took_off: bool, mode: Mode) -> float:
        """How long it stays armed on the ground before it disarms itself (< 0: never)."""

    @abc.abstractmethod
    def return_altitude_m(self, p, dist_m: float | None, z_m: float | None) -> float:
        """RTL's return altitude above home, return cone included (``dist_m`` from home;
        None: not known yet), never below the current altitude ``z_m``."""

    @abc.abstractmethod
    def rtl_hover_altitude_m(self, p, return_alt_m: float, rest_z_m: float) -> float:
        """Where RTL waits over home before it lands."""

    @abc.abstractmethod
    def rtl_wait_s(self, p) -> float:
        """How long RTL waits over home before it lands (< 0: for good)."""

    # -- modes on the wire ---------------------------------------------------------------
    @abc.abstractmethod
    def encode_mode(self, mode: Mode) -> int:
        """HEARTBEAT.custom_mode."""

    @abc.abstractmethod
    def mode_name(self, mode: Mode) -> str:
        """The name a ground station shows for ``mode``."""

    @abc.abstractmethod
    def mode_label(self, mode: Mode) -> str:
        """The mode's name in the autopilot's own refusal messages."""

    @abc.abstractmethod
    def set_mode_command(self, ap, param2: float, param3: float) -> Result:
        """DO_SET_MODE's custom mode (param2, param3) applied to ``ap``."""

    @abc.abstractmethod
    def set_mode_message(self, ap, custom_mode: int) -> Result:
        """The deprecated SET_MODE message's custom_mode applied to ``ap``."""

    def heartbeat_base_mode(self, mode: Mode) -> int:
        """HEARTBEAT.base_mode flags beyond CUSTOM_MODE_ENABLED and SAFETY_ARMED."""
        return 0

    def fence_bits(self, p):
        """SYS_STATUS's MAV_SYS_STATUS_GEOFENCE bits: (present, enabled, health)."""
        return 0, 0, 0

    @abc.abstractmethod
    def takeoff_altitude_m(self, param7: float, origin_alt_m: float) -> float | None:
        """NAV_TAKEOFF's param7 as an altitude above home (None: the default)."""


def int_param(v: float, lo: int, hi: int):
    """A float command parameter that must hold an integer in [lo, hi]; None otherwise."""
    if not math.isfinite(v) or v != math.floor(v) or not lo <= v <= hi:
        return None
    return int(v)
