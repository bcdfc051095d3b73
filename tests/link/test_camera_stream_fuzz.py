"""The frame port against hostile input (issue 11): random and mutated datagrams, huge
claimed sizes and offsets, stale sequence numbers. The reader must keep delivering the
valid frames sent afterwards, never allocate from a header's claim (memory stays bounded)
and count every datagram it drops under the reason it was dropped for.

Everything goes over loopback UDP to a real reader socket, one datagram at a time and
drained after each (loopback delivers synchronously, so nothing is lost to a full buffer
and the counters can be checked exactly). Loops are bounded and the generator seeded.
"""
import hashlib
import socket
import tracemalloc

import numpy as np
import pytest

from deepflight.link.camera_stream import (CHUNK_BYTES, DROP_KINDS, GRAY8, HEADER, MAGIC, MAX_SIDE_PX,
                                                       RGB8, STALE_WINDOW, VERSION, CameraStreamReader, check_size,
                                                       encode_frame, parse_size)

MAX_UDP = 65507  # the largest IPv4 UDP payload


def _header(w, h, idx=0, count=1, seq=0, off=0, fmt=RGB8, magic=MAGIC, ver=VERSION, t_us=1):
    return HEADER.pack(magic, ver, fmt, w, h, idx, count, 0, seq & 0xFFFFFFFF, t_us, t_us, off)


def _digest(image):
    return image.shape, hashlib.sha256(image.tobytes()).hexdigest()


class _Port:
    """A reader and a sender on loopback; ``send`` delivers one datagram and drains the reader,
    keeping each frame's sequence number and a digest of its pixels (not the pixels: the
    memory peak measured is the reader's, not the test's)."""

    def __init__(self, size):
        self.reader = CameraStreamReader(port=0, host="127.0.0.1", size=size)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", self.reader.port)
        self.sent = 0
        self.frames = []

    def send(self, dgram):
        self.tx.sendto(dgram, self.addr)
        self.sent += 1
        while True:
            f = self.reader.read(timeout_s=0.0)
            if f is None:
                return
            self.frames.append((f.seq, _digest(f.image)))

    def close(self):
        self.tx.close()
        self.reader.close()


# How many of each structured attack one run sends, by the drop counter each must land in.
ATTACKS = {"malformed": 900, "wrong_size": 800, "wrong_offset": 800, "oversized": 200, "stale": 300}


