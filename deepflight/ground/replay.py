"""A flight video from its logs: ``deepflight replay VEHICLE.jsonl [RUNNER.jsonl] -o flight.mp4``.

One video frame per 0.1 s of vehicle time (the policy's 10 Hz), from the first state record
to the last. Each frame: the policy's newest frame, enlarged, with the yaw rate it chose as
an arrow to scale (paper Fig. 10), beside the top-down map around the vehicle (cylinders and
their 2.0 m reward rings, the path so far, the heading, collisions and safety verdicts
where they happened, a mission's waypoints and legs, the item flown toward filled), over a heads-up line: time, distance flown, d_obs, action, the
decision's frame-to-setpoint latency, the mode. Played at ``fps`` (10: real time).

MP4 through OpenCV's VideoWriter (``mp4v``; opencv-python-headless bundles FFMPEG).
"""
from __future__ import annotations

import math

import numpy as np

from deepflight.ground import drawing
from deepflight.ground.flightlog import Flight

FRAME_PERIOD_S = 0.1  # one video frame per policy step of vehicle time
VIDEO_SIZE = (2 * drawing.PANEL_PX, drawing.PANEL_PX + drawing.HUD_PX)  # (width, height)


class VideoError(RuntimeError):
    """The video file cannot be written (one line)."""


class FlightRenderer:
    """Frames of one :class:`~deepflight.ground.flightlog.Flight`, by vehicle time."""

    def __init__(self, flight: Flight, map_span_m: float = 30.0, zone_m: float = 2.0):
        self.flight = flight
        self.map = drawing.MapView(flight.forest, map_span_m, drawing.PANEL_PX, zone_m)
        s = flight.states
        self.xy = np.array([(st.x, st.y) for st in s], dtype=float)
        steps = np.hypot(*np.diff(self.xy, axis=0).T) if len(s) > 1 else np.zeros(0)
        self.distance_m = np.concatenate([[0.0], np.cumsum(steps)])
        self.t0, self.t1 = s[0].t_s, s[-1].t_s
        # a mission's first leg is drawn from where the runner took over (else where the flight began)
        start = next((st for st in s if st.mode in ("OFFBOARD", "GUIDED")), s[0])
        self.legs_from = (start.x, start.y)

    def times(self) -> np.ndarray:
        """The vehicle times of the video's frames: every 0.1 s from the first state to the last."""
        n = int(math.floor((self.t1 - self.t0) / FRAME_PERIOD_S + 1e-6)) + 1
        return self.t0 + FRAME_PERIOD_S * np.arange(n)

    def frame(self, t_s: float) -> np.ndarray:
        f = self.flight
        i = f.state_at(t_s)
        st = f.states[i]
        d = f.decision_at(t_s)
        marks = [m for m in f.marks if m.t_s <= t_s + 1e-6]
        if d is None:
            left = drawing.policy_panel(None, None, note="the runner has not decided yet" if f.decisions else
                                        f.frames_note or "no runner log given")
        else:
            image = f.frame(d)
            left = drawing.policy_panel(image, d.yaw_rate_rad_s, "policy frame, action %d" % d.action,
                                        note="" if image is not None else f.frames_note)
        right = self.map.draw((st.x, st.y), self.xy[:i + 1], st.yaw, marks, f.waypoints, f.current_at(t_s),
                              legs_from=self.legs_from)
        items = [("t %.1f s" % (t_s - self.t0), drawing.WHITE), ("%.1f m" % self.distance_m[i], drawing.WHITE),
                 ("d_obs %.2f m" % st.d_obs_m if math.isfinite(st.d_obs_m) else "d_obs -", drawing.WHITE)]
        if d is not None:
            items.append(("action %d (%+.1f rad/s)" % (d.action, d.yaw_rate_rad_s), drawing.ARROW))
            if math.isfinite(d.latency_ms):
                items.append(("latency %.1f ms" % d.latency_ms, drawing.WHITE))
        items.append((st.mode, drawing.WHITE))
        if marks:
            last = marks[-1]
            items.append((last.text[:40], drawing.MARK_COLOURS.get(last.kind, drawing.RED)))
        bar = drawing.hud(VIDEO_SIZE[0], items)
        return np.vstack([np.hstack([left, right]), bar])


def write_video(renderer: FlightRenderer, path: str, fps: float = 10.0, progress: bool = True) -> int:
    """Render every frame into the MP4 ``path``; returns the frame count. :class:`VideoError`
    when OpenCV cannot write it."""
    import cv2

    times = renderer.times()
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), VIDEO_SIZE)
    if not out.isOpened():
        raise VideoError(f"{path}: OpenCV cannot write an MP4 there (a folder that does not exist, or no "
                         "FFMPEG in this OpenCV build)")
    bar = _progress(len(times), path) if progress else None
    try:
        for t in times:
            out.write(renderer.frame(float(t)))
            if bar is not None:
                bar.update(1)
    finally:
        out.release()
        if bar is not None:
            bar.close()
    return len(times)


def write_still(renderer: FlightRenderer, path: str, t_s: float | None = None) -> float:
    """The frame at ``t_s`` seconds after the first state (None: the last) as an image file;
    returns the time drawn."""
    import cv2

    times = renderer.times()
    t = times[-1] if t_s is None else times[int(np.clip(round(t_s / FRAME_PERIOD_S), 0, len(times) - 1))]
    if not cv2.imwrite(path, renderer.frame(float(t))):
        raise VideoError(f"{path}: OpenCV cannot write an image there")
    return float(t - renderer.t0)


def _progress(total: int, label: str):
    from deepflight.common.progress import progress

    return progress(total, label, "frame")
