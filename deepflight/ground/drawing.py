"""Drawing a flight with OpenCV: the replay's video frames and the live view's images.

A frame is two square panels of :data:`PANEL_PX` side by side over a heads-up bar:

- :func:`policy_panel`: the policy's 84 x 84 frame (or a camera image) enlarged, with the
  chosen yaw rate as an arrow to scale, as the paper's Fig. 10 draws it: the arrow starts at
  the middle of a scale whose ends are the largest rates (±0.8 rad/s, the action set's) and
  points the way the UAV turns (REP-103: > 0 counter-clockwise, to the left);
- :class:`MapView`: top-down, north up, centred on the vehicle: the cylinders with their
  2.0 m reward rings (SPEC §1), the path so far, the heading, the marks of collisions
  and safety verdicts where they happened, and a mission's waypoints with their acceptance
  circles and the planned legs between them (the current one filled);
- :func:`hud`: one line of text items.

OpenCV, not matplotlib: a frame costs a few milliseconds (``benchmarks/replay_speed.py``),
which a live page at 10 Hz and a video of a 100 s flight both need. Images are BGR.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from deepflight.common.actions import N_ACTIONS, yaw_rate_of

PANEL_PX = 420  # 5 x the policy's 84 px
HUD_PX = 40
MAX_YAW_RATE = abs(yaw_rate_of(0))  # 0.8 rad/s, the ends of the arrow's scale
_SHIFT = 4  # sub-pixel bits for OpenCV's drawing (1/16 px), so slow motion stays smooth
_ONE = 1 << _SHIFT
FONT = cv2.FONT_HERSHEY_SIMPLEX

# BGR
GROUND = (232, 236, 238)
CYLINDER = (105, 105, 105)
ZONE_FILL = (115, 140, 255)  # the reward ring, blended at ZONE_ALPHA
ZONE_EDGE = (60, 85, 215)
ZONE_ALPHA = 0.28
PATH = (190, 110, 20)
VEHICLE = (20, 20, 20)
ARROW = (40, 230, 255)
WHITE, RED, GREY = (255, 255, 255), (40, 40, 230), (150, 150, 150)
WAYPOINT = (200, 40, 200)  # magenta (the same in RGB, so the matplotlib plot of cli/demo.py shares it)
LEG = (225, 150, 225)  # the planned legs, lighter
MARK_COLOURS = {"collision": RED, "hover": (0, 150, 255), "pause": (120, 120, 120), "hand_back": (200, 60, 200)}
MARK_LABELS = {"collision": "collision", "hover": "hover (stale frames)", "pause": "link lost",
               "hand_back": "hand back"}


def text(img, s: str, org, scale: float = 0.45, colour=WHITE, box=None) -> None:
    """``s`` at ``org`` (left, baseline); ``box``: a BGR colour to fill behind it first, so it
    reads on any picture."""
    if box is not None:
        (w, h), base = cv2.getTextSize(s, FONT, scale, 1)
        cv2.rectangle(img, (org[0] - 4, org[1] - h - 4), (org[0] + w + 4, org[1] + base + 2), box, -1)
    cv2.putText(img, s, org, FONT, scale, colour, 1, cv2.LINE_AA)


def _p(u: float, v: float):
    return int(round(u * _ONE)), int(round(v * _ONE))


def policy_panel(image, yaw_rate_rad_s: float | None, caption: str = "", note: str = "",
                 size_px: int = PANEL_PX) -> np.ndarray:
    """``image`` (uint8 gray (H, W) or RGB (H, W, 3); None: a blank panel saying ``note``)
    enlarged to ``size_px`` square, nearest-neighbour (the policy's pixels stay visible), with
    the yaw-rate arrow (None: no command) and ``caption`` at the top."""
    if image is None:
        panel = np.full((size_px, size_px, 3), 40, np.uint8)
        if note:
            text(panel, note, (12, size_px // 2), 0.45, GREY)
    else:
        img = np.asarray(image, dtype=np.uint8)
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR if img.ndim == 2 else cv2.COLOR_RGB2BGR)
        panel = cv2.resize(img, (size_px, size_px), interpolation=cv2.INTER_NEAREST)
    if caption:
        text(panel, caption, (10, 22), 0.5, box=(28, 28, 28))
    _yaw_arrow(panel, yaw_rate_rad_s)
    return panel


def _yaw_arrow(panel, rate) -> None:
    size = panel.shape[1]
    half = 0.4 * size  # px for MAX_YAW_RATE
    cx, cy = size / 2.0, panel.shape[0] - 36.0
    band = panel[int(cy) - 16:, :]
    band[:] = (band * 0.35).astype(np.uint8)
    for a in range(N_ACTIONS):  # one tick per action: the scale the arrow is drawn to
        u = cx - yaw_rate_of(a) / MAX_YAW_RATE * half
        cv2.line(panel, _p(u, cy - 5), _p(u, cy + 5), GREY, 1, cv2.LINE_AA, _SHIFT)
    cv2.line(panel, _p(cx - half, cy), _p(cx + half, cy), GREY, 1, cv2.LINE_AA, _SHIFT)
    text(panel, "left +%.1f" % MAX_YAW_RATE, (int(cx - half) - 24, int(cy) + 24), 0.4, GREY)
    text(panel, "yaw rate, rad/s", (int(cx) - 52, int(cy) + 24), 0.4, GREY)
    text(panel, "-%.1f right" % MAX_YAW_RATE, (int(cx + half) - 40, int(cy) + 24), 0.4, GREY)
    if rate is None:
        return
    tip = cx - max(-1.0, min(1.0, rate / MAX_YAW_RATE)) * half
    if abs(tip - cx) < 2:  # straight on: a dot, not an arrow of no length
        cv2.circle(panel, _p(cx, cy), 6 * _ONE, ARROW, -1, cv2.LINE_AA, _SHIFT)
    else:
        cv2.arrowedLine(panel, _p(cx, cy), _p(tip, cy), ARROW, 4, cv2.LINE_AA, _SHIFT,
                        tipLength=min(0.5, 18.0 / abs(tip - cx)))


class MapView:
    """Top-down, north up, ``span_m`` wide, centred on the vehicle. ``forest``: a
    :class:`~deepflight.sim.forest.Forest` (None: no cylinders); ``zone_m``: the reward's safe
    distance, drawn as a ring beyond each cylinder's surface."""

    def __init__(self, forest=None, span_m: float = 30.0, size_px: int = PANEL_PX, zone_m: float = 2.0):
        if not (math.isfinite(span_m) and 2.0 <= span_m <= 1000.0):
            raise ValueError(f"map span {span_m:g} m must be in [2, 1000]")
        self.forest, self.span_m, self.size, self.zone_m = forest, span_m, size_px, zone_m
        self.px_per_m = size_px / span_m

    def _uv(self, cx, cy, x, y):
        k, h = self.px_per_m, self.size / 2.0
        return h + (np.asarray(x) - cx) * k, h - (np.asarray(y) - cy) * k

    def draw(self, centre, path=None, yaw: float | None = None, marks=(), waypoints=(), current_seq=None,
             legs_from=None) -> np.ndarray:
        """The map around ``centre`` (x, y); ``path``: (N, 2) x, y flown so far; ``yaw``: the
        heading (ENU rad) drawn at ``centre``; ``marks``: :class:`~deepflight.ground.flightlog.Mark`;
        ``waypoints``: a mission's :class:`~deepflight.ground.flightlog.Waypoint` in order, the
        one whose seq is ``current_seq`` filled, the planned legs from ``legs_from`` (x, y;
        None: from the first waypoint) through them."""
        cx, cy = float(centre[0]), float(centre[1])
        img = np.full((self.size, self.size, 3), GROUND, np.uint8)
        k = self.px_per_m
        if self.forest is not None and len(self.forest):
            idx = self.forest.near(cx, cy, self.span_m * 0.75 + self.zone_m)
            us, vs = self._uv(cx, cy, self.forest.x[idx], self.forest.y[idx])
            radii = self.forest.radius[idx]
            zones = img.copy()
            for u, v, r in zip(us, vs, radii):
                cv2.circle(zones, _p(u, v), int((r + self.zone_m) * k * _ONE), ZONE_FILL, -1, cv2.LINE_AA, _SHIFT)
            cv2.addWeighted(zones, ZONE_ALPHA, img, 1.0 - ZONE_ALPHA, 0.0, dst=img)
            for u, v, r in zip(us, vs, radii):
                cv2.circle(img, _p(u, v), int((r + self.zone_m) * k * _ONE), ZONE_EDGE, 1, cv2.LINE_AA, _SHIFT)
                cv2.circle(img, _p(u, v), int(r * k * _ONE), CYLINDER, -1, cv2.LINE_AA, _SHIFT)
        if waypoints:
            self._mission(img, cx, cy, waypoints, current_seq, legs_from)
        if path is not None and len(path):
            pts = np.asarray(path, dtype=float)
            u, v = self._uv(cx, cy, pts[:, 0], pts[:, 1])
            poly = np.round(np.stack([u, v], axis=1) * _ONE).astype(np.int32)
            cv2.circle(img, tuple(int(c) for c in poly[0]), 4 * _ONE, PATH, -1, cv2.LINE_AA, _SHIFT)
            if len(poly) > 1:
                cv2.polylines(img, [poly], False, PATH, 2, cv2.LINE_AA, _SHIFT)
        for m in marks:
            self._mark(img, cx, cy, m)
        if yaw is not None:
            self._vehicle(img, yaw)
        self._furniture(img, marks, bool(waypoints))
        return img

    def _mission(self, img, cx, cy, waypoints, current_seq, legs_from) -> None:
        k = self.px_per_m
        xy = ([tuple(legs_from)] if legs_from is not None else []) + [(w.x, w.y) for w in waypoints]
        u, v = self._uv(cx, cy, [p[0] for p in xy], [p[1] for p in xy])
        legs = np.round(np.stack([u, v], axis=1) * _ONE).astype(np.int32)
        if len(legs) > 1:
            cv2.polylines(img, [legs], False, LEG, 2, cv2.LINE_AA, _SHIFT)
        for w in waypoints:
            wu, wv = self._uv(cx, cy, w.x, w.y)
            cv2.circle(img, _p(wu, wv), int(w.radius_m * k * _ONE), WAYPOINT, 1, cv2.LINE_AA, _SHIFT)
            current = w.seq == current_seq
            cv2.circle(img, _p(wu, wv), (7 if current else 5) * _ONE, WAYPOINT, -1 if current else 2, cv2.LINE_AA,
                       _SHIFT)
            cv2.circle(img, _p(wu, wv), 3 * _ONE, WAYPOINT, -1, cv2.LINE_AA, _SHIFT)
            text(img, str(w.seq), (int(wu) + 8, int(wv) - 8), 0.4, WAYPOINT)

    def _mark(self, img, cx, cy, m) -> None:
        u, v = self._uv(cx, cy, m.x, m.y)
        c = MARK_COLOURS.get(m.kind, RED)
        if m.kind == "collision":
            for du in (-7, 7):
                cv2.line(img, _p(u - du, v - 7), _p(u + du, v + 7), c, 3, cv2.LINE_AA, _SHIFT)
        else:
            pts = np.array([_p(u, v - 7), _p(u + 7, v), _p(u, v + 7), _p(u - 7, v)], np.int32)
            cv2.fillConvexPoly(img, pts, c, cv2.LINE_AA, _SHIFT)

    def _vehicle(self, img, yaw) -> None:
        h = self.size / 2.0
        f = np.array([math.cos(yaw), -math.sin(yaw)])  # forward, in pixels (v grows southwards)
        s = np.array([-f[1], f[0]])
        tip, left, right = h + 14 * f, h - 7 * f + 7 * s, h - 7 * f - 7 * s
        tri = np.array([_p(*tip), _p(*left), _p(*right)], np.int32)
        cv2.fillConvexPoly(img, tri, VEHICLE, cv2.LINE_AA, _SHIFT)

    def _furniture(self, img, marks, mission: bool = False) -> None:
        """Scale bar, north, and a legend of the marks shown (and of the mission's waypoints)."""
        bar_m = 5.0 if self.span_m <= 60 else 20.0
        y = self.size - 14
        cv2.line(img, (12, y), (12 + int(bar_m * self.px_per_m), y), VEHICLE, 2)
        text(img, "%g m" % bar_m, (14, y - 6), 0.4, VEHICLE)
        text(img, "N", (self.size - 22, 22), 0.5, VEHICLE)
        cv2.arrowedLine(img, (self.size - 17, 48), (self.size - 17, 28), VEHICLE, 2, tipLength=0.35)
        kinds = sorted({m.kind for m in marks}, key=list(MARK_COLOURS).index)
        for i, kind in enumerate(kinds):
            text(img, MARK_LABELS.get(kind, kind), (12, 22 + 22 * i), 0.45, WHITE, box=MARK_COLOURS[kind])
        if mission:
            text(img, "waypoints, legs", (12, 22 + 22 * len(kinds)), 0.45, WHITE, box=WAYPOINT)


def hud(width: int, items, height: int = HUD_PX) -> np.ndarray:
    """A dark bar with ``items`` ((text, BGR colour), ...) left to right."""
    bar = np.full((height, width, 3), 28, np.uint8)
    x = 10
    for s, colour in items:
        text(bar, s, (x, height // 2 + 6), 0.47, colour)
        x += cv2.getTextSize(s, FONT, 0.47, 1)[0][0] + 16
    return bar
