"""SYS_STATUS's geofence bits as each autopilot sets them (issue 11).

MAVProxy said "fence breach" on connecting to the ArduPilot personality: it starts believing
the fence healthy and announces a breach as soon as SYS_STATUS shows the health bit clear.
ArduCopter sets that bit whenever no fence is breached (and the present bit while fence
types are configured, the enabled bit while FENCE_ENABLE is on); PX4 reports no geofence
component at all. Over real UDP against ``deepflight sitl``, with the ground station's rule
replayed on what arrives.
"""
import pytest
from pymavlink.dialects.v20 import common as M

FENCE = M.MAV_SYS_STATUS_GEOFENCE
INT32 = M.MAV_PARAM_TYPE_INT32


def _fence_bits(m):
    return (bool(m.onboard_control_sensors_present & FENCE), bool(m.onboard_control_sensors_enabled & FENCE),
            bool(m.onboard_control_sensors_health & FENCE))


def _ground_station_says(statuses):
    """What MAVProxy's fence module announces for these SYS_STATUS messages, starting as it
    does (not present, not enabled, healthy) and speaking on every change."""
    present, enabled, healthy, said = False, False, True, []
    for m in statuses:
        p, e, h = _fence_bits(m)
        if p != present:
            said.append("fence present" if p else "fence removed")
        if e != enabled:
            said.append("fence enabled" if e else "fence disabled")
        if h != healthy:
            said.append("fence OK" if h else "fence breach")
        present, enabled, healthy = p, e, h
    return said


def _statuses(c, n=3):
    out = []
    for _ in range(n):
        m = c.recv("SYS_STATUS", timeout=10)
        assert m is not None, "no SYS_STATUS"
        out.append(m)
    return out


@pytest.mark.slow
def test_ardupilot_reports_the_fence_present_and_healthy(vehicle_factory):
    v, c = vehicle_factory("--autopilot", "ardupilot")
    statuses = _statuses(c)
    assert all(_fence_bits(m) == (True, False, True) for m in statuses), [_fence_bits(m) for m in statuses]
    said = _ground_station_says(statuses)
    assert "fence breach" not in said and said == ["fence present"], said
    # FENCE_ENABLE = 1 (ArduPilot casts integers to float on the wire): enabled, still healthy.
    c.mav.param_set_send(1, 1, b"FENCE_ENABLE", 1.0, INT32)
    echo = c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "FENCE_ENABLE")
    assert echo is not None and echo.param_value == 1.0
    c.drain()
    later = _statuses(c, 2)
    assert all(_fence_bits(m) == (True, True, True) for m in later), [_fence_bits(m) for m in later]
    assert "fence breach" not in _ground_station_says(statuses + later)
    # FENCE_TYPE = 0: no fence configured, so not present and not enabled; healthy all the same.
    c.mav.param_set_send(1, 1, b"FENCE_TYPE", 0.0, INT32)
    assert c.recv("PARAM_VALUE", cond=lambda m: m.param_id == "FENCE_TYPE" and m.param_value == 0.0) is not None
    c.drain()
    none = _statuses(c, 2)
    assert all(_fence_bits(m) == (False, False, True) for m in none), [_fence_bits(m) for m in none]


@pytest.mark.slow
def test_px4_reports_no_geofence_component(vehicle_factory):
    v, c = vehicle_factory()
    statuses = _statuses(c)
    assert all(_fence_bits(m) == (False, False, False) for m in statuses), [_fence_bits(m) for m in statuses]
    # the other sensors stay as they were: present, enabled and healthy
    gps = M.MAV_SYS_STATUS_SENSOR_GPS
    assert all(m.onboard_control_sensors_health & gps and m.onboard_control_sensors_present & gps
               for m in statuses)
