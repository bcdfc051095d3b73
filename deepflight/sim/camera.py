"""The forward camera: pybullet's TinyRenderer over a pool of cylinder bodies in a client of its own.

Rendering cost grows with every body drawn (measured on 2 cores: ~2 ms for 60 cylinders,
~13 ms for 750), so the forest never enters pybullet whole. Each frame:

1. the cylinders within ``range_m`` of the lens whose bearing falls inside the field of
   view are found in numpy;
2. of those, only the ones that some pixel column can actually see are kept: cylinders
   are vertical and equally tall, and the camera is level, so a nearer cylinder hides a
   farther one over the whole column it covers. One horizontal ray per column (with a
   small silhouette margin for the renderer's tessellation) decides visibility;
3. pool bodies are moved onto the visible cylinders; spare bodies are made fully
   transparent, which TinyRenderer skips at no cost;
4. background pixels (depth at the far plane) become sky or ground by the direction of
   their ray: an infinite flat ground of one colour, with no clipping line at 30 m.

That is the ``plain`` look. A drawn look (:meth:`ForestCamera.set_look`, :mod:`deepflight.sim.looks`)
changes the projection by its field-of-view error and the view by its mount tilt, and hands
the depth buffer and the segmentation mask to :class:`~deepflight.sim.look_render.LookShader`, which textures and
lights every pixel. A tilted camera's pixel columns are no longer vertical planes, so the
column test widens its silhouettes by the largest azimuth by which a pixel strays from its
column's (``_column_slack``); the same test checks it exact for drawn looks too.

``tests/sim/test_camera.py`` checks that the culled image equals a render of every
cylinder in range, pixel for pixel.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from deepflight.sim._pybullet import connect_direct, p
from deepflight.sim.config import CameraConfig
from deepflight.sim.forest import Forest
from deepflight.sim.look_render import LookShader
from deepflight.sim.looks import PLAIN, Look
from deepflight.common.angles import wrap_pi

_LIGHT_DIR = [0.4, 0.3, 1.0]
# Renderer silhouettes deviate from the true circle by the tessellation; with one ray
# through each column's sample point these margins keep every cylinder that could cover a
# pixel (checked against full renders of ~1200 random views).
_HIT_MARGIN = 1.10
_OCCLUDER_MARGIN = 0.90


def look_at(x: float, y: float, z: float, yaw: float, cfg: CameraConfig):
    """Lens position and unit forward vector for a level body at (x, y, z, yaw)."""
    fx, fy = math.cos(yaw), math.sin(yaw)
    return (x + cfg.forward_offset_m * fx, y + cfg.forward_offset_m * fy, z), (fx, fy)


class ForestCamera:
    """Renders RGB frames of a :class:`Forest` from the vehicle's pose."""

    def __init__(self, cfg: CameraConfig, full_scene: bool = False):
        self.cfg = cfg
        # A render-only pybullet client: it holds nothing but the visible cylinders, so the
        # physics never steps the pool and the renderer never sees ground or airframe
        # collision shapes (TinyRenderer draws those when a body has no visual shape).
        self._client = connect_direct()
        client = self._client
        self._full_scene = full_scene  # draw every cylinder in range (reference for tests)
        self._shapes: dict = {}  # (radius, height) -> visual shape id
        self._pool: dict = {}  # (radius, height) -> body ids, ascending
        self._assigned: dict = {}  # (radius, height) -> cylinder index per pool body, -1 hidden
        self._forest: Forest | None = None
        self._color = [cfg.cylinder_gray / 255.0] * 3 + [1.0]
        self.visible_count = 0
        self._body_cylinder = np.zeros(0, np.int64)  # pool body id -> the cylinder it stands on, -1 hidden
        self.look: Look = PLAIN
        self._shader: LookShader | None = None
        self._set_geometry(cfg.hfov_deg, 0.0)
        v = self._rays[:, 0, 2]
        # Level camera: a pixel row looks at the ground when its ray points down (v < 0).
        rows = np.where(v < 0, cfg.ground_gray, cfg.sky_gray).astype(np.uint8)
        self._background = np.ascontiguousarray(np.broadcast_to(rows[:, None, None],
                                                                (cfg.height_px, cfg.width_px, 3)))
        self._sky_only = np.full_like(self._background, cfg.sky_gray)

    def _set_geometry(self, hfov_deg: float, tilt_deg: float) -> None:
        """Projection, pixel rays and the culling's angles for a field of view and a mount tilt."""
        cfg = self.cfg
        tan_h = math.tan(math.radians(hfov_deg) / 2)
        tan_v = tan_h / cfg.aspect
        vfov_deg = math.degrees(2 * math.atan(tan_v))
        self._proj = p.computeProjectionMatrixFOV(vfov_deg, cfg.aspect, cfg.near_m, cfg.range_m,
                                                  physicsClientId=self._client)
        self._tilt = math.radians(tilt_deg)
        # TinyRenderer samples pixel (i, j) at viewport coordinate (i, j), not (i + 0.5, j + 0.5)
        # (measured: a cylinder dead ahead covers columns 41-43 of 84). Rays in the camera
        # frame: x forward, y left, z up.
        v = (1 - 2 * np.arange(cfg.height_px) / cfg.height_px) * tan_v
        left = -(2 * np.arange(cfg.width_px) / cfg.width_px - 1) * tan_h
        self._rays = np.stack(np.broadcast_arrays(np.ones((cfg.height_px, cfg.width_px)), left[None, :],
                                                  v[:, None]), axis=-1)
        self._col_angles = np.arctan(left)  # FLU, left +
        self._half_fov = math.atan(tan_h * (1 + 2.0 / cfg.width_px))
        self._pixel_angle = math.radians(hfov_deg) / cfg.width_px
        # A tilted camera: how far a pixel's ray strays in azimuth from its column's level angle
        # (up to 1.2 degrees at a 5 degree tilt), and how much nearer the far plane comes.
        ct, st = math.cos(self._tilt), math.sin(self._tilt)
        fwd = ct * self._rays[..., 0] - st * self._rays[..., 2]
        az = np.arctan2(self._rays[..., 1], fwd)
        self._column_slack = float(np.abs(az - self._col_angles[None, :]).max()) * 1.05 if self._tilt else 0.0
        self._depth_cut = (cfg.range_m + 6.5 * abs(st)) / max(ct, 1e-6)
        # Farthest a drawn surface can be from the lens: the far plane at the frame's edge.
        self.reach_m = self._depth_cut / math.cos(self._half_fov + self._column_slack) + 1.0

    def set_look(self, look: Look, cylinder_height_m: float, cylinder_radius_m: float = 0.5) -> None:
        """Render ``look`` from the next :meth:`set_forest` on (:data:`~deepflight.sim.looks.PLAIN`:
        the plain frames, bit for bit)."""
        cfg = self.cfg
        self.look = look
        cam = look.camera
        self._set_geometry(cfg.hfov_deg + cam.hfov_error_deg, cam.tilt_deg)
        if look.plain:
            self._shader = None
            return
        self._shader = LookShader(look, self._rays, self._pixel_angle, self._tilt, cfg.near_m, cfg.range_m,
                                  cylinder_height_m, cylinder_radius_m)

    @property
    def pixel_angle_rad(self) -> float:
        return self._pixel_angle

    # -- scene --------------------------------------------------------------------------
    def set_forest(self, forest: Forest) -> None:
        for key in self._pool:
            for i in range(len(self._pool[key])):
                self._place(key, i, -1)
        self._forest = forest
        if self._shader is not None:
            self._shader.set_forest(forest)

    def _place(self, key, slot: int, idx: int) -> None:
        """Put pool body ``slot`` of ``key`` on cylinder ``idx`` (-1: hide it)."""
        assigned = self._assigned[key]
        prev = assigned[slot]
        if prev == idx:
            return
        body, c = self._pool[key][slot], self._client
        self._body_cylinder[body] = idx
        if idx < 0:
            p.changeVisualShape(body, -1, rgbaColor=[0, 0, 0, 0], physicsClientId=c)
        else:
            pos = [float(self._forest.x[idx]), float(self._forest.y[idx]), key[1] / 2]
            p.resetBasePositionAndOrientation(body, pos, [0, 0, 0, 1], physicsClientId=c)
            if prev < 0:
                p.changeVisualShape(body, -1, rgbaColor=self._color, physicsClientId=c)
        assigned[slot] = idx

    def _grow(self, key, n: int) -> None:
        c = self._client
        pool = self._pool.setdefault(key, [])
        assigned = self._assigned.setdefault(key, [])
        if key not in self._shapes:
            self._shapes[key] = p.createVisualShape(p.GEOM_CYLINDER, radius=key[0], length=key[1],
                                                    rgbaColor=self._color, physicsClientId=c)
        while len(pool) < n:
            pool.append(p.createMultiBody(0, -1, self._shapes[key], [0, 0, -10 * key[1]], physicsClientId=c))
            if pool[-1] >= len(self._body_cylinder):
                grown = np.full(2 * pool[-1] + 16, -1, np.int64)
                grown[:len(self._body_cylinder)] = self._body_cylinder
                self._body_cylinder = grown
            p.changeVisualShape(pool[-1], -1, rgbaColor=[0, 0, 0, 0], physicsClientId=c)
            assigned.append(-1)

    def visible_cylinders(self, lens_xy, yaw: float, candidates: np.ndarray) -> np.ndarray:
        """Indices (into the forest) of cylinders some pixel column of the camera can see."""
        f = self._forest
        cfg = self.cfg
        cand = candidates
        if cand.size == 0:
            return cand
        if self._full_scene:
            return cand[f.surface_distance(lens_xy[0], lens_xy[1], cand) < self.reach_m]
        dx, dy = f.x[cand] - lens_xy[0], f.y[cand] - lens_xy[1]
        dist = np.hypot(dx, dy)
        r = f.radius[cand]
        bearing = wrap_pi(np.arctan2(dy, dx) - yaw)
        slack = self._column_slack
        half_width = np.arcsin(np.minimum(r * _HIT_MARGIN / np.maximum(dist, 1e-9), 1.0)) + slack
        # The far plane clips view depth (distance along the optical axis), not distance.
        depth = dist * np.cos(bearing) - r
        keep = (depth < self._depth_cut) & (np.abs(bearing) - half_width < self._half_fov)
        keep |= dist <= r * _HIT_MARGIN  # lens inside or touching a silhouette
        cand, dist, bearing, r = cand[keep], dist[keep], bearing[keep], r[keep]
        if cand.size == 0:
            return cand
        # Column rays x candidates. A column ray hits a cylinder when its angle from the
        # cylinder's bearing is within the angular half-width. A cylinder is hidden in a
        # column when some occluder covers that column (deflated silhouette) nearer than
        # the candidate's nearest possible hit: the occluder's hit lies within its centre
        # distance, the candidate's beyond its centre distance minus its (inflated) radius.
        # Both bounds err towards keeping, so culling never removes a visible pixel.
        off = np.abs(self._col_angles[:, None] - bearing[None, :])
        hw_hit = np.arcsin(np.minimum(r * _HIT_MARGIN / np.maximum(dist, 1e-9), 1.0)) + slack
        hw_occ = np.arcsin(np.minimum(r * _OCCLUDER_MARGIN / np.maximum(dist, 1e-9), 1.0)) - slack
        occ_dist = np.where(off <= hw_occ, dist, np.inf).min(axis=1, keepdims=True)
        seen = (off <= hw_hit) & ((dist - r * _HIT_MARGIN) < occ_dist)
        return cand[seen.any(axis=0)]

    def sync(self, lens_xy, yaw: float, candidates: np.ndarray) -> None:
        """Put exactly the visible cylinders into the pybullet scene, nearest first.

        TinyRenderer draws bodies in creation order and skips pixels that already hold a
        nearer depth, so filling the lowest body ids with the nearest cylinders saves
        shading work wherever cylinders overlap on screen.
        """
        f = self._forest
        visible = self.visible_cylinders(lens_xy, yaw, candidates)
        order = np.argsort((f.x[visible] - lens_xy[0]) ** 2 + (f.y[visible] - lens_xy[1]) ** 2)
        visible = visible[order]
        by_key: dict = {}
        for idx in visible.tolist():
            by_key.setdefault((round(float(f.radius[idx]), 4), f.height_m), []).append(idx)
        for key in set(self._pool) | set(by_key):
            want = by_key.get(key, [])
            self._grow(key, len(want))
            for slot in range(len(self._pool[key])):
                self._place(key, slot, want[slot] if slot < len(want) else -1)
        self.visible_count = len(visible)

    def close(self) -> None:
        if self._client is not None and p.isConnected(self._client):
            p.disconnect(self._client)
        self._client = None

    # -- rendering ----------------------------------------------------------------------
    def render_bare(self, lens, forward_xy, segmentation: bool = False):
        """One TinyRenderer call: RGBA and depth buffers of the current scene (and with
        ``segmentation``, the body id of every pixel, -1 where none)."""
        cfg = self.cfg
        if self._tilt:
            ct, st = math.cos(self._tilt), math.sin(self._tilt)
            fwd = [ct * forward_xy[0], ct * forward_xy[1], st]
            up = [-st * forward_xy[0], -st * forward_xy[1], ct]
        else:
            fwd, up = [forward_xy[0], forward_xy[1], 0.0], [0, 0, 1]
        target = [lens[0] + fwd[0], lens[1] + fwd[1], lens[2] + fwd[2]]
        view = p.computeViewMatrix(list(lens), target, up, physicsClientId=self._client)
        _, _, rgba, depth, seg = p.getCameraImage(
            cfg.width_px, cfg.height_px, view, self._proj, renderer=p.ER_TINY_RENDERER,
            flags=0 if segmentation else p.ER_NO_SEGMENTATION_MASK, shadow=0, lightDirection=_LIGHT_DIR,
            physicsClientId=self._client)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height_px, cfg.width_px, 4)
        depth = np.asarray(depth, dtype=np.float32).reshape(cfg.height_px, cfg.width_px)
        if segmentation:
            return rgba, depth, np.asarray(seg, dtype=np.int64).reshape(cfg.height_px, cfg.width_px)
        return rgba, depth

    def render_depth(self, lens, forward_xy) -> np.ndarray:
        """Metric depth ``float64 (H, W)``, metres along the optical axis as a depth camera
        reports it: the cylinders from the depth buffer (OpenGL's non-linear depth undone with
        the near and far planes), the ground plane by each background pixel's ray, ``inf``
        for the sky."""
        cfg = self.cfg
        _, buf = self.render_bare(lens, forward_xy)
        near, far = cfg.near_m, cfg.range_m
        ndc = 2.0 * buf.astype(np.float64) - 1.0
        z = 2.0 * near * far / (far + near - ndc * (far - near))
        background = buf >= 1.0 - 1e-6
        # a background ray's world climb per metre along the axis (rays are (1, left, up) in the
        # camera frame, pitched up by the mount tilt); it meets the ground where it falls lens-z
        ct, st = math.cos(self._tilt), math.sin(self._tilt)
        climb = st * self._rays[..., 0] + ct * self._rays[..., 2]
        with np.errstate(divide="ignore"):
            ground = np.where(climb < 0, lens[2] / -climb, np.inf)
        return np.where(background, ground, z)

    def render(self, lens, forward_xy) -> np.ndarray:
        """RGB ``uint8 (H, W, 3)``: cylinders from pybullet, sky and ground composited."""
        if self._shader is not None:
            _, depth, seg = self.render_bare(lens, forward_xy, segmentation=True)
            # the cylinder under each pixel (-1: background), from the body pybullet drew there
            owner = np.where(seg >= 0, self._body_cylinder[np.maximum(seg, 0) & 0xFFFFFF], -1)
            yaw = math.atan2(forward_xy[1], forward_xy[0])
            return self._shader.compose(depth, owner, lens, yaw, self._forest)
        rgba, depth = self.render_bare(lens, forward_xy)
        rgb = np.ascontiguousarray(rgba[:, :, :3])
        background = (depth >= 1.0 - 1e-6).view(np.uint8)  # bool is one byte: a 0/1 mask
        fill = self._background if lens[2] > 0 else self._sky_only
        return cv2.copyTo(fill, background, rgb)  # a quarter of np.where's time per frame
