"""The live view: ``deepflight view`` listens to a flight as a ground station and serves one page.

It sends nothing to the vehicle. Telemetry comes to it as to any ground station: the vehicle
sends to its targets (``sitl --target``; 127.0.0.1:14550 by default), and a listen-only
:class:`~deepflight.link.client.VehicleClient` reads it. The camera is a frame
stream of its own: the runner binds the stream's port (5600) and a UDP port has one reader,
so the vehicle sends a second copy to the view (``sitl --camera-target`` twice: 5600 for the
runner, 5601 for the view).

One listener thread keeps a :class:`LiveState`: the newest telemetry, the camera's newest
frame, and the path (a point each :data:`PATH_STEP_M` moved). A threaded HTTP server (the
standard library's) answers, each request in its own thread:

- ``/``: the page (``view.html``), which polls ``/state.json`` every 50 ms and reloads an
  image when its version moved, and shows how many updates a second it gets;
- ``/state.json``: mode, armed, altitude, speed, heading, position, vehicle time, the path's
  length, the vehicle's newest STATUSTEXT, the image versions;
- ``/camera.jpg``: the newest frame enlarged, with the yaw rate the autopilot reports in
  force as the replay's arrow (:func:`~deepflight.ground.drawing.policy_panel`);
- ``/map.png``: the replay's top-down map around the vehicle with the path
  (:class:`~deepflight.ground.drawing.MapView`), lossless so a test can count the path's pixels,
  with a mark where the vehicle said "collision", and a mission's waypoints and legs.

A mission: the view sends nothing, so it cannot download one; it is given the plan file the
mission was uploaded from (``view --mission FILE.plan``, QGroundControl's format:
``ground/planfile.py``; ``deepflight demo --mission`` keeps one), places its waypoints with the
vehicle's HOME_POSITION (which the vehicle streams to every ground station) and fills the
item the vehicle's MISSION_CURRENT names.

Images are drawn on request from the newest state and kept until it changes.
"""
from __future__ import annotations

import json
import math
import os
import select
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from deepflight.ground import drawing
from deepflight.ground.flightlog import Mark

PATH_STEP_M = 0.05  # a new path point each 5 cm moved
MAX_PATH_POINTS = 20000  # 1 km at that step; older points go first
REBOOT_BACK_S = 1.0  # vehicle time running back further than this: a new run, a new path
PAGE = os.path.join(os.path.dirname(__file__), "view.html")


class LiveState:
    """What the listener last heard, shared with the server's threads under one lock."""

    def __init__(self):
        self.lock = threading.Lock()
        self.telemetry = None  # dict, see Listener._telemetry
        self.path = []  # [(x, y)]
        self.path_m = 0.0
        self.marks = []  # flightlog.Mark: where the vehicle said "collision"
        self.frame = None  # (seq, image)
        self.frames = 0
        self.version = 0  # bumped with every change to telemetry or path
        self.camera_version = 0

    def snapshot(self):
        with self.lock:
            return self.telemetry, list(self.path), self.frame, self.version, self.camera_version, list(self.marks)


class Listener:
    """Reads the telemetry link and the camera into a :class:`LiveState`, in a thread of its own."""

    def __init__(self, client, camera, state: LiveState, clock):
        self.client, self.camera, self.state, self.clock = client, camera, state, clock
        self._stop = threading.Event()
        self._last_vehicle_t = None
        self.thread = threading.Thread(target=self._run, name="view-listener", daemon=True)

    def start(self):
        self.thread.start()

    def stop(self):
        self._stop.set()
        self.thread.join(timeout=2.0)

    def _run(self):
        fds = [fd for fd in (self.client.connection.fileno(), self.camera.fileno() if self.camera else None) if fd is not None]
        while not self._stop.is_set():
            if fds:
                select.select(fds, [], [], 0.02)
            else:
                self._stop.wait(0.02)
            if self.client.connection.poll():
                self._telemetry()
            frame = self.camera.read_latest() if self.camera is not None else None
            if frame is not None:
                with self.state.lock:
                    self.state.frame = (frame.seq, frame.image)
                    self.state.frames += 1
                    self.state.camera_version += 1

    def _telemetry(self):
        c, st = self.client, self.state
        s = c.telemetry.state
        now = self.clock.now_s()
        heard = c.connection.heartbeat_t_s is not None
        texts = c.connection.statustexts[-1:]
        rec = {"heard": heard, "statustext": texts[0][2] if texts else None, "heartbeat_age_s": None if not heard else round(now - c.connection.heartbeat_t_s, 2),
               "autopilot": c.connection.autopilot.name if c.connection.autopilot else None, "mode": c.telemetry.mode_name if heard else None, "armed": s.armed if heard else None,
               "altitude_m": s.z_m, "speed_m_s": s.forward_m_s, "x_m": s.x_m, "y_m": s.y_m,
               "yaw_enu_rad": c.telemetry.yaw_enu_rad,
               "heading_deg": None if c.telemetry.yaw_enu_rad is None else (90.0 - math.degrees(c.telemetry.yaw_enu_rad)) % 360.0,
               "vehicle_time_s": c.connection.vehicle_time_s, "yaw_rate_setpoint_rad_s": c.telemetry.target_yaw_rate_rad_s,
               "position": c.telemetry.position_t_s is not None, "mission_current": c.mission.current_seq,
               "home": tuple(c.mission.home_position) if c.mission.home_position is not None else None,
               "item0_is_home": bool(c.connection.autopilot and c.connection.autopilot.mission_item0_is_home)}
        with st.lock:
            vt = c.connection.vehicle_time_s
            if vt is not None and self._last_vehicle_t is not None and vt < self._last_vehicle_t - REBOOT_BACK_S:
                st.path, st.path_m, st.marks = [], 0.0, []  # the vehicle rebooted: a new flight
            if vt is not None:
                self._last_vehicle_t = vt
            if c.telemetry.position_t_s is not None:
                p = (s.x_m, s.y_m)
                step = math.hypot(p[0] - st.path[-1][0], p[1] - st.path[-1][1]) if st.path else math.inf
                if step >= PATH_STEP_M:
                    st.path_m += step if st.path else 0.0
                    st.path.append(p)
                    del st.path[:-MAX_PATH_POINTS]
            for t, _, said in c.connection.statustexts:  # the vehicle's own word on a collision (SPEC §4), marked there
                if said.startswith("collision") and (not st.marks or st.marks[-1].t_s < t):
                    st.marks.append(Mark(t, s.x_m, s.y_m, "collision", said))
            rec["path_points"], rec["path_m"] = len(st.path), st.path_m
            st.telemetry = rec
            st.version += 1


