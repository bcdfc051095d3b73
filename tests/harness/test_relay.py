"""The link impairment relay (harness/relay.py) over real loopback UDP: each impairment does what
it says, in each direction, and the same seed gives each datagram the same fate."""
import socket
import struct
import threading
import time

import numpy as np
import pytest

from deepflight.harness.relay import BACK, FORWARD, CameraFaults, Impairment, Relay, camera_relay
from deepflight.link.camera_stream import CameraStreamReader, CameraStreamWriter


def _sock():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)  # read only after all was sent
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.02)
    return s


def _drain(sock, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            out.append((time.monotonic(), sock.recvfrom(65536)[0]))
        except socket.timeout:
            pass
    return out


class _Collector(threading.Thread):
    """Receives on ``sock`` in a thread, with arrival times, until stopped."""

    def __init__(self, sock):
        super().__init__(daemon=True)
        self.sock, self.got, self.running = sock, [], True
        self.start()

    def run(self):
        while self.running:
            try:
                self.got.append((time.monotonic(), self.sock.recvfrom(65536)[0]))
            except socket.timeout:
                pass

    def stop(self):
        self.running = False
        self.join()
        return self.got


def _through(forward=Impairment(), back=Impairment(), n=200, seed=3, gap_s=0.002, wait_s=0.4):
    """n numbered datagrams each way; what each end received, with arrival times, and the stats."""
    near, far = _sock(), _sock()
    relay = Relay(far.getsockname(), forward=forward, back=back, seed=seed).start()
    try:
        sent = {}
        near.sendto(b"hello", ("127.0.0.1", relay.port))  # the near end speaks first, as the vehicle does
        assert _drain(far, 0.2)[0][1] == b"hello"
        c_far, c_near = _Collector(far), _Collector(near)
        for i in range(n):
            sent[i] = time.monotonic()
            near.sendto(struct.pack("<I", i), ("127.0.0.1", relay.port))
            far.sendto(struct.pack("<I", i), relay.far.getsockname())  # the far end answers the relay
            time.sleep(gap_s)
        time.sleep(wait_s)
        got_far, got_near = c_far.stop(), c_near.stop()
        stats = relay.stats
    finally:
        relay.stop()
        near.close()
        far.close()
    seq = lambda got: [(t, struct.unpack("<I", d)[0]) for t, d in got]  # noqa: E731
    return sent, seq(got_far), seq(got_near), stats


def test_a_clean_relay_passes_everything_in_order_both_ways():
    sent, fwd, back, stats = _through(n=100)
    assert [i for _, i in fwd] == list(range(100)) and [i for _, i in back] == list(range(100))
    assert stats[FORWARD]["delivered"] == 101 and stats[BACK]["delivered"] == 100


@pytest.mark.parametrize("loss", [0.05, 0.2, 0.5])
def test_loss_drops_about_its_share_in_one_direction_only(loss):
    sent, fwd, back, stats = _through(forward=Impairment(loss=loss), n=400)
    got = len(fwd)
    assert abs((400 - got) / 400 - loss) < 0.08 and len(back) == 400
    assert stats[FORWARD]["lost"] + 1 == 400 + 1 - got  # "hello" passed


def test_the_same_seed_gives_each_datagram_the_same_fate():
    a = _through(back=Impairment(loss=0.3, duplicate=0.2), n=150, seed=7)[2]
    b = _through(back=Impairment(loss=0.3, duplicate=0.2), n=150, seed=7)[2]
    assert sorted(i for _, i in a) == sorted(i for _, i in b)  # lost and copied alike (arrival order is timing's)
    assert len(a) != len(set(i for _, i in a))


def test_delay_jitter_duplication_and_reordering():
    sent, fwd, back, stats = _through(forward=Impairment(delay_s=0.05, jitter_s=0.02), n=100, wait_s=0.5)
    lat = [t - sent[i] for t, i in fwd]
    # 50 +- 20 ms, measured from a sender thread that may lose the CPU between stamp and send
    assert np.median(lat) == pytest.approx(0.05, abs=0.015) and np.percentile(lat, 10) > 0.025
    assert np.percentile(lat, 90) < 0.09
    sent, fwd, back, stats = _through(back=Impairment(duplicate=0.3, reorder=0.3, reorder_s=0.02), n=200)
    ids = [i for _, i in back]
    assert len(ids) > 200 and len(set(ids)) == 200  # copies, nothing lost
    assert any(b < a for a, b in zip(ids, ids[1:]))  # some overtaken
    assert stats[BACK]["duplicated"] == len(ids) - 200 and stats[BACK]["reordered"] > 30


def test_a_blackout_passes_nothing_then_everything_again():
    near, far = _sock(), _sock()
    with Relay(far.getsockname()) as relay:
        near.sendto(b"x", ("127.0.0.1", relay.port))
        assert _drain(far, 0.1)
        collect = _Collector(far)
        relay.blackout(0.3)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.6:
            near.sendto(b"y", ("127.0.0.1", relay.port))
            time.sleep(0.01)
        time.sleep(0.1)
        got = [t - t0 for t, _ in collect.stop()]
        assert got and min(got) >= 0.29 and relay.stats[FORWARD]["lost_in_blackout"] > 10
    near.close()
    far.close()


def test_bursts_lose_runs_of_datagrams():
    sent, fwd, back, stats = _through(forward=Impairment(burst=0.02, burst_len=10), n=500)
    ids = [i for _, i in fwd if i < 500]
    gaps = [b - a - 1 for a, b in zip(ids, ids[1:]) if b - a > 1]
    assert gaps and max(gaps) >= 5 and stats[FORWARD]["lost_in_burst"] == 500 - len(ids)


def _frames(faults, mode, n=12):
    reader = CameraStreamReader(0)
    relay = camera_relay(("127.0.0.1", reader.port), faults).start()
    writer = CameraStreamWriter((("127.0.0.1", relay.port),))
    rng = np.random.default_rng(0)
    out = []
    try:
        for i in range(n):
            if i == 4:
                faults.mode = mode
            writer.send(i * 1000, i * 1000, rng.integers(0, 256, (84, 84, 3), dtype=np.uint8))
            time.sleep(0.005)
            f = reader.read(timeout_s=0.05)
            while f is not None:
                out.append(f)
                f = reader.read(timeout_s=0.05)
    finally:
        relay.stop()
        writer.close()
        reader.close()
    return out


@pytest.mark.parametrize("mode", ["freeze_image", "freeze_time", "stall", "half_rate", "reorder"])
def test_camera_faults_do_to_the_frame_stream_what_they_say(mode):
    got = _frames(CameraFaults(), mode)
    before, after = got[:4], got[4:]
    assert [f.boot_time_us for f in before] == [0, 1000, 2000, 3000]
    if mode == "freeze_image":  # new times, the old picture
        assert [f.boot_time_us for f in after] == [i * 1000 for i in range(4, 12)]
        assert all(np.array_equal(f.image, before[-1].image) for f in after)
    elif mode == "freeze_time":  # the old frame under new sequence numbers
        assert len(after) == 8 and all(f.boot_time_us == 3000 for f in after)
    elif mode == "stall":
        assert after == []
    elif mode == "half_rate":
        assert [f.boot_time_us for f in after] == [4000, 6000, 8000, 10000]
    else:  # the newer frame of each pair first; the reader drops the older one by its sequence number
        assert [f.boot_time_us for f in after] == [5000, 7000, 9000, 11000]
