"""The simulated world: a pybullet physics client with the ground and the quadrotor, the
camera's render client with the visible part of the forest, and the analytic laser. Shared by the Gymnasium environment
and the MAVLink SITL vehicle, so both fly the same physics.
"""
from __future__ import annotations

import numpy as np

from deepflight.common.clock import SimClock
from deepflight.sim import laser
from deepflight.sim._pybullet import connect_direct, p
from deepflight.sim.camera import ForestCamera, look_at
from deepflight.sim.camera_effects import CameraEffects
from deepflight.sim.config import CameraConfig, LaserConfig, VehicleConfig
from deepflight.sim.forest import Forest
from deepflight.sim.looks import PLAIN, Look
from deepflight.sim.vehicle import ControlCommand, Quadrotor, VehicleState

# The world keeps a numpy shortlist of cylinders near the vehicle and refreshes it after
# the vehicle has moved half this far, so per-tick work never scales with forest size.
_SHORTLIST_MARGIN_M = 6.0


class ForestWorld:
    def __init__(self, vehicle: VehicleConfig = VehicleConfig(), camera: CameraConfig = CameraConfig(),
                 laser_cfg: LaserConfig = LaserConfig(), clock: SimClock | None = None,
                 full_scene: bool = False):
        self.vehicle_cfg, self.camera_cfg, self.laser_cfg = vehicle, camera, laser_cfg
        self.clock = clock or SimClock()
        self.client = connect_direct()
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / vehicle.physics_hz, physicsClientId=c)
        ground = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.ground = p.createMultiBody(0, ground, -1, [0, 0, 0], physicsClientId=c)
        self.quad = Quadrotor(c, vehicle)
        self.camera = ForestCamera(camera, full_scene=full_scene)
        self.forest: Forest | None = None
        self.look: Look = PLAIN
        self._effects: CameraEffects | None = None
        self._shortlist = np.zeros(0, dtype=np.int64)
        self._shortlist_at = (np.inf, np.inf)
        self.ticks = 0

    @property
    def dt_s(self) -> float:
        return 1.0 / self.vehicle_cfg.physics_hz

    def reset(self, forest: Forest, x: float, y: float, z: float, yaw: float, forward_m_s: float = 0.0,
              look: Look = PLAIN) -> None:
        """A new episode: ``forest``, the vehicle at (x, y, z, yaw), and the camera in ``look``."""
        self.forest = forest
        if look != self.look or not look.plain:
            self.camera.set_look(look, forest.height_m)
        self.look = look
        self._effects = (None if look.camera.perfect else
                         CameraEffects(look.camera, look.seed or 0, self.camera.pixel_angle_rad))
        self.camera.set_forest(forest)
        self.quad.reset(x, y, z, yaw, forward_m_s)
        self._shortlist_at = (np.inf, np.inf)
        self.clock.reset()
        self.ticks = 0

    def step(self, command: ControlCommand, ticks: int = 1) -> None:
        """Advance the physics ``ticks`` controller/physics ticks under ``command``."""
        c, control = self.client, self.quad.apply_control
        for _ in range(ticks):
            control(command)
            p.stepSimulation(physicsClientId=c)
        self.ticks += ticks
        self.clock.advance(ticks * self.dt_s)

    def state(self) -> VehicleState:
        return self.quad.state(self.clock.now_s())

    def nearby(self, x: float, y: float) -> np.ndarray:
        """Indices of cylinders whose surface may be within sensor range of (x, y)."""
        sx, sy = self._shortlist_at
        if (x - sx) ** 2 + (y - sy) ** 2 > (_SHORTLIST_MARGIN_M / 2) ** 2:
            reach = max(self.laser_cfg.range_m, self.camera.reach_m + self.camera_cfg.forward_offset_m)
            self._shortlist = self.forest.near(x, y, reach + _SHORTLIST_MARGIN_M)
            self._shortlist_at = (x, y)
        return self._shortlist

    def laser_min_ranges(self, s: VehicleState):
        """(indices, per-cylinder smallest laser range) for the cylinders near the vehicle."""
        idx = self.nearby(s.x, s.y)
        f = self.forest
        return idx, laser.per_cylinder_min_range(self.laser_cfg, s.x, s.y, s.yaw, f.x[idx], f.y[idx], f.radius[idx])

    def laser_scan(self, s: VehicleState) -> np.ndarray:
        idx = self.nearby(s.x, s.y)
        f = self.forest
        return laser.scan(self.laser_cfg, s.x, s.y, s.yaw, f.x[idx], f.y[idx], f.radius[idx])

    def render(self, s: VehicleState) -> np.ndarray:
        """The forward camera's RGB image from state ``s``, in the episode's look (its camera
        effects included: call once per frame the camera delivers, in time order)."""
        lens, fwd = look_at(s.x, s.y, s.z, s.yaw, self.camera_cfg)
        self.camera.sync(lens[:2], s.yaw, self.nearby(s.x, s.y))
        rgb = self.camera.render(lens, fwd)
        if self._effects is not None:
            rgb = self._effects.apply(rgb, s.t_s, s.yaw_rate)
        return rgb

    def render_depth(self, s: VehicleState) -> np.ndarray:
        """Metric depth (m, ``inf`` for the sky) from the camera's pose in state ``s``: the
        ``depth`` sensor's truth, before its error model (:mod:`deepflight.sim.sensors`)."""
        lens, fwd = look_at(s.x, s.y, s.z, s.yaw, self.camera_cfg)
        self.camera.sync(lens[:2], s.yaw, self.nearby(s.x, s.y))
        return self.camera.render_depth(lens, fwd)

    def laser_scan_fast(self, s: VehicleState) -> np.ndarray:
        """:meth:`laser_scan`'s ranges by :func:`~deepflight.sim.laser.fast_scan`: the ``laser`` sensor's truth."""
        idx = self.nearby(s.x, s.y)
        f = self.forest
        return laser.fast_scan(self.laser_cfg, s.x, s.y, s.yaw, f.x[idx], f.y[idx], f.radius[idx])

    def close(self) -> None:
        self.camera.close()
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None
