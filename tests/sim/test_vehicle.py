import math

import pytest

from deepflight.sim.forest import scripted_forest
from deepflight.sim.vehicle import ControlCommand
from deepflight.sim.world import ForestWorld


@pytest.fixture
def world():
    w = ForestWorld()
    w.reset(scripted_forest([], 6.0), 0.0, 0.0, 2.0, 0.3, 0.0)
    yield w
    w.close()


def test_forward_speed_settles_to_1_m_s_within_1_s_from_hover(world):
    cmd = ControlCommand(forward_m_s=1.0, altitude_m=2.0)
    world.step(cmd, 240)  # 1.0 s
    s = world.state()
    assert s.forward_speed_m_s == pytest.approx(1.0, abs=0.02)
    world.step(cmd, 240)
    s = world.state()
    assert s.forward_speed_m_s == pytest.approx(1.0, abs=0.01)
    assert abs(s.left_speed_m_s) < 0.01 and s.z == pytest.approx(2.0, abs=0.01)
    assert s.yaw == pytest.approx(0.3, abs=1e-3)  # flies along its heading


def test_yaw_rate_tracks_and_positive_turns_counter_clockwise(world):
    world.reset(scripted_forest([], 6.0), 0.0, 0.0, 2.0, 0.0, 1.0)
    cmd = ControlCommand(forward_m_s=1.0, yaw_rate_rad_s=0.8, altitude_m=2.0)
    total, prev = 0.0, 0.0
    for _ in range(20):  # 2 s
        world.step(cmd, 24)
        s = world.state()
        total += (s.yaw - prev + math.pi) % (2 * math.pi) - math.pi
        prev = s.yaw
    assert total == pytest.approx(1.6, abs=0.05)
    assert s.yaw_rate == pytest.approx(0.8, abs=0.01)
    # counter-clockwise from +x: the UAV has drifted to +y (left)
    assert s.y > 0.5
    assert s.forward_speed_m_s == pytest.approx(1.0, abs=0.02) and abs(s.left_speed_m_s) < 0.02


def test_disarmed_vehicle_falls_and_rests_on_the_ground(world):
    world.quad.armed = False
    world.step(ControlCommand(forward_m_s=1.0, altitude_m=2.0), 480)
    assert world.state().z == pytest.approx(0.125, abs=0.02)


def test_climb_rate_command(world):
    world.step(ControlCommand(up_m_s=0.5), 240)
    s = world.state()
    assert s.vz == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize("yaw", [0.0, 1.0, math.pi / 2, 2.5, math.pi, -2.0, -math.pi / 2])
def test_a_knocked_vehicle_levels_itself_at_every_heading(world, yaw):
    # A bump (the ground at lift-off, a touch) leaves roll and pitch rates; the attitude loop
    # must level the body whatever the heading. Acting on world axes it diverged beyond ±90°:
    # the body tumbled in pitch and its Euler yaw flipped by π in full-stack flights.
    from deepflight.sim._pybullet import p

    world.reset(scripted_forest([], 6.0), 0.0, 0.0, 2.0, yaw, 1.0)
    q = world.quad
    p.resetBaseVelocity(q.body, [math.cos(yaw), math.sin(yaw), 0], [0.6, -0.4, 0.0], physicsClientId=q._client)
    cmd = ControlCommand(forward_m_s=1.0, altitude_m=2.0)
    worst = 0.0
    for _ in range(20):  # 2 s
        world.step(cmd, 24)
        s = world.state()
        worst = max(worst, abs(s.roll), abs(s.pitch))
    assert worst < 0.2  # never tips far
    assert abs(s.roll) < 1e-3 and abs(s.pitch) < 1e-3 and abs(s.roll_rate) < 1e-2 and abs(s.pitch_rate) < 1e-2
    assert abs(math.remainder(s.yaw - yaw, 2 * math.pi)) < 0.05  # the heading is where it was


def test_the_airframe_tilts_with_its_thrust_while_the_body_stays_level(world):
    world.step(ControlCommand(forward_m_s=1.0, altitude_m=2.0), 12)  # accelerating forward from hover
    s = world.state()
    assert s.tilt_pitch > math.radians(3) and abs(s.tilt_roll) < 1e-6  # nose down (FLU pitch > 0)
    assert s.pitch == 0.0 and s.roll == 0.0  # the body is the gimbal: the camera stays level
    world.step(ControlCommand(forward_m_s=1.0, left_m_s=1.0, altitude_m=2.0), 12)  # now also to the left
    assert world.state().tilt_roll < -math.radians(3)  # left side down: FLU roll < 0
    world.step(ControlCommand(forward_m_s=1.0, left_m_s=1.0, altitude_m=2.0), 720)  # steady: level again
    s = world.state()
    assert abs(s.tilt_pitch) < math.radians(0.5) and abs(s.tilt_roll) < math.radians(0.5)
