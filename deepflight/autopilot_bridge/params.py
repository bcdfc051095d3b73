"""The autopilot's parameters: PX4 (or ArduCopter) names, types, defaults and limits.

MAVLink's PARAM_VALUE carries every value in a float field. PX4 packs an INT32 parameter
*bytewise* (the float's four bytes are the int32's bytes); ArduPilot casts it to float.
:class:`ParamStore` keeps each value as the exact 4 bytes it was set with, so a PARAM_SET
is echoed bit for bit.

Only parameters the simulated vehicle actually reads are listed, plus a few identity
parameters ground stations ask for.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

REAL32, INT32 = 9, 6  # MAV_PARAM_TYPE


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: int  # REAL32 or INT32
    default: float
    min: float
    max: float
    doc: str


PX4_PARAMS = (
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.0, 0.5, 50.0, "takeoff altitude above home, m (SPEC: policy altitude)"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.1, 60.0, "offboard loss timeout, s"),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm this long after landing, s (<0 off)"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0, "auto-disarm if armed this long without takeoff, s"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 5.0, 0.5, 5.0, "horizontal speed limit, m/s (this vehicle: 5)"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 3.0, "climb rate limit, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 3.0, "descent rate limit, m/s"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 0.5, 3.0, "takeoff climb rate, m/s"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.2, 1.5, "landing descent rate, m/s"),
    ParamSpec("MC_YAWRATE_MAX", REAL32, 114.0, 10.0, 114.0, "yaw rate limit, deg/s (airframe limit 2 rad/s)"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 1, 255, "system id"),
    ParamSpec("MAV_TYPE", INT32, 2, 0, 50, "MAV_TYPE_QUADROTOR"),
    ParamSpec("SYS_AUTOSTART", INT32, 10016, 0, 9999999, "airframe (SITL quad)"),
    ParamSpec("NAV_DLL_ACT", INT32, 0, 0, 6, "data link loss action (0: none)"),
    # RTL: PX4's defaults are 60 m and 30 m; this vehicle's ceiling is 50 m, its forest 6 m tall.
    ParamSpec("RTL_RETURN_ALT", REAL32, 30.0, 0.0, 50.0, "RTL: climb to this above home before returning, m"),
    ParamSpec("RTL_DESCEND_ALT", REAL32, 10.0, 0.0, 50.0, "RTL: descend to this above home, then land, m"),
    ParamSpec("RTL_MIN_DIST", REAL32, 10.0, 0.5, 100.0, "RTL: within this of home the return cone applies, m"),
    ParamSpec("RTL_CONE_ANG", INT32, 45, 0, 90, "RTL: return cone half angle, deg (0: no cone)"),
    ParamSpec("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0, "RTL: wait this long before landing, s (<0: never land)"),
    # Missions (AUTO.MISSION) and the geofence: PX4's defaults (navigator's and geofence's params).
    ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, 0.5, 5.0, "mission: horizontal speed on a leg, m/s"),
    ParamSpec("NAV_ACC_RAD", REAL32, 10.0, 0.05, 200.0, "mission: acceptance radius of an item that gives none, m"),
    ParamSpec("NAV_MC_ALT_RAD", REAL32, 0.8, 0.05, 10.0, "mission: altitude acceptance of a multicopter, m"),
    ParamSpec("GF_ACTION", INT32, 2, 0, 5, "geofence breach: 0 none, 1 warning, 2 Hold, 3 Return, 5 Land"),
)

COPTER_PARAMS = (
    ParamSpec("SYSID_THISMAV", INT32, 1, 1, 255, "system id"),
    ParamSpec("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0, "GUIDED: stop when no velocity command for this long, s"),
    ParamSpec("DISARM_DELAY", INT32, 10, 0, 127, "auto-disarm on the ground after this long, s"),
    ParamSpec("LAND_SPEED", INT32, 50, 30, 200, "final descent rate, cm/s"),
    ParamSpec("WPNAV_SPEED", REAL32, 500.0, 20.0, 500.0, "horizontal speed limit, cm/s"),
    ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 300.0, "climb rate limit, cm/s"),
    ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 300.0, "descent rate limit, cm/s"),
    ParamSpec("ATC_RATE_Y_MAX", REAL32, 114.0, 10.0, 114.0, "yaw rate limit, deg/s"),
    ParamSpec("FRAME_CLASS", INT32, 1, 0, 20, "quad"),
    ParamSpec("RTL_ALT", INT32, 1500, 200, 5000, "RTL: climb to this above home before returning, cm"),
    ParamSpec("RTL_CONE_SLOPE", REAL32, 3.0, 0.0, 10.0, "RTL: return cone slope (0: no cone)"),
    ParamSpec("RTL_LOIT_TIME", INT32, 5000, 0, 60000, "RTL: loiter this long above home before landing, ms"),
    # ArduCopter's defaults: fence types configured (altitude, circle, polygon), fence off.
    ParamSpec("FENCE_ENABLE", INT32, 0, 0, 1, "geofence enabled: an uploaded fence's breach takes FENCE_ACTION"),
    ParamSpec("FENCE_TYPE", INT32, 7, 0, 15, "fence types: 1 altitude, 2 circle, 4 polygon, 8 floor"),
    ParamSpec("FENCE_ACTION", INT32, 1, 0, 5, "fence breach: 0 report only, 1 RTL (or Land), 2 Land, 3/5 RTL, 4 brake"),
    # AUTO: the waypoint navigation's speed and the radius within which a waypoint is reached.
    ParamSpec("WPNAV_RADIUS", REAL32, 200.0, 5.0, 1000.0, "AUTO: a waypoint is reached within this, cm"),
)


def _f32_bytes(value: float) -> bytes:
    return struct.pack("<f", value)


class ParamStore:
    """Parameter values kept as the exact 4 wire bytes, with the personality's int encoding."""

    def __init__(self, specs, bytewise_ints: bool):
        self.specs = tuple(specs)
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self.bytewise_ints = bytewise_ints
        self._raw = {s.name: self._encode(s, s.default) for s in self.specs}

    def __len__(self) -> int:
        return len(self.specs)

    def _encode(self, spec: ParamSpec, value: float) -> bytes:
        if spec.type == INT32 and self.bytewise_ints:
            return struct.pack("<i", int(value))
        return _f32_bytes(int(value) if spec.type == INT32 else value)

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def spec(self, name: str) -> ParamSpec | None:
        i = self._index.get(name)
        return None if i is None else self.specs[i]

    def value(self, name: str) -> float:
        """The parameter's numeric value (an int for INT32)."""
        spec, raw = self.specs[self._index[name]], self._raw[name]
        if spec.type == INT32:
            return struct.unpack("<i", raw)[0] if self.bytewise_ints else int(struct.unpack("<f", raw)[0])
        return struct.unpack("<f", raw)[0]

    def wire(self, name: str):
        """(float field, param_type) as PARAM_VALUE carries it."""
        return struct.unpack("<f", self._raw[name])[0], self.specs[self._index[name]].type

    def set_wire(self, name: str, wire_value: float, wire_type: int):
        """Apply a PARAM_SET. Returns (ok, reason); on failure the old value stays."""
        spec = self.spec(name)
        if spec is None:
            return False, f"unknown parameter {name!r}"
        raw = _f32_bytes(wire_value)
        if spec.type == INT32:
            if self.bytewise_ints and wire_type == INT32:
                v = struct.unpack("<i", raw)[0]
            else:
                f = struct.unpack("<f", raw)[0]
                if not math.isfinite(f) or f != int(f):
                    return False, f"{name}: {f!r} is not an integer"
                v = int(f)
                raw = self._encode(spec, v)
        else:
            v = struct.unpack("<f", raw)[0]
            if not math.isfinite(v):
                return False, f"{name}: value must be finite"
        if not spec.min <= v <= spec.max:
            return False, f"{name}: {v:g} outside [{spec.min:g}, {spec.max:g}]"
        self._raw[name] = raw
        return True, ""
