"""The simulated forward camera as a UDP frame stream (default port 5600, as PX4's simulators).

Wire format (all integers little-endian). Each frame is sent as one or more datagrams;
every datagram is a 40-byte header followed by a slice of the frame's pixel bytes:

=======  ======  ============================================================
offset   type    field
=======  ======  ============================================================
0        4s      magic ``b"DFCM"``
4        u8      version, 1
5        u8      pixel format: 1 = RGB8 (H x W x 3), 2 = GRAY8 (H x W),
                 3 = DEPTH16 (H x W uint16 little-endian, mm, 0 = no depth),
                 4 = SCAN16 (1 x beams uint16 little-endian, mm per beam)
6        u16     width (px)
8        u16     height (px)
10       u16     chunk index (0-based)
12       u16     chunk count
14       u16     stream: drawn by the writer when it starts (1-65535), new at each
                 restart (0: a writer that does not say)
16       u32     frame sequence number (0, 1, 2, ... wrapping at 2**32)
20       u64     capture time, simulated time (µs)
28       u64     capture time, vehicle boot time (µs): the clock of MAVLink's
                 ``time_boot_ms`` / ``time_usec`` fields
36       u32     byte offset of this chunk in the frame's pixel bytes
=======  ======  ============================================================

Pixel bytes are row-major, top row first. DEPTH16 is the 16-bit depth image a depth camera
delivers (a RealSense's Z16 at 1 mm per unit), from the ``depth`` sensor (``sitl --sensor
depth``), on the camera's port. SCAN16 is the ``laser`` sensor's scan, width = its beams
(1081), height 1, beam 0 on the right (-135°) to the last on the left (+135°, FLU), each
the range in mm (a beam without an echo reads the 30 m range); it travels on a port of its
own (default 5602, :data:`deepflight.common.ports.SCAN_PORT`), one datagram a scan. Chunks carry at most ``CHUNK_BYTES`` pixel
bytes, so every datagram fits a 64 KiB UDP payload; an 84x84 RGB frame is one datagram.
A reader keeps the newest frame being assembled and drops an incomplete one as soon as a
newer sequence number arrives (UDP may lose or reorder chunks; a late frame is worthless).
A camera that restarts begins a new stream (a new ``stream`` number, its sequence numbers
from 0, its capture times on a clock that may have restarted too): the reader takes the new
stream from its first datagram on and tells its frames apart (:attr:`Frame.stream`).
It expects one frame size, fixed when it is made, and drops (and counts) every datagram
that does not fit it: see :class:`CameraStreamReader`.

Python 3.6 compatible: the onboard runner reads the stream with :class:`CameraStreamReader`.
"""
import random
import select
import socket
import struct
import time
from typing import NamedTuple

import numpy as np

from deepflight.common.observation import FRAME_SIZE
from deepflight.common.ports import CAMERA_PORT as DEFAULT_PORT

MAGIC = b"DFCM"
VERSION = 1
RGB8, GRAY8, DEPTH16, SCAN16 = 1, 2, 3, 4
BYTES_PER_PIXEL = {RGB8: 3, GRAY8: 1, DEPTH16: 2, SCAN16: 2}
IMAGE_FORMATS = (RGB8, GRAY8)  # what a camera reader takes unless told otherwise
HEADER = struct.Struct("<4sBBHHHHHIQQI")
CHUNK_BYTES = 60000
POLICY_SIZE = (FRAME_SIZE, FRAME_SIZE)  # (width, height) px: the simulator's default render (SPEC §1), what the policy sees
# The largest frame a reader accepts, per side: a 1920 x 1920 RGB frame is 11 MB, the most a
# reader ever holds (one buffer, allocated when it is made).
MIN_SIDE_PX, MAX_SIDE_PX = 1, 1920
# Frames this few sequence numbers behind the newest delivered one are late: 128 is 4 s of the
# simulator's 30 Hz stream, far beyond any reordering on a link that still flies.
STALE_WINDOW = 128
# read_latest reads at most this many datagrams a call: two frames' worth at the largest size
# (2 x 185 chunks), and far more than a 30 Hz stream queues between two 20 Hz loop turns.
MAX_DATAGRAMS_PER_POLL = 370
DROP_KINDS = ("malformed", "oversized", "wrong_size", "wrong_offset", "stale")


