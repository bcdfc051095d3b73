"""The simulated forward camera as a UDP frame stream (default port 5600, as PX4's simulators).

Wire format (all integers little-endian). Each frame is sent as one or more datagrams;
every datagram is a 40-byte header followed by a slice of the frame's pixel bytes:

=======  ======  ============================================================
offset   type    field
=======  ======  ============================================================
0        4s      magic ``b"DFCM"``
4        u8      version, 1
5        u8      pixel format: 1 = RGB8 (H x W x 3), 2 = GRAY8 (H x W)
6        u16     width (px)
8        u16     height (px)
10       u16     chunk index (0-based)
12       u16     chunk count
14       u16     reserved, 0
16       u32     frame sequence number (0, 1, 2, ... wrapping at 2**32)
20       u64     capture time, simulated time (µs)
28       u64     capture time, vehicle boot time (µs): the clock of MAVLink's
                 ``time_boot_ms`` / ``time_usec`` fields
36       u32     byte offset of this chunk in the frame's pixel bytes
=======  ======  ============================================================

Pixel bytes are row-major, top row first. Chunks carry at most ``CHUNK_BYTES`` pixel
bytes, so every datagram fits a 64 KiB UDP payload; an 84x84 RGB frame is one datagram.
A reader keeps the newest frame being assembled and drops an incomplete one as soon as a
newer sequence number arrives (UDP may lose or reorder chunks; a late frame is worthless).

Python 3.6 compatible: the onboard runner reads the stream with :class:`CameraStreamReader`.
"""
import select
import socket
import struct
import time
from typing import NamedTuple

import numpy as np

MAGIC = b"DFCM"
VERSION = 1
RGB8, GRAY8 = 1, 2
HEADER = struct.Struct("<4sBBHHHHHIQQI")
CHUNK_BYTES = 60000
DEFAULT_PORT = 5600


class Frame(NamedTuple):
    """One camera frame with its capture time."""

    seq: int
    sim_time_us: int
    boot_time_us: int
    image: np.ndarray  # uint8 (H, W, 3) RGB or (H, W) gray

    @property
    def t_s(self) -> float:
        return self.boot_time_us * 1e-6


def encode_frame(seq: int, sim_time_us: int, boot_time_us: int, image: np.ndarray):
    """The datagrams carrying ``image`` (uint8 RGB (H, W, 3) or gray (H, W))."""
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
        out.append(HEADER.pack(MAGIC, VERSION, fmt, w, h, i, count, 0, seq & 0xFFFFFFFF,
                               sim_time_us, boot_time_us, off) + data[off:off + CHUNK_BYTES])
    return out


class CameraStreamWriter(object):
    """Sends frames to one or more UDP addresses."""

    def __init__(self, targets=(("127.0.0.1", DEFAULT_PORT),)):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        self.sock.setblocking(False)
        self.targets = list(targets)
        self.seq = 0
        self.dropped = 0

    def send(self, sim_time_us: int, boot_time_us: int, image: np.ndarray) -> int:
        """Publish one frame; returns its sequence number."""
        seq = self.seq
        for dgram in encode_frame(seq, sim_time_us, boot_time_us, image):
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

    Binds ``host:port`` (port 0 picks a free one: see :attr:`port`). Malformed datagrams
    are counted in :attr:`bad` and skipped.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "0.0.0.0"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.bad = 0
        self.incomplete = 0
        self._seq = None
        self._buf = None
        self._got = None
        self._meta = None

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _feed(self, dgram: bytes):
        if len(dgram) < HEADER.size:
            self.bad += 1
            return None
        magic, ver, fmt, w, h, idx, count, _, seq, t_sim, t_boot, off = HEADER.unpack_from(dgram)
        payload = dgram[HEADER.size:]
        size = w * h * (3 if fmt == RGB8 else 1)
        if magic != MAGIC or ver != VERSION or fmt not in (RGB8, GRAY8) or count == 0 or idx >= count \
                or off + len(payload) > size or size == 0:
            self.bad += 1
            return None
        if seq != self._seq:
            if self._seq is not None and self._got is not None and len(self._got) < self._meta[2]:
                self.incomplete += 1
            self._seq, self._buf, self._got = seq, bytearray(size), set()
            self._meta = (fmt, (w, h), count, t_sim, t_boot)
        elif self._meta[:3] != (fmt, (w, h), count):
            self.bad += 1
            return None
        self._buf[off:off + len(payload)] = payload
        self._got.add(idx)
        if len(self._got) == count:
            fmt, (w, h), _, t_sim, t_boot = self._meta
            shape = (h, w, 3) if fmt == RGB8 else (h, w)
            image = np.frombuffer(bytes(self._buf), dtype=np.uint8).reshape(shape)
            self._got = None
            self._seq = None
            return Frame(seq, t_sim, t_boot, image)
        return None

    def read(self, timeout_s=1.0):
        """The next complete :class:`Frame`, or None after ``timeout_s`` (wall clock; None:
        wait for ever) without one."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            try:
                dgram = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                select.select([self.sock], [], [], left)
                continue
            frame = self._feed(dgram)
            if frame is not None:
                return frame

    def close(self) -> None:
        self.sock.close()
