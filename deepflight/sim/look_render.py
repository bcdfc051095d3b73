"""Shading a drawn look (:mod:`deepflight.sim.looks`) onto the camera's render, per pixel.

pybullet's TinyRenderer is asked for two things only in a textured look: the depth buffer and
the segmentation mask of the visible cylinders (:class:`~deepflight.sim.camera.ForestCamera` keeps that part exact
and fast). Everything else is computed here, in numpy, from the pixel rays:

* a cylinder pixel: its depth gives the 3D point, and pybullet's segmentation mask the trunk
  it belongs to; (arc length around the trunk, height) index the trunk's
  texture, each trunk turned by its own offset so no two look alike; the light shades it
  with Blinn-Phong (ambient + diffuse · n·l + specular · (n·h)^16) in the light's colour;
* a background pixel whose ray points down: its ray meets the ground plane; the ground
  texture tiles the world; a shadow map of the episode (every cylinder's shadow, a capsule
  from its foot away from the light, ``height / tan(elevation)`` long, rasterized once per
  episode at :data:`SHADOW_CELL_M`) darkens it by the look's shadow strength;
* a ray pointing up: the sky texture, indexed by azimuth and elevation (the sky turns
  with the heading, as a real one does); the sky is not lit.

The pixel rays include the look's field-of-view error and mount tilt; the projection and
view matrices pybullet renders with are built from the same numbers
(:meth:`ForestCamera.set_look`), so depth and rays agree pixel for pixel.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from deepflight.sim.forest import Forest
from deepflight.sim.looks import Look
from deepflight.sim.textures import Texture

SHADOW_CELL_M = 0.08  # shadow-map cell: a camera pixel covers more than this beyond 6 m
_SPECULAR_POWER = 16.0
_SKY_PERIOD = (math.pi / 2, 2 * math.pi)  # (elevation, azimuth) radians: one tile the whole sky
_TRUNK_OFFSET_M = 0.6180339887  # golden-ratio turns between trunks' texture offsets


class LookShader:
    """The per-episode state of a textured look: textures, light, shadow map, pixel rays."""

    def __init__(self, look: Look, rays_cam: np.ndarray, pixel_angle_rad: float, tilt_rad: float,
                 near_m: float, far_m: float, cylinder_height_m: float, cylinder_radius_m: float):
        """``rays_cam``: (H, W, 3) pixel rays in the level camera frame (forward, left, up),
        forward component 1 before the tilt."""
        self.look = look
        self.near, self.far = near_m, far_m
        self.pixel_angle = pixel_angle_rad
        li = look.light
        self.light_dir = np.asarray(li.direction, np.float32)
        self.light_rgb = np.asarray(li.color, np.float32)
        circumference = 2 * math.pi * cylinder_radius_m
        c, g, s = look.cylinder, look.ground, look.sky
        self.trunk = Texture.of(c.family, c.color, c.contrast, c.scale_m, c.pattern_seed,
                                (cylinder_height_m, circumference))
        tile = 4 * g.scale_m
        self.ground = Texture.of(g.family, g.color, g.contrast, g.scale_m, g.pattern_seed, (tile, tile))
        self.sky = Texture.of(s.family, s.color, s.contrast, s.scale_m / 4, s.pattern_seed, _SKY_PERIOD)
        # Every pixel's ray at yaw 0 (tilt included), forward component 1 along the optical
        # axis; a frame turns them by its yaw. What does not change with yaw is kept: each
        # ray's length, elevation, azimuth at yaw 0, and the ground footprint per metre.
        h, w = rays_cam.shape[:2]
        self.shape = (h, w)
        f, l, u = (rays_cam[..., i].reshape(-1).astype(np.float64) for i in range(3))
        ct, st = math.cos(tilt_rad), math.sin(tilt_rad)
        self._rx0 = (ct * f - st * u).astype(np.float32)
        self._ry0 = l.astype(np.float32)
        self._rz = (st * f + ct * u).astype(np.float32)
        self._norm = np.sqrt(self._rx0 ** 2 + self._ry0 ** 2 + self._rz ** 2)
        self._down = self._rz < 0
        self._az0 = np.arctan2(self._ry0, self._rx0)
        self._el = np.arctan2(self._rz, np.hypot(self._rx0, self._ry0))
        with np.errstate(divide="ignore"):
            self._t_per_m = np.where(self._down, -1.0 / np.minimum(self._rz, -1e-9), 0.0).astype(np.float32)
        self._foot_per_t = (self._norm * pixel_angle_rad / np.maximum(-self._rz / self._norm, 0.05)).astype(np.float32)
        self._sky_foot = np.full(h * w, pixel_angle_rad, np.float32)
        sin_el = float(self.light_dir[2])
        self._ground_sun = li.diffuse * max(sin_el, 0.0)
        self._shadow = None  # (map uint8, x0, y0) for the forest set, if the look casts shadows
        self.cylinder_height = cylinder_height_m

    def set_forest(self, forest: Forest) -> None:
        self._shadow = None
        strength = self.look.light.shadow_strength
        if strength <= 0 or len(forest) == 0:
            return
        d = self.light_dir
        reach = self.cylinder_height / max(math.tan(math.asin(float(d[2]))), 1e-3)
        horiz = d[:2] / max(float(np.hypot(d[0], d[1])), 1e-9)
        tail = -horiz * reach  # the shadow falls away from the light
        r = float(forest.radius.max())
        x0 = float(forest.x.min()) - reach - r - 1
        y0 = float(forest.y.min()) - reach - r - 1
        x1 = float(forest.x.max()) + reach + r + 1
        y1 = float(forest.y.max()) + reach + r + 1
        nx, ny = int((x1 - x0) / SHADOW_CELL_M) + 1, int((y1 - y0) / SHADOW_CELL_M) + 1
        canvas = np.zeros((ny, nx), np.uint8)
        shift = 4  # cv2's sub-pixel bits
        scale = (1 << shift) / SHADOW_CELL_M
        for x, y, rad in zip(forest.x.tolist(), forest.y.tolist(), forest.radius.tolist()):
            a = (int((x - x0) * scale), int((y - y0) * scale))
            b = (int((x + tail[0] - x0) * scale), int((y + tail[1] - y0) * scale))
            cv2.line(canvas, a, b, 255, thickness=max(1, int(round(2 * rad / SHADOW_CELL_M))),
                     lineType=cv2.LINE_8, shift=shift)
        self._shadow = (canvas, x0, y0)

    def compose(self, depth: np.ndarray, owner: np.ndarray, lens, yaw: float, forest: Forest) -> np.ndarray:
        """RGB uint8 (H, W, 3) of the look from the depth buffer of the visible cylinders and
        the cylinder that owns each pixel (``owner``, -1 for background)."""
        h, w = self.shape
        li = self.look.light
        out = np.empty((h * w, 3), np.float32)
        d = depth.reshape(-1)
        owner = owner.reshape(-1)
        background = owner < 0
        lx, ly, lz = (float(v) for v in lens)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # -- cylinders -----------------------------------------------------------------
        cyl = np.flatnonzero(~background)
        if cyl.size:
            rx0, ry0, rz = self._rx0[cyl], self._ry0[cyl], self._rz[cyl]
            rx, ry = cy * rx0 - sy * ry0, sy * rx0 + cy * ry0
            # OpenGL depth -> distance along the optical axis, the rays' unit component
            z_ndc = 2.0 * d[cyl] - 1.0
            z_eye = 2.0 * self.near * self.far / (self.far + self.near - z_ndc * (self.far - self.near))
            px, py, pz = lx + rx * z_eye, ly + ry * z_eye, lz + rz * z_eye
            which = owner[cyl]
            ox, oy, rk = px - forest.x[which], py - forest.y[which], forest.radius[which]
            ang = np.arctan2(oy, ox)
            nx, ny = np.cos(ang), np.sin(ang)
            inv = 1.0 / self._norm[cyl]
            vx, vy, vz = rx * inv, ry * inv, rz * inv  # unit view rays
            ndv = np.abs(nx * vx + ny * vy)
            foot = z_eye * self._norm[cyl] * self.pixel_angle / np.maximum(ndv, 0.15)
            u_m = ang * rk + (which % 97) * (_TRUNK_OFFSET_M * self.trunk.period_m[1])
            albedo = self.trunk.sample(pz, u_m, foot).astype(np.float32)
            lx_, ly_, lz_ = (float(c) for c in self.light_dir)
            ndl = np.maximum(nx * lx_ + ny * ly_, 0.0)
            hx, hy, hz = lx_ - vx, ly_ - vy, lz_ - vz  # Blinn's half vector, unnormalized
            ndh = np.maximum(nx * hx + ny * hy, 0.0) / np.sqrt(hx * hx + hy * hy + hz * hz + 1e-12)
            spec = np.where(ndl > 0, ndh ** _SPECULAR_POWER, 0.0) * (255.0 * li.specular)
            out[cyl] = (albedo * (li.ambient + li.diffuse * ndl)[:, None] + spec[:, None]) * self.light_rgb
        # -- ground (matte: ambient and diffuse, no highlight) ---------------------------
        gnd = np.flatnonzero(background & self._down) if lz > 0 else np.zeros(0, np.intp)
        if gnd.size:
            rx0, ry0 = self._rx0[gnd], self._ry0[gnd]
            t = lz * self._t_per_m[gnd]
            gx, gy = lx + t * (cy * rx0 - sy * ry0), ly + t * (sy * rx0 + cy * ry0)
            albedo = self.ground.sample(gy, gx, t * self._foot_per_t[gnd]).astype(np.float32)
            light = li.ambient + self._ground_sun
            if self._shadow is not None:
                canvas, x0, y0 = self._shadow
                ix = np.floor((gx - x0) * (1.0 / SHADOW_CELL_M)).astype(np.intp)
                iy = np.floor((gy - y0) * (1.0 / SHADOW_CELL_M)).astype(np.intp)
                inside = (ix >= 0) & (iy >= 0) & (ix < canvas.shape[1]) & (iy < canvas.shape[0])
                dark = np.zeros(gnd.size, np.float32)
                dark[inside] = canvas[iy[inside], ix[inside]] * (self._ground_sun * li.shadow_strength / 255.0)
                light = light - dark
                out[gnd] = albedo * (np.asarray(light, np.float32)[:, None] * self.light_rgb)
            else:
                out[gnd] = albedo * (light * self.light_rgb)
        # -- sky -----------------------------------------------------------------------
        sky = np.flatnonzero(background & ~self._down) if lz > 0 else np.flatnonzero(background)
        if sky.size:
            out[sky] = self.sky.sample(np.maximum(self._el[sky], 0.0), self._az0[sky] + yaw, self._sky_foot[sky])
        return np.clip(out, 0.0, 255.0).astype(np.uint8).reshape(h, w, 3)
