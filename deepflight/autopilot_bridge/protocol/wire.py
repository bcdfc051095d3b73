"""Small helpers for numbers as MAVLink carries them, shared by the protocol's parts."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink


def f(v) -> float:
    """A wire number as float (NaN stays NaN)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def i16(v: float) -> int:
    return int(max(-32767, min(32767, round(v))))


def json_num(v: float):
    return v if math.isfinite(v) else str(v)
