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

Every source has ``fileno()`` (or None) for select, and ``read_latest()``: the newest
complete frame waiting, older ones dropped (a late frame is worthless to a reactive
policy), or None. Python 3.6 compatible.
"""
import threading
from typing import NamedTuple

from deepflight.link.camera_stream import POLICY_SIZE, CameraStreamReader
from deepflight.common.ports import CAMERA_PORT

DEFAULT_SOURCE = "udp:%d" % CAMERA_PORT
LOOPBACK = "127.0.0.1"  # where a udp: source without a HOST listens: this machine only


class CameraFrame(NamedTuple):
    t_s: float  # capture time, seconds on the source's clock: what the stacker spaces by
    recv_s: float  # the runner's clock when the loop took the frame: what staleness is judged by
    seq: int
    image: object  # uint8 (H, W, 3) RGB or (H, W) gray


class SimStreamCamera(object):
    """The simulator's UDP frame stream (see :mod:`deepflight.link.camera_stream`)."""

    on_vehicle_clock = True  # capture times on the vehicle's boot clock, as its telemetry's time_boot_ms

    def __init__(self, clock, port=CAMERA_PORT, host=LOOPBACK, size=POLICY_SIZE):
        self.clock = clock
        self.reader = CameraStreamReader(port, host, size)
        self.description = "sim stream udp %s:%d (%dx%d frames)" % ((host, self.reader.port) + self.reader.size)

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
        return CameraFrame(newest.t_s, self.clock.now_s(), newest.seq, newest.image)

    def close(self):
        self.reader.close()


class VideoCaptureCamera(object):
    """Anything ``cv2.VideoCapture`` opens. ``realtime`` paces a video file at its frame rate.

    A live source (device, URL, pipeline) is read by a grabber thread that keeps only the
    newest frame, so the control loop never blocks on the camera; a file is read in the loop.
    """

    def __init__(self, clock, source, realtime=None, live=None):
        import cv2

        self._cv2 = cv2
        self.clock = clock
        target = int(source) if isinstance(source, str) and source.isdigit() else source
        self.cap = cv2.VideoCapture(target)
        if not self.cap.isOpened():
            raise IOError("camera %r: OpenCV cannot open it" % (source,))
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
            image = self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else bgr
            with self._lock:
                self._latest = CameraFrame(t_s, t_s, self._seq, image)
                self._seq += 1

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
        image = self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else bgr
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


def open_camera(source, clock, size=POLICY_SIZE):
    """The camera for ``--camera SOURCE`` (see the module docstring); ``size`` (width,
    height) px is the frame size a ``udp:`` stream must carry (other sources ignore it)."""
    if source.startswith("udp:"):
        rest = source[len("udp:"):]
        host, _, port = rest.rpartition(":")
        if not port.isdigit() or int(port) > 65535:
            raise ValueError("camera %r: expected udp:PORT or udp:HOST:PORT" % source)
        return SimStreamCamera(clock, int(port), host or LOOPBACK, size)
    return VideoCaptureCamera(clock, source)
