"""Flying toward a goal point: its distance and bearing from a pose, the autopilot's turn
toward it, and the fixed rule by which a Q-network's choice leans toward it.

One home for the goal task's math (SPEC §1 "goal task"): the simulator's ``info``, the
straight-to-goal baseline and the learned policy with a goal all use it, and so can the
onboard runner when it flies a mission's legs. Pure numpy, Python 3.6.

The autopilot's turn. Each action ``a`` (yaw rate ``ω_a``) held for ``TURN_HORIZON_S``
would turn the heading by ``ω_a · T``; the bearing error it removes is
``removed(a) = |β| − |wrap(β − ω_a · T)|`` (radians, ``β`` the goal's bearing, FLU: > 0 left).
Straight-to-goal flies the action that removes the most: ``T = 1 s`` makes the turn
proportional (the goal ahead within a second; full rate from 0.8 rad off).

The rule over Q-values. The actions *toward* the goal are those that remove some of the
error (``removed(a) > 0``) and the autopilot's own action (straight when the goal is ahead).
The policy with a goal flies ``argmax_a Q(a) + w · |β| · toward(a)``: every turn toward the
goal gets the same bonus, growing with how far off the goal is, so the goal picks the
direction and the network, among the turns that way, how hard (or, where its Q-values say a
turn that way costs more than the bonus, something else: it avoids). ``w = 0`` is the
network alone. ``w`` is in Q units per radian and depends on the network's scale: the
shipped one prefers flying straight by 1.6 to 3.3 over a turn where nothing is near, and at
``w = 2`` a goal 90° off gives the turns toward it 3.1. docs/missions.md gives the weights
measured for it, and why this rule rather than others.
"""
import math

import numpy as np

from deepflight.common.actions import N_ACTIONS, yaw_rate_of
from deepflight.common.angles import wrap_pi

TURN_HORIZON_S = 1.0  # the turn an action is credited with: its yaw rate held this long
# The rule's weight for the shipped model (models/dqn.ts), Q units per radian: measured in
# docs/missions.md (benchmarks/missions.py --weights).
DEFAULT_WEIGHT = 2.0
# A tie between two actions (equal error removed) goes to the gentler turn: a bonus smaller
# than any difference the rule is meant to make.
_GENTLE = 1e-6

YAW_RATES_RAD_S = np.array([yaw_rate_of(a) for a in range(N_ACTIONS)])


def goal_relative(x, y, yaw, goal_x, goal_y):
    """(distance in metres, bearing in radians) of the goal from pose (x, y, yaw) (ENU world,
    yaw from +x counter-clockwise); the bearing is FLU, relative to the heading, > 0 to the
    left, in [-π, π)."""
    dx, dy = goal_x - x, goal_y - y
    return math.hypot(dx, dy), float(wrap_pi(math.atan2(dy, dx) - yaw))


def heading_error_removed(bearing_rad, yaw_rates_rad_s=YAW_RATES_RAD_S, horizon_s=TURN_HORIZON_S):
    """Per action, how much of the goal's bearing error (radians) its yaw rate held for
    ``horizon_s`` removes; negative for a turn away."""
    turn = np.asarray(yaw_rates_rad_s, dtype=float) * horizon_s
    return abs(bearing_rad) - np.abs(wrap_pi(bearing_rad - turn)) - _GENTLE * np.abs(turn)


def check_weight(weight):
    """``weight`` as a float, or ValueError: it must be finite and >= 0."""
    w = float(weight)
    if not math.isfinite(w) or w < 0:
        raise ValueError("goal weight {!r} must be a finite number >= 0 (Q units per radian)".format(weight))
    return w


def toward_goal_action(bearing_rad):
    """The straight-to-goal autopilot's action: the turn that removes the most bearing error in
    ``TURN_HORIZON_S``, blind to obstacles."""
    return int(np.argmax(heading_error_removed(bearing_rad)))


def toward_goal(bearing_rad):
    """Per action, whether it turns toward the goal: it removes some bearing error in
    ``TURN_HORIZON_S``, or it is the autopilot's action (straight with the goal ahead)."""
    removed = heading_error_removed(bearing_rad)
    # > 1e-9, not > 0: straight removes nothing, whatever the rounding of the wrap says
    return (removed > 1e-9) | (np.arange(N_ACTIONS) == int(np.argmax(removed)))


def goal_scores(q_values, bearing_rad, weight):
    """The rule's score of each action: ``q_values[a] + weight · |β| · toward(a)`` (float64)."""
    q = np.asarray(q_values, dtype=float)
    if q.shape != YAW_RATES_RAD_S.shape:
        raise ValueError("q_values must hold {} values, got shape {}".format(N_ACTIONS, q.shape))
    return q + check_weight(weight) * abs(bearing_rad) * toward_goal(bearing_rad)


def goal_action(q_values, bearing_rad, weight):
    """The action of the rule above: the argmax of :func:`goal_scores`."""
    return int(np.argmax(goal_scores(q_values, bearing_rad, weight)))
