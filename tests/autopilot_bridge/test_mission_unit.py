"""The mission mode and the fence in process, over injected time: the fence's shapes, and
what DO_CHANGE_SPEED and a new upload do to the flight (a kinematic vehicle that does what
it is told; no sockets, no physics)."""
import math

from pymavlink.dialects.v20 import ardupilotmega as M

from deepflight.autopilot_bridge.personality import personality_for
from deepflight.autopilot_bridge.plan import FENCE, MISSION, Fence, PlanItem
from deepflight.autopilot_bridge.vehicle import Autopilot
from deepflight.common.clock import SimClock
from deepflight.link.frames import GeoOrigin
from deepflight.link.modes import Mode
from deepflight.sim.vehicle import VehicleState

REST_Z_M, DT_S = 0.125, 0.02
ORIGIN = GeoOrigin()
M_PER_DEG_LAT = math.radians(1.0) * 6378137.0


def item(seq, north_m=0.0, east_m=0.0, z=2.0, command=M.MAV_CMD_NAV_WAYPOINT, p1=0.0, p2=1.0,
         plan_type=MISSION, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    lat = ORIGIN.lat_deg + north_m / M_PER_DEG_LAT
    lon = ORIGIN.lon_deg + east_m / (M_PER_DEG_LAT * math.cos(math.radians(ORIGIN.lat_deg)))
    return PlanItem(seq, frame, command, 0, 1, p1, p2, 0.0, math.nan, int(round(lat * 1e7)),
                    int(round(lon * 1e7)), z, plan_type)


class Kinematic:
    """An Autopilot flying a point that goes exactly where each ControlCommand says."""

    def __init__(self, autopilot="px4"):
        self.clock = SimClock()
        self.ap = Autopilot(personality_for(autopilot), rest_z_m=REST_Z_M, clock=self.clock)
        self.x = self.y = self.yaw = self.speed = 0.0
        self.z = REST_Z_M
        self.ap.reset_home(self.state())
        self.ap.update(self.state())

    def state(self):
        return VehicleState(t_s=self.clock.now_s(), x=self.x, y=self.y, z=self.z, roll=0.0, pitch=0.0, yaw=self.yaw,
                            vx=0.0, vy=0.0, vz=0.0, roll_rate=0.0, pitch_rate=0.0, yaw_rate=0.0)

    def run(self, seconds):
        for _ in range(int(round(seconds / DT_S))):
            self.clock.advance(DT_S)
            cmd = self.ap.update(self.state())
            if cmd is None:
                self.speed = 0.0
                continue
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            self.x += (cmd.forward_m_s * c - cmd.left_m_s * s) * DT_S
            self.y += (cmd.forward_m_s * s + cmd.left_m_s * c) * DT_S
            self.speed = math.hypot(cmd.forward_m_s, cmd.left_m_s)
            self.z = max(REST_Z_M, self.z + (2.0 * (cmd.altitude_m - self.z) if cmd.altitude_m is not None
                                             else cmd.up_m_s) * DT_S)
            self.yaw += cmd.yaw_rate_rad_s * DT_S


def test_the_fence_is_inside_every_inclusion_and_outside_every_exclusion():
    square = [item(i, n, e, command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, p1=4, plan_type=FENCE)
              for i, (n, e) in enumerate([(-10, -10), (-10, 10), (10, 10), (10, -10)])]
    hole = item(4, 5, 5, command=M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, p1=2.0, plan_type=FENCE)
    fence = Fence(tuple(square) + (hole,), ORIGIN)
    # ENU: x east, y north
    assert fence.contains(0.0, 0.0) and fence.contains(-9.0, 9.0)
    assert not fence.contains(11.0, 0.0) and not fence.contains(0.0, -10.5)
    assert not fence.contains(5.0, 5.0) and fence.contains(5.0, 7.5)
    assert not Fence((), ORIGIN) and Fence((hole,), ORIGIN).contains(0.0, 0.0)
    # a polygon whose vertices stop short holds nothing
    assert not Fence(tuple(square[:2]), ORIGIN)


def test_do_change_speed_sets_the_speed_of_the_legs_after_it():
    k = Kinematic()
    k.ap.plan.store(MISSION, (item(0, 20, 0), item(1, command=M.MAV_CMD_DO_CHANGE_SPEED, p2=1.5,
                                                   frame=M.MAV_FRAME_MISSION), item(2, 20, 20)))
    assert k.ap.arm() == 0 and k.ap.set_mode(Mode.MISSION) == 0
    k.run(5.0)
    assert k.ap.plan.current_seq == 0 and 4.5 < k.speed <= 5.0  # MPC_XY_CRUISE
    k.run(8.0)
    assert k.ap.plan.current_seq == 2 and abs(k.speed - 1.5) < 1e-6 and 0.0 < k.x < 15.0


def test_a_new_upload_while_flying_starts_over_at_its_first_item():
    k = Kinematic("ardupilot")
    k.ap.plan.store(MISSION, (item(0), item(1, command=M.MAV_CMD_NAV_TAKEOFF, z=3.0), item(2, 30, 0, z=3.0)))
    assert k.ap.set_mode(Mode.OFFBOARD) == 0 and k.ap.arm() == 0 and k.ap.set_mode(Mode.MISSION) == 0
    k.run(6.0)
    assert k.ap.plan.current_seq == 2 and k.y > 5.0
    k.ap.plan.store(MISSION, (item(0), item(1, 0, 10, z=3.0)))
    k.run(8.0)
    assert k.ap.plan.state == M.MISSION_STATE_COMPLETE and abs(k.x - 10.0) < 1.0 and abs(k.y) < 1.0


def test_a_last_rtl_item_completes_the_mission_as_return_takes_over():
    """MAVSDK's set_return_to_launch_after_mission appends an RTL item and calls the mission
    finished only on MISSION_STATE_COMPLETE: the hand-over to Return ends the mission."""
    k = Kinematic()
    reached = []
    k.ap.plan.listeners.append(type("L", (), {"on_current": lambda self, seq: None, "on_stored": lambda self, t: None,
                                              "on_reached": lambda self, seq: reached.append(seq)})())
    k.ap.plan.store(MISSION, (item(0, 8, 0), item(1, command=M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                                  frame=M.MAV_FRAME_MISSION)))
    assert k.ap.arm() == 0 and k.ap.set_mode(Mode.MISSION) == 0
    k.run(10.0)
    assert reached == [0, 1] and k.ap.mode is Mode.RTL
    assert k.ap.plan.state == M.MISSION_STATE_COMPLETE and k.ap.plan.current_seq == 1