def _attack(rng, kind, size, seq, good):
    """One hostile datagram that the reader must drop as ``kind``; made when sent, so the
    test itself holds one datagram at a time and the memory peak is the reader's."""
    w, h = size
    n = w * h * 3
    if kind == "malformed":
        r = rng.random()
        if r < 0.2:  # shorter than a header
            return rng.integers(0, 256, int(rng.integers(0, HEADER.size)), dtype=np.uint8).tobytes()
        if r < 0.7:  # random bytes, short and long
            k = int(rng.integers(HEADER.size, 2000)) if r < 0.6 else int(rng.integers(HEADER.size, MAX_UDP))
            return rng.integers(0, 256, k, dtype=np.uint8).tobytes()
        which = int(rng.integers(0, 3))  # wrong magic, version or pixel format on an otherwise right header
        hdr = _header(w, h, magic=b"DFCN") if which == 0 else _header(w, h, ver=int(rng.integers(2, 256))) \
            if which == 1 else _header(w, h, fmt=int(rng.choice([0, 3, 4, 255])))
        return hdr + bytes(min(n, CHUNK_BYTES))
    if kind == "wrong_size":  # huge and odd claimed sizes: 65535 x 65535 RGB is 12.9 GB
        cw, ch = (65535, 65535) if rng.random() < 0.3 else (int(rng.integers(0, 65536)), int(rng.integers(0, 65536)))
        if (cw, ch) == size:
            cw += 1
        return _header(cw, ch, count=int(rng.integers(0, 65536)), seq=seq, fmt=int(rng.choice([RGB8, GRAY8])),
                       off=int(rng.integers(0, 2 ** 32))) + bytes(int(rng.integers(0, 100)))
    if kind == "wrong_offset":  # the right size, a chunk that is not where its layout puts it
        count = -(-n // CHUNK_BYTES)
        op = int(rng.integers(0, 4))
        idx, off, cnt, length = 0, 0, count, min(CHUNK_BYTES, n)
        if op == 0:
            off = int(rng.integers(1, 2 ** 32))  # huge offsets
        elif op == 1:
            cnt = int(rng.choice([0, count + 1, 65535]))  # a wrong chunk count
        elif op == 2:
            idx = int(rng.integers(count, 65536))  # an index past the count
            off = idx * CHUNK_BYTES & 0xFFFFFFFF
        else:
            length = int(rng.integers(0, length))  # a short chunk: it would leave a hole
        return _header(w, h, idx, cnt, seq, off) + bytes(length)
    if kind == "oversized":  # more pixel bytes than a chunk carries
        return _header(w, h) + bytes(int(rng.integers(CHUNK_BYTES + 1, MAX_UDP - HEADER.size + 1)))
    # stale: a valid chunk of the frame just delivered, or of one a little behind it
    dgrams = encode_frame(seq - int(rng.integers(0, 40)), 1, 1, good)
    return dgrams[int(rng.integers(0, len(dgrams)))]


@pytest.mark.parametrize("size", [(84, 84), (640, 480)])
def test_fuzzed_frame_port_keeps_delivering_with_bounded_memory(size):
    rng = np.random.default_rng(11)
    w, h = size
    tracemalloc.start()
    port = _Port(size)
    try:
        seq = 1000
        # A good frame first, so "stale" has something to be stale against.
        good = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        for d in encode_frame(seq, 1, 1, good):
            port.send(d)
        assert port.frames == [(seq, _digest(good))]

        schedule = [kind for kind, count in ATTACKS.items() for _ in range(count)]
        expect = dict.fromkeys(DROP_KINDS, 0)
        for i in rng.permutation(len(schedule)):
            kind = schedule[i]
            port.send(_attack(rng, kind, size, seq, good))
            expect[kind] += 1
        drops = port.reader.drops()
        assert len(port.frames) == 1, "a hostile datagram completed a frame"
        for kind in DROP_KINDS:
            assert drops[kind] == expect[kind], (kind, drops, expect)
        assert port.reader.received == port.sent == port.reader.chunks + port.reader.bad

        # Mutations of valid frames: bytes flipped, truncated, extended, header fields
        # rewritten. Whatever each becomes, it is either dropped and counted or taken as a
        # chunk: nothing is lost from the books.
        n_mut = 2000
        for k in range(n_mut):
            img = rng.integers(0, 256, (h, w, 3) if rng.random() < 0.5 else (h, w), dtype=np.uint8)
            dgrams = encode_frame(int(rng.integers(0, 2 ** 32)), k, k, img)
            d = bytearray(dgrams[int(rng.integers(0, len(dgrams)))])
            op = int(rng.integers(0, 4))
            if op == 0:
                for _ in range(int(rng.integers(1, 8))):
                    d[int(rng.integers(0, min(len(d), 64)))] = int(rng.integers(0, 256))
            elif op == 1:
                d = d[:int(rng.integers(0, len(d)))]
            elif op == 2:
                d = d + bytes(int(rng.integers(1, min(2000, MAX_UDP - len(d) + 1))))
            else:  # a field rewritten to an extreme: width, height, index, count or offset
                field = int(rng.choice([6, 8, 10, 12, 36]))
                width = 4 if field == 36 else 2
                d[field:field + width] = int(rng.choice([0, 1, 2 ** (8 * width) - 1])).to_bytes(width, "little")
            port.send(bytes(d))
        assert port.reader.received == port.sent == port.reader.chunks + port.reader.bad
        assert sum(port.reader.drops()[k] for k in DROP_KINDS) == port.reader.bad

        # Valid frames afterwards, with hostile datagrams between their chunks: all arrive,
        # byte for byte. (Far from every sequence number used so far: a mutated frame may
        # have been taken with any number, and STALE_WINDOW behind it would be late.)
        before = len(port.frames)
        sent_frames = []
        for j in range(30):
            img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            s = seq + 10 ** 6 + j
            sent_frames.append((s, _digest(img)))
            for d in encode_frame(s, 5 + j, 5 + j, img):
                port.send(_header(65535, 65535, seq=s) + bytes(100))
                port.send(rng.integers(0, 256, 200, dtype=np.uint8).tobytes())
                port.send(d)
        got = dict(port.frames[before:])
        for s, digest in sent_frames:
            assert got.get(s) == digest, "valid frame %d not delivered intact" % s
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        port.close()
    # One buffer of the expected size, a few frames and the test's own arrays: megabytes,
    # never the gigabytes a header claimed (65535 x 65535 x 3 = 12.9 GB).
    assert peak < 16 * 2 ** 20, "peak %.1f MB" % (peak / 2 ** 20)


def test_stale_window_and_restarts():
    """Late frames are dropped; a sender that restarted (seq far behind) is taken again."""
    port = _Port((84, 84))
    img = np.zeros((84, 84), np.uint8)
    try:
        for s in (5000, 5001, 5000, 4990, 5001 - STALE_WINDOW + 1, 0, 1, 1):
            port.send(encode_frame(s, s, s, img)[0])
        assert [s for s, _ in port.frames] == [5000, 5001, 0, 1]
        assert port.reader.drops()["stale"] == 4
    finally:
        port.close()


def test_sizes_are_checked():
    assert parse_size("84x84") == (84, 84) and parse_size(" 640X480 ") == (640, 480)
    for bad in ("84", "x84", "84x", "-1x5", "0x84", "%dx1" % (MAX_SIDE_PX + 1), "axb"):
        with pytest.raises(ValueError):
            parse_size(bad)
    with pytest.raises(ValueError):
        check_size((65535, 65535))
    with pytest.raises(ValueError):
        CameraStreamReader(port=0, host="127.0.0.1", size=(65535, 65535))


def test_default_binds_loopback():
    reader = CameraStreamReader(port=0)
    try:
        assert reader.sock.getsockname()[0] == "127.0.0.1"
    finally:
        reader.close()
