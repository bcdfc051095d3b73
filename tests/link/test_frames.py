"""ENU/FLU <-> NED/FRD: golden values and round trips (SPEC §3)."""
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from deepflight.link import frames

finite = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)


def test_golden_vectors():
    assert frames.enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)  # east 1, north 2, up 3
    assert frames.flu_to_frd(1.0, 2.0, 3.0) == (1.0, -2.0, -3.0)


@pytest.mark.parametrize("yaw_enu, yaw_ned, heading", [
    (0.0, math.pi / 2, 90.0),  # facing east
    (math.pi / 2, 0.0, 0.0),  # facing north
    (math.pi, -math.pi / 2, 270.0),  # facing west
    (-math.pi / 2, -math.pi, 180.0),  # facing south
])
def test_golden_yaw(yaw_enu, yaw_ned, heading):
    assert frames.yaw_enu_to_ned(yaw_enu) == pytest.approx(yaw_ned)
    assert frames.heading_deg(yaw_enu) == pytest.approx(heading)


def test_yaw_rate_sign_flips():
    # FLU yaw rate > 0: counter-clockwise from above; FRD > 0: clockwise.
    assert frames.yaw_rate_flu_to_frd(0.4) == -0.4
    assert frames.yaw_rate_frd_to_flu(-0.4) == 0.4


def test_quaternion_of_pure_yaw():
    w, x, y, z = frames.euler_to_quaternion(0.0, 0.0, math.pi / 2)
    assert (w, x, y, z) == pytest.approx((math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))


@given(finite, finite, finite)
def test_vector_round_trips(a, b, c):
    assert frames.ned_to_enu(*frames.enu_to_ned(a, b, c)) == (a, b, c)
    assert frames.frd_to_flu(*frames.flu_to_frd(a, b, c)) == (a, b, c)


@given(angle)
def test_yaw_round_trip(yaw):
    back = frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw))
    assert abs(frames.wrap_pi(back - yaw)) < 1e-9
    assert 0.0 <= frames.heading_deg(yaw) < 360.0


@given(finite, finite, angle)
def test_heading_frame_round_trip(vx, vy, yaw):
    f, l = frames.world_to_heading(vx, vy, yaw)
    assert math.hypot(f, l) == pytest.approx(math.hypot(vx, vy), abs=1e-6)
    x2, y2 = frames.heading_to_world(f, l, yaw)
    assert (x2, y2) == pytest.approx((vx, vy), abs=1e-6)


def test_heading_frame_golden():
    # Facing north (ENU yaw pi/2), moving north is forward; moving east is to the right.
    assert frames.world_to_heading(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0))
    assert frames.world_to_heading(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, -1.0))


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-100, 100))
def test_geodetic_round_trip(n, e, d):
    lat, lon, alt = frames.ned_to_geodetic(n, e, d)
    assert frames.geodetic_to_ned(lat, lon, alt) == pytest.approx((n, e, d), abs=1e-4)


def test_geodetic_golden():
    o = frames.GeoOrigin()
    lat, lon, alt = frames.ned_to_geodetic(111.32, 0.0, -2.0)  # ~0.001 deg north, 2 m up
    assert lat - o.lat_deg == pytest.approx(0.001, rel=2e-3)
    assert lon == o.lon_deg and alt == o.alt_m + 2.0
