"""A seeded UDP relay that impairs a link, for tests and benchmarks (issue 30).

:class:`Relay` sits between two UDP ends. It listens on one port (``port``): what arrives
there goes on to a fixed destination (``dest``) with the ``forward`` impairments; what the
destination sends back goes to whoever last wrote to ``port`` with the ``back`` impairments.
For the MAVLink link the vehicle is told to send to the relay (``sitl --target
127.0.0.1:PORT``) and the relay's destination is the runner's ``udpin`` port: ``forward`` is
the downlink (telemetry, heartbeats, ACKs), ``back`` the uplink (setpoints, commands). The
runner answers the address it heard from, the relay's; the vehicle answers whoever writes to
it, the relay again: neither end is told anything.

Each direction has its own :class:`Impairment`: independent loss, loss in bursts (a
Gilbert-Elliott channel: a datagram starts a burst with probability ``burst``, a burst lasts
``burst_len`` datagrams on average, and everything in it is lost), a fixed delay plus a
uniform jitter (a jitter wider than the spacing of datagrams reorders them, as on a real
radio with retries), duplication (the copy ``duplicate_gap_s`` later), reordering (a datagram
held back ``reorder_s`` so that later ones overtake it) and blackouts (nothing passes), either
scheduled (``blackouts``: (start, duration) pairs in seconds from :meth:`Relay.start`) or
commanded (:meth:`Relay.blackout`). Every random draw comes from one ``numpy`` generator per
direction seeded from ``seed``: the same seed and the same traffic give the same fate to each
datagram. :attr:`Relay.stats` counts what each direction received, lost (independently, in
bursts, in blackouts), duplicated, reordered and delivered.

A direction may also carry a ``hook``: a callable that turns each datagram into the list of
datagrams to send instead (``[]`` drops it), before the impairments; :class:`CameraFaults` is
one, for the frame stream of :mod:`deepflight.link.camera_stream`: a frozen image (new
timestamps, the old pixels), a frozen timestamp (the old frame again under a new sequence
number), a stall, late frames, half rate, frames out of order.

The relay runs in a thread of the caller's process (:meth:`Relay.start`, :meth:`Relay.stop`)
or as a command (``deepflight relay``). It reads the wall clock through an injected clock.
"""
import heapq
import select
import socket
import struct
import threading
from dataclasses import dataclass, field

import numpy as np

from deepflight.common.clock import MonotonicClock
from deepflight.link.camera_stream import HEADER

FORWARD, BACK = "forward", "back"