class ImageCache:
    """Encodes an image once per state version (the server's threads share it)."""

    def __init__(self, draw, ext: str, params=()):
        self.draw, self.ext, self.params = draw, ext, list(params)
        self._lock = threading.Lock()
        self._key, self._bytes = None, None

    def get(self, key, *args) -> bytes:
        import cv2

        with self._lock:
            if key != self._key:
                ok, buf = cv2.imencode(self.ext, self.draw(*args), self.params)
                self._key, self._bytes = key, buf.tobytes()
            return self._bytes


class LiveView:
    """The page's content: state as JSON and the two images, from a :class:`LiveState`."""

    def __init__(self, state: LiveState, forest=None, map_span_m: float = 30.0, describe=None, plan=None):
        """``plan``: a mission's items as ``ground/planfile.py`` ``read_plan`` gives them (None: none)."""
        import cv2

        self.state = state
        self.plan = plan
        self.map = drawing.MapView(forest, map_span_m)
        self.describe = describe or {}
        self._map = ImageCache(self._draw_map, ".png", [cv2.IMWRITE_PNG_COMPRESSION, 1])
        self._camera = ImageCache(self._draw_camera, ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 85])
        with open(PAGE, "rb") as f:
            self.page = f.read()

    def state_json(self) -> bytes:
        tel, _, frame, version, cam_version, _ = self.state.snapshot()
        out = dict(self.describe)
        out.update(tel or {"heard": False})
        out.pop("home", None)
        out.update({"version": version, "camera_version": cam_version, "camera_frames": self.state.frames,
                    "camera_seq": frame[0] if frame else None})
        return json.dumps(out).encode()

    def map_png(self) -> bytes:
        tel, path, _, version, _, marks = self.state.snapshot()
        return self._map.get(version, tel, path, marks)

    def camera_jpg(self) -> bytes:
        tel, _, frame, _, cam_version, _ = self.state.snapshot()
        rate = tel.get("yaw_rate_setpoint_rad_s") if tel else None
        return self._camera.get((cam_version, rate), frame, rate)

    def _draw_map(self, tel, path, marks):
        centre = path[-1] if path else (0.0, 0.0)
        yaw = tel.get("yaw_enu_rad") if tel else None
        waypoints = self._waypoints(tel)
        return self.map.draw(centre, np.array(path) if path else None, yaw, marks, waypoints,
                             tel.get("mission_current") if tel else None, legs_from=path[0] if path else None)

    def _waypoints(self, tel):
        """The plan's waypoints in the vehicle's local frame, once its HOME_POSITION is heard."""
        if not self.plan or not tel or tel.get("home") is None:
            return ()
        from deepflight.ground.flightlog import Waypoint
        from deepflight.ground.planfile import plan_waypoints
        from deepflight.link.mission import Home

        first = 1 if tel.get("item0_is_home") else 0
        return tuple(Waypoint(seq, x, y, r) for seq, x, y, r in plan_waypoints(self.plan, Home(*tel["home"]))
                     if seq >= first)

    def _draw_camera(self, frame, rate):
        if frame is None:
            return drawing.policy_panel(None, None, note="no camera frame yet: " + self.describe.get("camera", ""))
        seq, image = frame
        return drawing.policy_panel(image, rate, "camera, frame %d" % seq)


def make_server(view: LiveView, host: str, port: int) -> ThreadingHTTPServer:
    """The HTTP server (OSError when the address cannot be bound); ``serve_forever`` runs it."""

    class Handler(BaseHTTPRequestHandler):
        ROUTES = {"/": ("text/html; charset=utf-8", lambda: view.page),
                  "/state.json": ("application/json", view.state_json),
                  "/map.png": ("image/png", view.map_png),
                  "/camera.jpg": ("image/jpeg", view.camera_jpg)}

        def do_GET(self):  # noqa: N802 (the standard library's name)
            route = self.ROUTES.get(self.path.split("?", 1)[0])
            if route is None:
                self.send_error(404, "not here: the view serves /, /state.json, /map.png and /camera.jpg")
                return
            body = route[1]()
            self.send_response(200)
            self.send_header("Content-Type", route[0])
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            try:
                self.wfile.write(body)
            except (BrokenPipeError, ConnectionResetError):  # the page was closed mid-answer
                pass

        def log_message(self, fmt, *args):  # a request each 50 ms: not for the terminal
            pass

    server = ThreadingHTTPServer((host, port), Handler)
    server.daemon_threads = True
    return server
