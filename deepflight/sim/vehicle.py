"""The quadrotor: a rigid body in pybullet under a velocity / yaw-rate PID controller.

The controller runs at the physics rate (240 Hz, paper III-B). Each tick it turns the
commanded body-frame velocity (forward, left), altitude or climb rate, and yaw rate into
a force through the centre of mass (the collective thrust vector: gravity compensation
plus PI velocity control, acceleration-limited) and a torque (P on yaw rate, PD holding
roll and pitch level). The body therefore stays level and the forward camera looks at
the horizon, as a gimbal-stabilised camera would.

Frames: ENU world, FLU body (REP-103); yaw > 0 is counter-clockwise seen from above.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from deepflight.sim._pybullet import p
from deepflight.sim.config import VehicleConfig

GRAVITY_M_S2 = 9.81
_INTEGRATE_BELOW_M_S = 0.05


@dataclass(frozen=True)
class ControlCommand:
    """What the controller tracks. ``altitude_m`` set: hold it; ``None``: track ``up_m_s``."""

    forward_m_s: float = 0.0
    left_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    altitude_m: float | None = None
    up_m_s: float = 0.0


@dataclass(frozen=True)
class VehicleState:
    """Kinematic state in the ENU world frame; rates in the FLU body frame."""

    t_s: float
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    vx: float
    vy: float
    vz: float
    roll_rate: float
    pitch_rate: float
    yaw_rate: float
    # The roll and pitch a real airframe flies at for the thrust vector the controller applies
    # (FLU: pitch > 0 nose down, as accelerating forward). This body stays level, as the
    # gimbal-stabilised camera does; the autopilot's ATTITUDE telemetry reports the airframe.
    tilt_roll: float = 0.0
    tilt_pitch: float = 0.0

    @property
    def forward_speed_m_s(self) -> float:
        return self.vx * math.cos(self.yaw) + self.vy * math.sin(self.yaw)

    @property
    def left_speed_m_s(self) -> float:
        return -self.vx * math.sin(self.yaw) + self.vy * math.cos(self.yaw)


def _clip(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v


class Quadrotor:
    """A Matrice-100-like rigid body and its controller, living in a pybullet client."""

    def __init__(self, client: int, cfg: VehicleConfig):
        self.cfg = cfg
        self._client = client
        hx, hy, hz = (s / 2 for s in cfg.size_m)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=client)
        # No visual shape: the forward camera sits inside the airframe and must not see it.
        self.body = p.createMultiBody(cfg.mass_kg, col, -1, [0, 0, 1], physicsClientId=client)
        p.changeDynamics(self.body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)
        m = cfg.mass_kg
        self._inertia = (m / 12 * (4 * hy * hy + 4 * hz * hz), m / 12 * (4 * hx * hx + 4 * hz * hz),
                         m / 12 * (4 * hx * hx + 4 * hy * hy))
        self._dt = 1.0 / cfg.physics_hz
        self.armed = True
        self._int_f = 0.0
        self._int_l = 0.0
        self._tilt = (0.0, 0.0)

    def reset(self, x: float, y: float, z: float, yaw: float, forward_m_s: float = 0.0) -> None:
        c = self._client
        p.resetBasePositionAndOrientation(self.body, [x, y, z], p.getQuaternionFromEuler([0, 0, yaw]),
                                          physicsClientId=c)
        p.resetBaseVelocity(self.body, [forward_m_s * math.cos(yaw), forward_m_s * math.sin(yaw), 0],
                            [0, 0, 0], physicsClientId=c)
        self._int_f = self._int_l = 0.0
        self._tilt = (0.0, 0.0)

    def state(self, t_s: float) -> VehicleState:
        c = self._client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=c)
        roll, pitch, yaw = p.getEulerFromQuaternion(orn)
        # Angular velocity from world to body axes (level flight: nearly identical).
        cy, sy = math.cos(yaw), math.sin(yaw)
        wx_b = cy * ang[0] + sy * ang[1]
        wy_b = -sy * ang[0] + cy * ang[1]
        return VehicleState(t_s, pos[0], pos[1], pos[2], roll, pitch, yaw, lin[0], lin[1], lin[2],
                            wx_b, wy_b, ang[2], *self._tilt)

    def apply_control(self, cmd: ControlCommand) -> None:
        """One controller tick: compute and apply force and torque for the next physics step."""
        if not self.armed:
            self._int_f = self._int_l = 0.0
            self._tilt = (0.0, 0.0)
            return
        c, cfg, body = self._client, self.cfg, self.body
        pos, (qx, qy, qz, qw) = p.getBasePositionAndOrientation(body, physicsClientId=c)
        lin, ang = p.getBaseVelocity(body, physicsClientId=c)
        roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        cy, sy = math.cos(yaw), math.sin(yaw)

        # Horizontal velocity loop in the heading frame (PI, integrator clamped).
        v_f, v_l = lin[0] * cy + lin[1] * sy, -lin[0] * sy + lin[1] * cy
        e_f, e_l = cmd.forward_m_s - v_f, cmd.left_m_s - v_l
        # Integrate only near the setpoint, so a speed-up from hover does not wind up.
        if abs(e_f) < _INTEGRATE_BELOW_M_S:
            self._int_f = _clip(self._int_f + e_f * self._dt, 1.0)
        if abs(e_l) < _INTEGRATE_BELOW_M_S:
            self._int_l = _clip(self._int_l + e_l * self._dt, 1.0)
        # Feed-forward of the heading frame's rotation: holding the body-frame velocity while
        # yawing at w needs a centripetal w x v (a_f = -w v_l, a_l = +w v_f).
        a_f = cfg.kp_vel * e_f + cfg.ki_vel * self._int_f - ang[2] * v_l
        a_l = cfg.kp_vel * e_l + cfg.ki_vel * self._int_l + ang[2] * v_f
        a_norm = math.hypot(a_f, a_l)
        if a_norm > cfg.max_accel_m_s2:
            a_f, a_l = a_f * cfg.max_accel_m_s2 / a_norm, a_l * cfg.max_accel_m_s2 / a_norm

        # Vertical: altitude -> climb rate -> acceleration.
        if cmd.altitude_m is not None:
            vz_cmd = _clip(cfg.kp_alt * (cmd.altitude_m - pos[2]), cfg.max_climb_m_s)
        else:
            vz_cmd = _clip(cmd.up_m_s, cfg.max_climb_m_s)
        m = cfg.mass_kg
        a_up = cfg.kp_climb * (vz_cmd - lin[2]) + GRAVITY_M_S2
        force = (m * (a_f * cy - a_l * sy), m * (a_f * sy + a_l * cy), m * a_up)
        lift = max(a_up, 0.1 * GRAVITY_M_S2)
        self._tilt = (-math.atan2(a_l, lift), math.atan2(a_f, lift))
        p.applyExternalForce(body, -1, force, pos, p.WORLD_FRAME, physicsClientId=c)
        ixx, iyy, izz = self._inertia
        yaw_rate_cmd = _clip(cmd.yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)
        # Roll and pitch are held level about the body's own axes: the PD acts on the body
        # rates and its torque is turned back into the world frame by the heading. (Acting on
        # world-frame axes, as before, turned the pitch loop into positive feedback at headings
        # beyond ±90°: a vehicle that left the ground there tumbled, and its Euler yaw flipped.)
        w_roll, w_pitch = cy * ang[0] + sy * ang[1], -sy * ang[0] + cy * ang[1]
        t_roll = ixx * (-cfg.kp_att * roll - cfg.kd_att * w_roll)
        t_pitch = iyy * (-cfg.kp_att * pitch - cfg.kd_att * w_pitch)
        torque = (cy * t_roll - sy * t_pitch, sy * t_roll + cy * t_pitch,
                  izz * cfg.kp_yaw_rate * (yaw_rate_cmd - ang[2]))
        p.applyExternalTorque(body, -1, torque, p.WORLD_FRAME, physicsClientId=c)