def check_size(size):
    """``size`` as (width, height) ints, or ValueError naming the accepted range."""
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError("camera size must be (width, height), got %r" % (size,))
    if not (MIN_SIDE_PX <= width <= MAX_SIDE_PX and MIN_SIDE_PX <= height <= MAX_SIDE_PX):
        raise ValueError("camera size %dx%d: each side must be in [%d, %d] px"
                         % (width, height, MIN_SIDE_PX, MAX_SIDE_PX))
    return width, height


def parse_size(text):
    """``WIDTHxHEIGHT`` (e.g. ``84x84``) as (width, height); ValueError if not, or out of range."""
    w, sep, h = str(text).strip().lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit():
        raise ValueError("camera size %r: expected WIDTHxHEIGHT, e.g. 84x84" % (text,))
    return check_size((int(w), int(h)))


class Frame(NamedTuple):
    """One camera frame with its capture time."""

    seq: int
    sim_time_us: int
    boot_time_us: int
    image: np.ndarray  # uint8 (H, W, 3) RGB or (H, W) gray; uint16 (H, W) mm for DEPTH16 and SCAN16
    stream: int = 0  # the writer's stream (the header's): a new one after each restart of the camera

    @property
    def t_s(self) -> float:
        return self.boot_time_us * 1e-6


