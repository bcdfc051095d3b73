import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from deepflight.sim.config import RewardConfig
from deepflight.sim.reward import is_crash, reward


@pytest.mark.parametrize("d, expected", [
    (30.0, 0.25), (2.0001, 0.25),  # beyond 2.0 m
    (2.0, 0.0),  # the zone starts at 0 ...
    (1.375, -2.5),  # ... halfway ...
    (0.75, -5.0),  # ... down to -5 at 0.75 m
    (0.7499, -10.0), (0.0, -10.0),  # crash
])
def test_golden_values(d, expected):
    assert reward(d) == pytest.approx(expected, abs=1e-9)


@given(st.floats(0.75, 2.0), st.floats(0.75, 2.0))
def test_linear_and_monotone_inside_the_zone(a, b):
    lo, hi = min(a, b), max(a, b)
    assert reward(lo) <= reward(hi)
    assert reward(a) == pytest.approx(-5.0 * (2.0 - a) / 1.25, abs=1e-9)


@given(st.floats(0.0, 100.0))
def test_bounded_and_crash_consistent(d):
    r = reward(d)
    assert -10.0 <= r <= 0.25
    assert is_crash(d) == (r == -10.0)


def test_nan_is_rejected():
    with pytest.raises(ValueError):
        reward(math.nan)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="crash_distance_m"):
        RewardConfig(crash_distance_m=3.0)
