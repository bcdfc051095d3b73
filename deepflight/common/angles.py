"""Angle wrapping: one home for the simulator (numpy arrays of bearings) and the MAVLink
side (scalar yaws). Python 3.6."""
import math


def wrap_pi(a):
    """``a`` (radians; a float or a numpy array) wrapped into [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
