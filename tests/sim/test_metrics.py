import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from deepflight.sim.metrics import EncounterTracker, avoidance_rate, kaplan_meier


def test_kaplan_meier_golden_values():
    # crashes at 2 and 5 m; censored (truncated) at 3 m; one flies 10 m without crashing
    km = kaplan_meier([2, 3, 5, 10], [True, False, True, False], [1, 2, 4, 5, 10])
    assert km[1] == 1.0
    assert km[2] == pytest.approx(3 / 4)
    assert km[4] == pytest.approx(3 / 4)  # censoring is no crash
    assert km[5] == pytest.approx(3 / 4 * 1 / 2)  # 2 still at risk at 5 m, one crashes
    assert km[10] == pytest.approx(3 / 8)


def test_censored_episodes_are_not_successes():
    # everyone crashes at 4 m but one truncated at 1 m: S(4) = 0, not 1/4
    assert kaplan_meier([1, 4, 4, 4], [False, True, True, True], [4])[4] == 0.0


@given(st.lists(st.tuples(st.floats(0.1, 100), st.booleans()), min_size=1, max_size=50))
def test_kaplan_meier_is_a_non_increasing_probability(eps):
    d, e = zip(*eps)
    km = kaplan_meier(d, e, range(1, 101))
    vals = [km[x] for x in range(1, 101)]
    assert all(0.0 <= v <= 1.0 for v in vals)
    assert all(a >= b for a, b in zip(vals, vals[1:]))


def test_each_approach_counts_once_with_hysteresis():
    t = EncounterTracker(2.0)
    idx = np.array([7])
    for r in [3.0, 1.9, 1.8, 2.1, 1.95, 2.1]:  # one approach, skimming the boundary
        t.update(idx, np.array([r]))
    assert t.count == 1
    t.update(idx, np.array([2.5]))  # left the zone for real
    t.update(idx, np.array([1.5]))  # second approach
    assert t.count == 2
    t.update(np.array([7, 8]), np.array([1.5, 1.0]))  # a second obstacle
    assert t.count == 3


def test_avoidance_rate():
    assert avoidance_rate(49, 93) == pytest.approx(0.473, abs=1e-3)
    assert avoidance_rate(0, 0) == 1.0