@dataclass(frozen=True)
class Impairment:
    """What one direction of the link does to each datagram."""

    loss: float = 0.0  # probability a datagram is lost, independently of the others
    burst: float = 0.0  # probability a datagram starts a burst of losses
    burst_len: float = 5.0  # mean datagrams in a burst (geometric)
    delay_s: float = 0.0  # fixed one-way delay
    jitter_s: float = 0.0  # uniform in [-jitter, +jitter] around the delay (never below 0)
    duplicate: float = 0.0  # probability a datagram is sent twice
    duplicate_gap_s: float = 0.03  # the copy this much later
    reorder: float = 0.0  # probability a datagram is held back so that later ones overtake it
    reorder_s: float = 0.08  # how long it is held back
    blackouts: tuple = ()  # ((start_s, duration_s), ...) from Relay.start: nothing passes

    def __post_init__(self):
        for name in ("loss", "burst", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError("%s=%r must be a probability in [0, 1]" % (name, v))
        for name in ("delay_s", "jitter_s", "duplicate_gap_s", "reorder_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError("%s must be >= 0 s" % name)
        if self.burst_len < 1.0:
            raise ValueError("burst_len=%r must be >= 1 datagram" % self.burst_len)


def _zero_stats():
    return {"received": 0, "lost": 0, "lost_in_burst": 0, "lost_in_blackout": 0, "duplicated": 0,
            "reordered": 0, "delivered": 0}


@dataclass
class _Direction:
    impairment: Impairment
    rng: np.random.Generator
    hook: object = None
    stats: dict = field(default_factory=_zero_stats)
    burst_left: int = 0
    blackout_until: float = -1.0

    def fate(self, now, start):
        """The delays (s) after which this datagram goes out: [] lost, two: duplicated."""
        imp, st, rng = self.impairment, self.stats, self.rng
        st["received"] += 1
        # one draw of each kind per datagram, whatever happens to it: the same seed gives each
        # datagram the same fate whichever impairments are switched on
        u_loss, u_burst, u_dup, u_reorder, u_jitter, burst_len = (
            rng.random(), rng.random(), rng.random(), rng.random(), rng.random(),
            rng.geometric(1.0 / imp.burst_len))
        t = now - start
        if now < self.blackout_until or any(s <= t < s + d for s, d in imp.blackouts):
            st["lost_in_blackout"] += 1
            return []
        if self.burst_left > 0:
            self.burst_left -= 1
            st["lost_in_burst"] += 1
            return []
        if u_burst < imp.burst:
            self.burst_left = int(burst_len) - 1
            st["lost_in_burst"] += 1
            return []
        if u_loss < imp.loss:
            st["lost"] += 1
            return []
        delay = max(0.0, imp.delay_s + (2.0 * u_jitter - 1.0) * imp.jitter_s)
        if u_reorder < imp.reorder:
            delay += imp.reorder_s
            st["reordered"] += 1
        delays = [delay]
        if u_dup < imp.duplicate:
            delays.append(delay + imp.duplicate_gap_s)
            st["duplicated"] += 1
        return delays


class Relay(object):
    """A UDP relay on ``host:port`` (0: a free port, see :attr:`port`) toward ``dest``."""

    def __init__(self, dest, port=0, host="127.0.0.1", forward=Impairment(), back=Impairment(), seed=0,
                 clock=None, forward_hook=None, back_hook=None):
        self.dest = (socket.gethostbyname(dest[0]), int(dest[1]))
        self.clock = clock or MonotonicClock()
        seeds = np.random.SeedSequence(seed).spawn(2)
        self.dirs = {FORWARD: _Direction(forward, np.random.default_rng(seeds[0]), forward_hook),
                     BACK: _Direction(back, np.random.default_rng(seeds[1]), back_hook)}
        self.near = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where the first end writes
        self.near.bind((host, port))
        self.far = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # toward dest, and its answers
        self.far.bind((host, 0))
        for s in (self.near, self.far):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            s.setblocking(False)
        self.peer = None  # whoever last wrote to the near port: where answers go
        self._queue = []  # (due, n, socket, data, addr)
        self._n = 0
        self._lock = threading.Lock()
        self._thread = None
        self._running = False
        self._start = self.clock.now_s()

    @property
    def port(self):
        return self.near.getsockname()[1]

    @property
    def stats(self):
        """Counters per direction: {"forward": {...}, "back": {...}} (see the module docstring)."""
        with self._lock:
            return {k: dict(d.stats) for k, d in self.dirs.items()}

    def set_impairment(self, direction=None, **changes):
        """Change one direction's impairments (None: both) from now on, e.g. ``loss=0.2``."""
        with self._lock:
            for name in ((direction,) if direction else (FORWARD, BACK)):
                d = self.dirs[name]
                d.impairment = Impairment(**dict(d.impairment.__dict__, **changes))

    def blackout(self, seconds, direction=None):
        """Nothing passes in ``direction`` (None: both) for ``seconds`` from now."""
        with self._lock:
            until = self.clock.now_s() + seconds
            for name in ((direction,) if direction else (FORWARD, BACK)):
                self.dirs[name].blackout_until = until

    # -- the loop -------------------------------------------------------------------------
    def _take(self, sock, name, out_sock, addr_of):
        while True:
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send: nobody listening yet
                continue
            if sock is self.near:
                self.peer = addr
            now = self.clock.now_s()
            d = self.dirs[name]
            with self._lock:
                datagrams = d.hook(data, now) if d.hook is not None else [data]
                extra = getattr(d.hook, "extra_delay_s", 0.0)
                for dgram in datagrams:
                    for delay in d.fate(now, self._start):
                        self._n += 1
                        heapq.heappush(self._queue, (now + extra + delay, self._n, out_sock, dgram, addr_of, name))

    def _flush(self):
        now = self.clock.now_s()
        while self._queue and self._queue[0][0] <= now:
            _, _, sock, data, addr_of, name = heapq.heappop(self._queue)
            addr = addr_of()
            if addr is None:
                continue
            try:
                sock.sendto(data, addr)
                self.dirs[name].stats["delivered"] += 1
            except OSError:
                pass

    def poll(self, timeout_s):
        """Handle what arrives within ``timeout_s`` and send what is due (the thread's turn)."""
        if self._queue:
            timeout_s = max(0.0, min(timeout_s, self._queue[0][0] - self.clock.now_s()))
        readable, _, _ = select.select([self.near, self.far], [], [], timeout_s)
        if self.near in readable:
            self._take(self.near, FORWARD, self.far, lambda: self.dest)
        if self.far in readable:
            self._take(self.far, BACK, self.near, lambda: self.peer)
        self._flush()

    def run(self):
        self._running = True
        while self._running:
            self.poll(0.05)

    def start(self):
        """Relay in a daemon thread from now (scheduled blackouts count from here)."""
        self._start = self.clock.now_s()
        self._thread = threading.Thread(target=self.run, name="udp-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.near.close()
        self.far.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# -- the camera stream's faults ------------------------------------------------------------
_SEQ = struct.Struct("<I")
_SEQ_AT = 16  # the frame sequence number's offset in the stream's header


class CameraFaults(object):
    """A :class:`Relay` hook for the frame stream: set :attr:`mode` (any time) to

    - None: frames pass as they are;
    - ``"freeze_image"``: the image taken when the mode was set, again and again, in each new
      frame's datagrams (its sequence number and capture times): a driver repeating a buffer;
    - ``"freeze_time"``: that whole frame again (its capture time too) under each new frame's
      sequence number: a camera repeating its last frame;
    - ``"stall"``: nothing;
    - ``"late"``: every frame ``late_s`` later (the relay's delay is added);
    - ``"half_rate"``: every other frame;
    - ``"reorder"``: each pair of frames swapped (the older after the newer).

    Frames are told apart by sequence number; each chunk keeps its place, so frames of
    several datagrams work too. :attr:`counts` says how many datagrams each mode touched.
    """

    def __init__(self, late_s=0.2):
        self.late_s = late_s
        self._mode = None
        self._frozen = {}  # chunk index -> datagram of the frozen frame
        self._last = {}  # chunk index -> datagram of the newest frame seen
        self._held = []  # reorder: the datagrams of the frame waiting for its successor
        self._held_seq = None
        self.counts = {}

    @property
    def mode(self):
        return self._mode

    @mode.setter
    def mode(self, value):
        if value not in (None, "freeze_image", "freeze_time", "stall", "late", "half_rate", "reorder"):
            raise ValueError("unknown camera fault %r" % (value,))
        self._frozen = dict(self._last)
        self._held, self._held_seq = [], None
        self._mode = value

    def __call__(self, data, now):
        if len(data) < HEADER.size:
            return [data]
        seq = _SEQ.unpack_from(data, _SEQ_AT)[0]
        idx = struct.unpack_from("<H", data, 10)[0]
        mode = self._mode
        self.counts[mode] = self.counts.get(mode, 0) + 1
        self._last[idx] = data
        if mode is None:
            return [data]
        if mode == "stall":
            return []
        if mode == "half_rate":
            return [data] if seq % 2 == 0 else []
        if mode == "freeze_image":
            old = self._frozen.get(idx)
            return [data[:HEADER.size] + old[HEADER.size:]] if old is not None and len(old) == len(data) else [data]
        if mode == "freeze_time":
            old = self._frozen.get(idx)
            if old is None:
                return [data]
            return [old[:_SEQ_AT] + _SEQ.pack(seq) + old[_SEQ_AT + 4:]]
        if mode == "reorder":
            if self._held_seq is None or self._held_seq == seq:
                self._held_seq = seq
                self._held.append(data)
                return []
            out = [data] + self._held  # the newer frame first, then the older one
            self._held, self._held_seq = [], None
            return out
        return [data]  # "late": the relay delays it by extra_delay_s

    @property
    def extra_delay_s(self):
        """What the relay adds to its own delay for each datagram now."""
        return self.late_s if self._mode == "late" else 0.0


def camera_relay(dest, faults, port=0, seed=0):
    """A one-way :class:`Relay` for the frame stream toward ``dest`` with ``faults`` (a :class:`CameraFaults`)."""
    return Relay(dest, port=port, seed=seed, forward_hook=faults)
