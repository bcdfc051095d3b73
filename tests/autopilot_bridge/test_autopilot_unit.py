"""The autopilot state machine in process, over injected time: no sockets, no physics.

Each personality's transition table (``Personality.TRANSITIONS``, the rows of docs/MODES.md
that one command or one wait decides) is driven row by row against
:class:`~deepflight.autopilot_bridge.vehicle.Autopilot` with a :class:`SimClock` and
hand-made vehicle states; the timeouts are checked at their boundaries. The same rows fly
over real UDP in test_mode_transitions.py.
"""
import math
import pathlib
import re

import pytest

from deepflight.autopilot_bridge.personality import PERSONALITIES, ArduCopter, PX4, personality_for
from deepflight.link.modes import Mode
from deepflight.autopilot_bridge.vehicle import Autopilot, Landed, Result, Setpoint
from deepflight.common.clock import SimClock
from deepflight.sim.vehicle import VehicleState

REST_Z_M = 0.125
FLIGHT_Z_M = 2.0
DT_S = 0.02  # one tick
MODES_MD = pathlib.Path(__file__).resolve().parents[2] / "docs" / "MODES.md"


class Bench:
    """One Autopilot on a simulated clock, fed vehicle states by hand (the vehicle does exactly
    what it is told: it is wherever the test puts it)."""

    def __init__(self, name: str):
        self.clock = SimClock()
        self.said = []  # (severity, text)
        self.ap = Autopilot(personality_for(name), rest_z_m=REST_Z_M,
                            notify=lambda severity, text: self.said.append((severity, text)), clock=self.clock)
        self.z = REST_Z_M
        self.ap.reset_home(self.state())
        self.tick()

    def state(self) -> VehicleState:
        return VehicleState(t_s=self.clock.now_s(), x=0.0, y=0.0, z=self.z, roll=0.0, pitch=0.0, yaw=0.0,
                            vx=0.0, vy=0.0, vz=0.0, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)

    def tick(self, z: float | None = None):
        if z is not None:
            self.z = z
        self.clock.advance(DT_S)
        return self.ap.update(self.state())

    def run(self, seconds: float, z: float | None = None) -> None:
        for _ in range(int(round(seconds / DT_S))):
            self.tick(z)

    def texts(self, since: int = 0):
        return [t for _, t in self.said[since:]]

    def stream(self) -> None:
        """One velocity setpoint (hover), as MAVSDK's set_velocity_body sends."""
        sp = Setpoint(self.clock.now_s(), "heading", velocity=(0.0, 0.0), climb_m_s=0.0, yaw_rate_rad_s=0.0)
        assert self.ap.on_setpoint(sp)

    def fly(self) -> None:
        """Armed and hovering at FLIGHT_Z_M in the personality's flying mode."""
        pers = self.ap.personality
        if pers.FLYING_MODE is Mode.OFFBOARD:
            assert self.ap.set_mode(Mode.OFFBOARD) == Result.ACCEPTED
        assert self.ap.arm() == Result.ACCEPTED
        assert self.ap.takeoff(pers.takeoff_altitude_m(FLIGHT_Z_M, 0.0)) == Result.ACCEPTED
        self.run(0.2, z=FLIGHT_Z_M)
        assert self.ap.landed == Landed.IN_AIR and self.ap.mode is pers.FLYING_MODE, (self.ap.landed, self.ap.mode)

    def reach(self, start: str) -> None:
        """Bring the vehicle to one of Transition's starts."""
        ap = self.ap
        words = start.split()
        if words[0] == "crashed":
            ap.on_collision()
        elif words[0] == "ground":
            if "guided" in words:
                assert ap.set_mode(Mode.OFFBOARD) == Result.ACCEPTED
            if "rtl" in words:
                assert ap.set_mode(Mode.RTL) == Result.ACCEPTED
            if "armed" in words:
                assert ap.arm() == Result.ACCEPTED
        elif words[0] == "air":
            self.fly()
            if "high" in words:
                self.run(0.2, z=2 * FLIGHT_Z_M + 1.0)
            if "landing" in words:
                assert ap.land() == Result.ACCEPTED
                self.tick()
                assert ap.landed == Landed.LANDING
            if "streaming" in words:
                self.stream()
        elif words[0] == "offboard":
            self.fly()
            self.stream()
            assert ap.set_mode(Mode.OFFBOARD) == Result.ACCEPTED
        else:
            raise AssertionError(f"unknown start {start!r}")

    def do(self, row):
        """Apply the row's trigger; returns the command's result (None: no command)."""
        ap, pers = self.ap, self.ap.personality
        t = row.trigger
        if t in ("arm", "arm forced"):
            return ap.arm(force=t == "arm forced")
        if t in ("disarm", "disarm forced"):
            return ap.disarm(force=t == "disarm forced")
        if t == "takeoff":
            return ap.takeoff(pers.takeoff_altitude_m(FLIGHT_Z_M, 0.0))
        if t == "land":
            return ap.land(command=True)
        if t == "rtl":
            return ap.rtl(command=True)
        if t == "set_mode":
            args = tuple(float(a) for a in row.mode_args) + (math.nan,)
            return pers.set_mode_command(ap, args[0], args[1])
        if t == "silence":
            self.run(ap.personality.setpoint_loss_timeout_s(ap.p) + 0.2)
            return None
        if t == "touchdown":
            self.run(TOUCHDOWN_WAIT_S, z=REST_Z_M)
            return None
        raise AssertionError(f"unknown trigger {t!r}")


