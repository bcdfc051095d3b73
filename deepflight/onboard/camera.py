"""Camera sources for the runner: frames with their capture times, newest first in importance.

``--camera SOURCE`` is either

- ``udp:PORT`` or ``udp:HOST:PORT``: the simulator's frame stream (``deepflight sitl``'s
  camera, default ``udp:5600``), capture times from the stream (vehicle boot time). Without
  a HOST the port is bound on loopback only (127.0.0.1): a simulator on another machine
  (hardware in the loop) needs ``udp:0.0.0.0:5600`` or this machine's address on its
  network. Frames of one size only are taken (``--camera-size``, default the policy's
  84x84 render); everything else is counted and dropped (see
  :class:`~deepflight.link.camera_stream.CameraStreamReader`); or
- anything OpenCV's ``VideoCapture`` opens: a device index (``0``), a V4L2 path
  (``/dev/video0``), a video file, a network URL (``rtsp://...``) or a GStreamer pipeline
  string (on OpenCV builds with GStreamer). Capture time is the injected clock's when the
  frame was grabbed; a video file plays at its own frame rate, its times taken from the
  file's frame rate.

Each sensor (``fly --sensor``, SPEC §1) reads its own source, and :func:`policy_frame_of`
turns what it delivers into the policy's frame with the env's own function:

- ``rgb``: the sources above; :func:`~deepflight.common.preprocess.to_policy_frame`;
- ``depth``: 16-bit depth images in mm (0 = no depth): the sim stream's DEPTH16 frames, or a
  depth camera through VideoCapture opened raw (``CAP_PROP_FORMAT`` -1, ``CAP_PROP_CONVERT_RGB``
  off, as OpenCV delivers a V4L2 Z16 or a RealSense's depth stream as uint16); frames of
  another type are counted (``wrong_format``) and dropped;
  :func:`~deepflight.common.sensors.depth_frame_from_mm`;
- ``laser``: the sim's scan stream only (``udp:[HOST:]PORT``, default ``udp:5602``: SCAN16,
  1081 beams of uint16 mm); :func:`~deepflight.common.sensors.scan_from_mm`.

Every source has ``fileno()`` (or None) for select, and ``read_latest()``: the newest
complete frame waiting, older ones dropped (a late frame is worthless to a reactive
policy), or None. A frame's ``stream`` changes when the source restarts (the sim stream's
stream number: a camera driver or simulator that started again), and the runner then stacks
afresh. Python 3.6 compatible.
"""
import threading
from typing import NamedTuple

import numpy as np

from deepflight.link.camera_stream import DEPTH16, IMAGE_FORMATS, POLICY_SIZE, SCAN16, CameraStreamReader
from deepflight.common.ports import CAMERA_PORT, SCAN_PORT
from deepflight.common.preprocess import to_policy_frame
from deepflight.common.sensors import DEFAULT_SENSOR, LASER_BEAMS, check_sensor, depth_frame_from_mm, scan_from_mm

DEFAULT_SOURCE = "udp:%d" % CAMERA_PORT
DEFAULT_SCAN_SOURCE = "udp:%d" % SCAN_PORT  # the laser's: sitl --sensor laser's scan stream
STREAM_FORMATS = {"rgb": IMAGE_FORMATS, "depth": (DEPTH16,), "laser": (SCAN16,)}
_POLICY_FRAME = {"rgb": to_policy_frame, "depth": depth_frame_from_mm, "laser": scan_from_mm}


def policy_frame_of(sensor):
    """The function from what ``sensor``'s source delivers to the policy's uint8 frame."""
    return _POLICY_FRAME[check_sensor(sensor)]


def default_source(sensor):
    return DEFAULT_SCAN_SOURCE if sensor == "laser" else DEFAULT_SOURCE
LOOPBACK = "127.0.0.1"  # where a udp: source without a HOST listens: this machine only


class CameraFrame(NamedTuple):
    t_s: float  # capture time, seconds on the source's clock: what the stacker spaces by
    recv_s: float  # the runner's clock when the loop took the frame: what staleness is judged by
    seq: int
    image: object  # uint8 (H, W, 3) RGB or (H, W) gray; uint16 (H, W) mm for depth, (1, 1081) mm for a scan
    stream: int = 0  # the source's stream: another one after the camera restarted (its frames do not stack with the old)


class SimStreamCamera(object):
    """The simulator's UDP frame stream (see :mod:`deepflight.link.camera_stream`)."""

    on_vehicle_clock = True  # capture times on the vehicle's boot clock, as its telemetry's time_boot_ms

    def __init__(self, clock, port=CAMERA_PORT, host=LOOPBACK, size=POLICY_SIZE, sensor=DEFAULT_SENSOR):
        self.clock = clock
        if sensor == "laser":
            size = (LASER_BEAMS, 1)
        self.reader = CameraStreamReader(port, host, size, STREAM_FORMATS[check_sensor(sensor)])
        what = {"rgb": "frames", "depth": "16-bit depth frames", "laser": "beam scans"}[sensor]
        self.description = "sim stream udp %s:%d (%dx%d %s)" % ((host, self.reader.port) + self.reader.size + (what,))

    def fileno(self):
        return self.reader.sock.fileno()

    def drops(self):
        """Datagrams dropped by reason (the reader's counters), for the run log."""
        return self.reader.drops()

    def read_latest(self):
        # Bounded: a flood of datagrams is read a batch per loop turn, never for ever.
        newest = self.reader.read_latest()
        if newest is None:
            return None
        return CameraFrame(newest.t_s, self.clock.now_s(), newest.seq, newest.image, newest.stream)

    def close(self):
        self.reader.close()


