"""The runner's frame port under a flood of hostile datagrams, while it flies (issue 11).

A `deepflight fly` runner flies `deepflight sitl` on loopback; meanwhile the test sends a few
thousand hostile datagrams to the runner's camera port (huge claimed sizes and offsets,
garbage, oversized chunks). The runner must keep deciding, keep its memory bounded, stop
at its duration or within seconds of SIGTERM, and say in its log what it dropped.

UDP may drop datagrams when the runner's receive buffer is full, so the counters are checked
against what was sent as bounds (never more than sent of a kind, most of them seen), not
as exact counts; the exact accounting is tests/autopilot_bridge/test_camera_stream_fuzz.py's.
"""
import argparse
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from deepflight.link.camera_stream import CHUNK_BYTES, HEADER, MAGIC, RGB8, VERSION
from deepflight.common.clock import MonotonicClock
from deepflight.cli.onboard import fly as fly_cli
from deepflight.onboard.camera import open_camera

N_HOSTILE = 3000


def test_listeners_bind_loopback_unless_an_address_is_given():
    parser = argparse.ArgumentParser()
    fly_cli.configure(parser)
    args = parser.parse_args([])
    assert args.mavlink == "udpin:127.0.0.1:14540" and args.camera == "udp:5600"
    assert args.camera_size == (84, 84)  # the policy's render size
    cam = open_camera("udp:0", MonotonicClock())
    try:
        assert cam.reader.sock.getsockname()[0] == "127.0.0.1" and cam.reader.size == (84, 84)
    finally:
        cam.close()
    cam = open_camera("udp:0.0.0.0:0", MonotonicClock(), (640, 480))
    try:
        assert cam.reader.sock.getsockname()[0] == "0.0.0.0" and cam.reader.size == (640, 480)
    finally:
        cam.close()


@pytest.mark.parametrize("bad", ["0x84", "84", "4000x4000", "axb"])
def test_a_bad_camera_size_is_a_usage_error(bad):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--camera-size", bad],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--camera-size" in res.stderr and "Traceback" not in res.stderr


def _rss_mb(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def _hostile(rng, k):
    """(datagram, the drop counter it lands in); the sim's frames are 84x84."""
    kind = ("wrong_size", "malformed", "wrong_offset", "oversized")[k % 4]
    if kind == "wrong_size":  # 65535 x 65535 RGB: 12.9 GB claimed in 140 bytes
        w, h = (65535, 65535) if k % 8 == 0 else (int(rng.integers(85, 65536)), int(rng.integers(85, 65536)))
        return HEADER.pack(MAGIC, VERSION, RGB8, w, h, 0, 1, 0, int(rng.integers(0, 2 ** 32)), 1, 1, 0) \
            + bytes(100), kind
    if kind == "malformed":
        return rng.integers(0, 256, int(rng.integers(0, 1500)), dtype=np.uint8).tobytes(), kind
    if kind == "wrong_offset":  # the right size, an offset of up to 4 GB
        return HEADER.pack(MAGIC, VERSION, RGB8, 84, 84, 0, 1, 0, int(rng.integers(0, 2 ** 32)), 1, 1,
                           int(rng.integers(1, 2 ** 32))) + bytes(84 * 84 * 3), kind
    return HEADER.pack(MAGIC, VERSION, RGB8, 84, 84, 0, 1, 0, 0, 1, 1, 0) + bytes(CHUNK_BYTES + 1000), kind


def _flood(f):
    """Send N_HOSTILE datagrams to the runner's camera port, paced a little so most of them
    reach it; returns (sent by kind, max runner RSS MB seen meanwhile)."""
    rng = np.random.default_rng(5)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent, rss = {}, []
    try:
        for k in range(N_HOSTILE):
            dgram, kind = _hostile(rng, k)
            try:
                tx.sendto(dgram, ("127.0.0.1", f.camera_port))
            except OSError:  # a full socket buffer: the datagram is simply not sent
                continue
            sent[kind] = sent.get(kind, 0) + 1
            if k % 100 == 0:
                rss.append(_rss_mb(f.runner.pid))
                time.sleep(0.02)
    finally:
        tx.close()
    return sent, max(rss)


@pytest.mark.slow
@pytest.mark.parametrize("ending", ["duration", "sigterm"])
def test_runner_flies_through_a_hostile_frame_flood(flight, models, tmp_path, ending):
    duration = 12.0
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", str(duration))
    f.wait_in_control()
    time.sleep(1.0)
    rss0 = _rss_mb(f.runner.pid)
    n0 = len([r for r in f.log() if r["type"] == "decision"])
    t0 = time.monotonic()
    sent, rss_max = _flood(f)
    flood_s = time.monotonic() - t0
    time.sleep(1.0)
    assert f.runner.poll() is None, "the runner stopped during the flood"
    n1 = len([r for r in f.log() if r["type"] == "decision"])
    # It kept deciding through the flood (10 Hz of camera time; the sim runs at 3x).
    assert n1 - n0 >= 5 * (flood_s + 1.0), (n0, n1, flood_s)
    assert rss_max - rss0 < 100, (rss0, rss_max)  # MB: never from a header's claim
    if ending == "sigterm":
        t_sig = time.monotonic()
        f.signal_runner(signal.SIGTERM)
        rc, err = f.wait_runner(10)
        assert time.monotonic() - t_sig < 5.0
        assert f.log()[-1]["reason"] == "signal %d" % signal.SIGTERM
    else:
        rc, err = f.wait_runner(duration + 30)
        assert "flight duration" in f.log()[-1]["reason"]
    assert rc == 0, err
    log = f.log()
    drops = log[-1]["camera_drops"]
    for kind, n in sent.items():
        assert 0 < drops[kind] <= n, (kind, drops, sent)
    assert drops["stale"] == 0  # the sim's own frames arrive in order
    assert sum(drops[k] for k in sent) >= 0.5 * sum(sent.values()), (drops, sent)
    records = [r for r in log if r["type"] == "camera_drops"]
    assert records and records[-1]["wrong_size"] <= drops["wrong_size"]
    times = [r["t_s"] for r in records]
    assert all(b - a >= 0.99 for a, b in zip(times, times[1:]))  # at most once a second
    assert "camera datagrams dropped" in err and "camera: dropping datagrams" in err