TOUCHDOWN_WAIT_S = 3.0  # more than TOUCHDOWN_TIME_S + COM_DISARM_LAND (2 s); ArduCopter disarms at once

ROWS = [pytest.param(cls.NAME, row, id=f"{row.id}-{row.start.replace(' ', '_')}-{row.trigger.replace(' ', '_')}"
                     + "".join(f"-{a}" for a in row.mode_args))
        for cls in (PX4, ArduCopter) for row in cls.TRANSITIONS]


@pytest.mark.parametrize("name,row", ROWS)
def test_transition_row(name, row):
    bench = Bench(name)
    bench.reach(row.start)
    before = len(bench.said)
    result = bench.do(row)
    pers = bench.ap.personality
    said = bench.said[before:]
    assert result == row.result, (result, said)
    assert bench.ap.mode is row.to, (bench.ap.mode, said)
    if row.armed is not None:
        assert bench.ap.armed is row.armed
    if row.text is None:
        assert all(sev > pers.REFUSAL_SEVERITY for sev, _ in said), said
    else:
        assert row.text in [t for _, t in said], said
    if result == pers.REFUSAL_RESULT:
        assert (pers.REFUSAL_SEVERITY, row.text) in said, said


FAMILY_ROWS = {"P5": ("Switching to ", " is currently not possible"),
               "C3": ("Mode change to ", " failed: not simulated")}


@pytest.mark.parametrize("cls", [PX4, ArduCopter])
def test_every_row_is_a_row_of_modes_md(cls):
    """The table in code and the table in docs/MODES.md name the same rows with the same words."""
    doc = MODES_MD.read_text()
    section = doc.split("## ArduCopter personality")[0 if cls is PX4 else 1]
    for row in cls.TRANSITIONS:
        line = next((ln for ln in section.splitlines() if ln.startswith(f"| {row.id} |")), None)
        assert line is not None, row.id
        if row.id in FAMILY_ROWS:  # the doc names one mode of the family; the words around it are the same
            head, tail = FAMILY_ROWS[row.id]
            assert row.text.startswith(head) and row.text.endswith(tail) and f'"{head}' in line, (row.id, line)
        elif row.text is not None:
            assert row.text in line, (row.id, row.text, line)
        if row.result is not None:
            to, ack = line.split("|")[4:6]  # a second command's ACK may stand in the "to" cell
            assert re.search(rf"(^|[^\d.]){int(row.result)}(\D|$)", ack + ";" + to), (row.id, line)