class VideoCaptureCamera(object):
    """Anything ``cv2.VideoCapture`` opens. ``realtime`` paces a video file at its frame rate.

    A live source (device, URL, pipeline) is read by a grabber thread that keeps only the
    newest frame, so the control loop never blocks on the camera; a file is read in the loop.
    """

    def __init__(self, clock, source, realtime=None, live=None, depth=False):
        import cv2

        self._cv2 = cv2
        self.clock = clock
        self.depth = depth  # 16-bit depth frames, delivered raw
        self.wrong_format = 0
        target = int(source) if isinstance(source, str) and source.isdigit() else source
        self.cap = cv2.VideoCapture(target)
        if not self.cap.isOpened():
            raise IOError("camera %r: OpenCV cannot open it" % (source,))
        if depth:  # raw frames: no conversion to 8-bit BGR (a V4L2 Z16 device gives uint16 mm)
            self.cap.set(cv2.CAP_PROP_FORMAT, -1)
            self.cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        looks_like_file = isinstance(target, str) and "://" not in target and "!" not in target \
            and not target.startswith("/dev/")
        self.is_file = looks_like_file if live is None else not live
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and fps > 0 else 30.0
        self.realtime = self.is_file if realtime is None else realtime
        self.description = "VideoCapture %r (%.0f fps%s)" % (source, self.fps, ", file" if self.is_file else "")
        self._t0 = None
        self._seq = 0
        self.ended = False
        self._latest = None  # live sources: the grabber thread's newest CameraFrame
        self._lock = threading.Lock()
        self._running = not self.is_file
        if self._running:
            self._thread = threading.Thread(target=self._grab, name="camera-grabber", daemon=True)
            self._thread.start()

    def _grab(self):
        while self._running:
            ok, bgr = self.cap.read()
            t_s = self.clock.now_s()
            if not ok:
                self.ended = True
                return
            image = self._image(bgr)
            if image is None:
                continue
            with self._lock:
                self._latest = CameraFrame(t_s, t_s, self._seq, image)
                self._seq += 1

    def _image(self, frame):
        """The frame as the runner takes it: RGB, or a depth camera's uint16 (H, W) mm; None
        for a depth frame of another type (counted in ``wrong_format``)."""
        if not self.depth:
            return self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2RGB) if frame.ndim == 3 else frame
        if frame.ndim == 3 and frame.shape[2] == 1:
            frame = frame[:, :, 0]
        if frame.dtype != np.uint16 or frame.ndim != 2:
            self.wrong_format += 1
            return None
        return frame

    def drops(self):
        return {"wrong_format": self.wrong_format} if self.depth else None

    def fileno(self):
        return None

    def read_latest(self):
        """One frame per call when due; a file's frames are due at its frame rate."""
        if not self.is_file:
            with self._lock:
                frame, self._latest = self._latest, None
            if frame is not None:
                frame = frame._replace(recv_s=self.clock.now_s())
            return frame
        if self.ended:
            return None
        now = self.clock.now_s()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self._seq / self.fps
        if self.realtime and now < due:
            return None
        ok, bgr = self.cap.read()
        t_s = due
        if not ok:
            self.ended = True
            return None
        self._seq += 1
        image = self._image(bgr)
        if image is None:
            return None
        return CameraFrame(t_s, self.clock.now_s(), self._seq - 1, image)

    def next_due_s(self):
        if self._t0 is None or not self.is_file:
            return None
        return self._t0 + self._seq / self.fps

    def close(self):
        if self._running:
            self._running = False
            self._thread.join(timeout=2.0)
        self.cap.release()


def open_camera(source, clock, size=POLICY_SIZE, sensor=DEFAULT_SENSOR):
    """The source of ``sensor`` for ``--camera SOURCE`` (see the module docstring); ``size``
    (width, height) px is the frame size a ``udp:`` camera stream must carry (other sources,
    and the scan stream, ignore it)."""
    check_sensor(sensor)
    if source.startswith("udp:"):
        rest = source[len("udp:"):]
        host, _, port = rest.rpartition(":")
        if not port.isdigit() or int(port) > 65535:
            raise ValueError("camera %r: expected udp:PORT or udp:HOST:PORT" % source)
        return SimStreamCamera(clock, int(port), host or LOOPBACK, size, sensor)
    if sensor == "laser":
        raise ValueError("camera %r: the laser's scans come from a scan stream, udp:[HOST:]PORT (sitl --sensor "
                         "laser sends them to %s)" % (source, DEFAULT_SCAN_SOURCE))
    return VideoCaptureCamera(clock, source, depth=sensor == "depth")