def encode_frame(seq: int, sim_time_us: int, boot_time_us: int, image: np.ndarray, fmt=None, stream: int = 0):
    """The datagrams carrying ``image``: uint8 RGB (H, W, 3) or gray (H, W), or uint16 (H, W)
    mm as ``fmt`` DEPTH16 (the default for uint16) or SCAN16 (height 1); ``stream``: the
    writer's stream number (0-65535)."""
    image = np.asarray(image)
    if image.dtype == np.uint16:
        fmt = DEPTH16 if fmt is None else fmt
        if fmt not in (DEPTH16, SCAN16) or image.ndim != 2 or (fmt == SCAN16 and image.shape[0] != 1):
            raise ValueError("uint16 images are DEPTH16 (H, W) or SCAN16 (1, beams), got %s %s" % (fmt, image.shape))
        image = np.ascontiguousarray(image, dtype="<u2")
    else:
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.ndim == 3 and image.shape[2] == 3:
            fmt = RGB8
        elif image.ndim == 2:
            fmt = GRAY8
        else:
            raise ValueError("image must be (H, W, 3) or (H, W), got %s" % (image.shape,))
    h, w = image.shape[:2]
    data = image.tobytes()
    count = max(1, -(-len(data) // CHUNK_BYTES))
    out = []
    for i in range(count):
        off = i * CHUNK_BYTES
        out.append(HEADER.pack(MAGIC, VERSION, fmt, w, h, i, count, stream & 0xFFFF, seq & 0xFFFFFFFF,
                               sim_time_us, boot_time_us, off) + data[off:off + CHUNK_BYTES])
    return out


def _new_stream(old=None):
    """A stream number for a writer that starts: 1-65535, not ``old``."""
    while True:
        stream = random.SystemRandom().randint(1, 0xFFFF)
        if stream != old:
            return stream


class CameraStreamWriter(object):
    """Sends frames to one or more UDP addresses, as one stream until :meth:`restart`."""

    def __init__(self, targets=(("127.0.0.1", DEFAULT_PORT),)):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        self.sock.setblocking(False)
        self.targets = list(targets)
        self.seq = 0
        self.stream = _new_stream()
        self.dropped = 0

    def restart(self) -> None:
        """Begin a new stream, as a camera that restarts does: a new stream number, frames from 0."""
        self.stream = _new_stream(self.stream)
        self.seq = 0

    def send(self, sim_time_us: int, boot_time_us: int, image: np.ndarray, fmt=None) -> int:
        """Publish one frame (``fmt``: see :func:`encode_frame`); returns its sequence number."""
        seq = self.seq
        for dgram in encode_frame(seq, sim_time_us, boot_time_us, image, fmt, self.stream):
            for addr in self.targets:
                try:
                    self.sock.sendto(dgram, addr)
                except OSError:  # nobody listening (ICMP), or a full buffer: frames are droppable
                    self.dropped += 1
        self.seq += 1
        return seq

    def close(self) -> None:
        self.sock.close()


class CameraStreamReader(object):
    """Receives the stream: ``read()`` returns the next complete :class:`Frame`.

    Binds ``host:port`` (port 0 picks a free one: see :attr:`port`); the default host is
    loopback, so a frame port is open to other machines only when an address is given.

    The port is open to anyone who can reach it, so the reader trusts nothing a header
    claims. It takes frames of one size only, ``size`` = (width, height) px (default the
    policy's 84 x 84 render, SPEC §1; each side at most :data:`MAX_SIDE_PX`), in the pixel
    formats ``formats`` (default RGB8 or GRAY8; a depth reader takes DEPTH16, a scan reader
    SCAN16), into one buffer allocated here, at construction: a datagram can never make it allocate
    (issue 11: one 140-byte datagram claiming 65535 x 65535 RGB used to cost 12.9 GB). A
    chunk must sit exactly where that size's layout puts it (chunk count, index, offset and
    length all as :func:`encode_frame` writes them), so a completed frame has no holes.
    Everything else is counted and dropped (:meth:`drops`):

    - ``malformed``: shorter than the header, wrong magic, version or pixel format (one not in
      ``formats``);
    - ``oversized``: more pixel bytes than one chunk carries (``CHUNK_BYTES``);
    - ``wrong_size``: a width x height other than ``size``;
    - ``wrong_offset``: a chunk count, index, offset or length that is not the layout's, or
      a chunk whose frame header disagrees with the frame it belongs to;
    - ``stale``: a frame at or less than :data:`STALE_WINDOW` sequence numbers behind the
      newest delivered one, or behind the one being assembled (late, reordered or
      repeated), or a chunk already received.

    A datagram of another stream begins a new stream (the camera restarted): the frame being
    assembled is given up (``incomplete``), sequence numbers count afresh, and ``restarts``
    counts it. No stream is barred for having ended: a forged stream number costs the reader
    one frame, never the camera's own stream.

    ``incomplete`` counts frames given up because a newer one began before they completed.
    Every datagram received is counted in ``received``; each is either dropped (counted once,
    in one of the counters above) or taken into a frame (``chunks``), so
    ``received == chunks + sum of the drop counters``.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", size=POLICY_SIZE, formats=IMAGE_FORMATS):
        if not formats or any(f not in BYTES_PER_PIXEL for f in formats):
            raise ValueError("pixel formats %r: each one of %s" % (formats, sorted(BYTES_PER_PIXEL)))
        self.formats = tuple(formats)
        if SCAN16 in self.formats:  # a scan's width is its beams, which may exceed an image's side
            width, height = (int(v) for v in size)
            if not (1 <= width <= CHUNK_BYTES // 2 and height == 1):
                raise ValueError("scan size %dx%d: width 1..%d beams, height 1" % (width, height, CHUNK_BYTES // 2))
        else:
            width, height = check_size(size)
        self.size = (width, height)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.received = 0
        self.chunks = 0
        self.incomplete = 0
        self._drops = dict.fromkeys(DROP_KINDS, 0)
        # The one pixel buffer, sized for the largest of the formats taken at the expected
        # size (a smaller one uses its start), and the frame being assembled in it.
        self._buf = bytearray(width * height * max(BYTES_PER_PIXEL[f] for f in self.formats))
        self._seq = None  # sequence number being assembled, or None
        self._meta = None  # its (fmt, count, sim time, boot time)
        self._got = set()  # chunk indices received for it
        self._delivered = None  # sequence number of the newest frame returned
        self._stream = None  # the current stream's number (None: nothing taken yet)
        self.restarts = 0  # new streams begun after the first

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def bad(self) -> int:
        """Datagrams dropped, all reasons together."""
        return sum(self._drops.values())

    def drops(self) -> dict:
        """The drop counters by reason (see the class docstring), and ``incomplete``."""
        out = dict(self._drops)
        out["incomplete"] = self.incomplete
        return out

    def _drop(self, kind: str):
        self._drops[kind] += 1
        return None

    def _stale(self, seq: int) -> bool:
        """At or just behind the newest delivered frame, or behind the one being assembled:
        late or repeated, worthless. A seq further behind than STALE_WINDOW reads as a
        restarted sender instead, so a restart, or one forged far-ahead number, cannot
        blind the reader for long."""
        if self._delivered is not None and (self._delivered - seq) & 0xFFFFFFFF < STALE_WINDOW:
            return True
        return self._seq is not None and 0 < (self._seq - seq) & 0xFFFFFFFF < STALE_WINDOW

    def _feed(self, dgram: bytes):
        self.received += 1
        if len(dgram) < HEADER.size:
            return self._drop("malformed")
        magic, ver, fmt, w, h, idx, count, stream, seq, t_sim, t_boot, off = HEADER.unpack_from(dgram)
        if magic != MAGIC or ver != VERSION or fmt not in self.formats:
            return self._drop("malformed")
        n = len(dgram) - HEADER.size
        if n > CHUNK_BYTES:
            return self._drop("oversized")
        if (w, h) != self.size:
            return self._drop("wrong_size")
        size = w * h * BYTES_PER_PIXEL[fmt]
        expect_count = -(-size // CHUNK_BYTES)
        if count != expect_count or idx >= count or off != idx * CHUNK_BYTES or n != min(CHUNK_BYTES, size - off):
            return self._drop("wrong_offset")
        if stream != self._stream:
            self._begin_stream(stream)
        if self._stale(seq):
            return self._drop("stale")
        if seq != self._seq:
            if self._seq is not None:
                self.incomplete += 1
            self._seq, self._meta, self._got = seq, (fmt, count, t_sim, t_boot), set()
        elif self._meta[:2] != (fmt, count):
            return self._drop("wrong_offset")
        if idx in self._got:
            return self._drop("stale")
        self.chunks += 1
        self._buf[off:off + n] = memoryview(dgram)[HEADER.size:]
        self._got.add(idx)
        if len(self._got) < count:
            return None
        _, _, t_sim, t_boot = self._meta
        if fmt in (DEPTH16, SCAN16):
            image = np.frombuffer(self._buf, dtype="<u2", count=w * h).reshape(h, w).astype(np.uint16)
        else:
            shape = (h, w, 3) if fmt == RGB8 else (h, w)
            image = np.frombuffer(self._buf, dtype=np.uint8, count=size).reshape(shape).copy()
        self._seq, self._meta, self._got = None, None, set()
        self._delivered = seq
        return Frame(seq, t_sim, t_boot, image, stream)

    def _begin_stream(self, stream):
        if self._stream is not None:
            self.restarts += 1
        if self._seq is not None:
            self.incomplete += 1
        self._stream, self._seq, self._meta, self._got, self._delivered = stream, None, None, set(), None

    def read(self, timeout_s=1.0, max_datagrams=None):
        """The next complete :class:`Frame`, or None after ``timeout_s`` (wall clock; None:
        wait for ever) without one, or once ``max_datagrams`` (None: no limit) were read
        without completing one: a flood of datagrams cannot keep the caller here."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        taken = 0
        while max_datagrams is None or taken < max_datagrams:
            try:
                dgram = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                select.select([self.sock], [], [], left)
                continue
            taken += 1
            frame = self._feed(dgram)
            if frame is not None:
                return frame
        return None

    def read_latest(self, max_datagrams=MAX_DATAGRAMS_PER_POLL):
        """The newest complete frame among the datagrams waiting now (older ones dropped: a
        late frame is worthless), or None; reads at most ``max_datagrams`` of them, so a
        flood leaves the caller's loop its turn (the rest wait for the next call)."""
        newest = None
        taken0 = self.received
        while self.received - taken0 < max_datagrams:
            f = self.read(timeout_s=0.0, max_datagrams=max_datagrams - (self.received - taken0))
            if f is None:
                break
            newest = f
        return newest

    def close(self) -> None:
        self.sock.close()