def test_personalities_by_name():
    assert set(PERSONALITIES) == {"px4", "ardupilot"}
    assert isinstance(personality_for("px4"), PX4) and isinstance(personality_for("ardupilot"), ArduCopter)
    with pytest.raises(ValueError):
        personality_for("betaflight")


def test_px4_offboard_loss_at_com_of_loss_t():
    """P14 at its boundary, with COM_OF_LOSS_T changed: still OFFBOARD just before, Hold just after."""
    bench = Bench("px4")
    ok, _ = bench.ap.params.set_wire("COM_OF_LOSS_T", 0.5, 9)
    assert ok
    bench.reach("offboard")
    bench.run(0.44)
    assert bench.ap.mode is Mode.OFFBOARD
    bench.run(0.1)
    assert bench.ap.mode is Mode.HOLD
    assert "Failsafe: no offboard setpoints, holding" in bench.texts()


def test_copter_guided_stops_at_guid_timeout():
    """C16 at its boundary: the velocity setpoint stands for GUID_TIMEOUT (3 s), then it stops."""
    bench = Bench("ardupilot")
    bench.reach("air streaming")
    bench.run(2.9)
    assert bench.ap.setpoint is not None
    bench.run(0.2)
    assert bench.ap.setpoint is None and bench.ap.mode is Mode.OFFBOARD
    assert "Guided: no velocity command, stopping" in bench.texts()


def test_px4_disarms_com_disarm_land_after_touchdown():
    """P21 at its boundary: landed, it stays armed COM_DISARM_LAND (2 s), then disarms into Hold."""
    bench = Bench("px4")
    bench.reach("air landing")
    bench.run(0.4, z=REST_Z_M)
    assert bench.ap.landed == Landed.ON_GROUND and "Landing detected" in bench.texts()
    bench.run(1.8)
    assert bench.ap.armed and bench.ap.mode is Mode.LAND
    bench.run(0.4)
    assert not bench.ap.armed and bench.ap.mode is Mode.HOLD


def test_px4_preflight_disarm_after_com_disarm_prflt():
    """Armed on the ground and never taken off: disarmed after COM_DISARM_PRFLT (10 s)."""
    bench = Bench("px4")
    bench.reach("ground armed")
    bench.run(9.8)
    assert bench.ap.armed
    bench.run(0.4)
    assert not bench.ap.armed and "Disarmed by auto preflight disarming" in bench.texts()


def test_takeoff_ends_in_hold_only_on_px4():
    """PX4 climbs in Takeoff and then holds; ArduCopter climbs inside GUIDED and stays there."""
    for name, climbing, after in (("px4", Mode.TAKEOFF, Mode.HOLD), ("ardupilot", Mode.OFFBOARD, Mode.OFFBOARD)):
        bench = Bench(name)
        bench.reach("ground guided armed" if name == "ardupilot" else "ground armed")
        assert bench.ap.takeoff(2.0) == Result.ACCEPTED
        bench.run(0.2, z=1.0)
        assert bench.ap.mode is climbing and bench.ap.landed == Landed.TAKEOFF
        bench.run(0.2, z=2.0 - 0.04)  # within TAKEOFF_DONE_TOLERANCE_M
        assert bench.ap.mode is after and bench.ap.landed == Landed.IN_AIR
        assert ("Takeoff complete, holding" in bench.texts()) is (name == "px4")


def test_limits_follow_each_personalitys_parameters():
    px4, copter = Bench("px4").ap, Bench("ardupilot").ap
    assert px4.params.set_wire("MPC_XY_VEL_MAX", 2.0, 9)[0]
    assert copter.params.set_wire("WPNAV_SPEED", 200.0, 9)[0]  # cm/s
    assert px4.limits.xy_m_s == pytest.approx(2.0) and copter.limits.xy_m_s == pytest.approx(2.0)
    assert copter.personality.land_speed_m_s(copter.p) == pytest.approx(0.5)  # LAND_SPEED 50 cm/s
