"""The way-round distance the privileged planner steers a mission by (sim/route.py)."""
import math

import numpy as np
import pytest

from deepflight.sim.forest import scripted_forest
from deepflight.sim.route import RouteField


def _wall_with_a_gap():
    # cylinders across x = 10 m from y = -12 to 12, but for a gap around y = 3
    return scripted_forest([(10.0, y, 0.5) for y in np.arange(-12.0, 12.5, 1.5) if abs(y - 3.0) > 2.0], 6.0)


def test_the_way_round_goes_through_the_gap_and_is_no_shorter_than_the_straight_line():
    field = RouteField(_wall_with_a_gap(), (20.0, -4.0), (0.0, 0.0, 0.0), clearance_m=0.9, arrival_m=2.0)
    # the shortest way keeping 0.9 m from every surface passes the gap's edge, 1.4 m from (10, 0)
    via_gap = math.hypot(10.0, 1.4) + math.hypot(10.0, 5.4) - 2.0
    d = float(field(0.0, 0.0))
    assert via_gap <= d <= 1.04 * via_gap  # the 16-neighbour grid's length: 2.7 % above, and a cell
    assert d > math.hypot(20.0, 4.0) - 2.0 + 1.0
    # just before the wall, opposite the goal, it is farther than in the gap
    assert float(field(9.0, -4.0)) > float(field(9.0, 3.0)) + 5.0
    assert float(field(20.0, -4.0)) == 0.0 and float(field(21.0, -4.0)) == 0.0  # the arrival circle
    # outside its box: the straight line
    assert float(field(200.0, 0.0)) == pytest.approx(math.hypot(180.0, 4.0))
    assert field.covers(0.0, 0.0, 4.9) and not field.covers(0.0, 0.0, 20.0)


def test_a_goal_inside_a_cylinders_clearance_is_still_reached_from_around_it():
    field = RouteField(scripted_forest([(20.0, 0.0, 0.5)], 6.0), (20.0, 0.2), (0.0, 0.0, 0.0),
                       clearance_m=2.0, arrival_m=1.0)
    d = float(field(0.0, 0.0))
    assert math.isfinite(d) and 17.0 < d < 20.5
