"""The camera stream: wire format round trip, and a reader on a live vehicle."""
import numpy as np
import pytest

from deepflight.link.camera_stream import (CHUNK_BYTES, HEADER, CameraStreamReader, CameraStreamWriter,
                                                       encode_frame)
from sitl_helpers import Client, Vehicle


def test_header_is_40_bytes_and_chunks_fit_udp():
    assert HEADER.size == 40
    big = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    dgrams = encode_frame(7, 1_000_000, 1_000_000, big)
    assert len(dgrams) == -(-big.nbytes // CHUNK_BYTES) and all(len(d) <= 65507 for d in dgrams)


def test_round_trip_over_loopback_and_garbage_skipped():
    reader = CameraStreamReader(port=0, host="127.0.0.1", size=(640, 480))
    writer = CameraStreamWriter([("127.0.0.1", reader.port)])
    try:
        img = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
        writer.sock.sendto(b"not a frame", ("127.0.0.1", reader.port))
        writer.send(123456, 123457, img)
        gray = img[:, :, 0].copy()
        writer.send(223456, 223457, gray)
        f1, f2 = reader.read(2.0), reader.read(2.0)
        assert (f1.seq, f1.sim_time_us, f1.boot_time_us) == (0, 123456, 123457)
        assert np.array_equal(f1.image, img) and np.array_equal(f2.image, gray) and f2.seq == 1
        assert reader.bad == 1 and reader.drops()["malformed"] == 1
    finally:
        reader.close()
        writer.close()


@pytest.mark.slow
def test_live_stream_rate_and_monotonic_timestamps():
    reader = CameraStreamReader(port=0, host="127.0.0.1")
    speed = 2.0
    v = Vehicle(speed=speed, camera_port=reader.port)
    c = Client(v.client_ports[0], v.port)
    try:
        assert c.recv("HEARTBEAT", timeout=20) is not None
        frames = []
        first = reader.read(10.0)
        assert first is not None
        while True:
            f = reader.read(2.0)
            assert f is not None
            frames.append(f)
            if (f.boot_time_us - first.boot_time_us) >= 3_000_000:
                break
        seqs = [f.seq for f in frames]
        times = [f.boot_time_us for f in frames]
        assert all(b > a for a, b in zip(seqs, seqs[1:]))
        assert all(b > a for a, b in zip(times, times[1:]))
        span_s = (times[-1] - first.boot_time_us) / 1e6
        rate = (frames[-1].seq - first.seq) / span_s
        assert rate == pytest.approx(30.0, rel=0.05)  # per simulated second
        lost = (frames[-1].seq - first.seq) - len(frames)
        assert lost <= 2
        # The stream's clock is the telemetry's clock: fresh samples of both agree.
        while reader.read(0.0) is not None:
            pass
        c.drain()
        att, frame = c.recv("ATTITUDE"), reader.read(2.0)
        assert abs(att.time_boot_ms / 1000 - frame.boot_time_us / 1e6) < 0.2
        img = frames[-1].image
        assert img.shape == (84, 84, 3) and img.dtype == np.uint8  # SPEC §1 render size by default
        assert img.max() > img.min()  # a scene, not a blank
    finally:
        c.close()
        v.stop()
        reader.close()


def test_a_restarted_camera_is_a_new_stream_whose_first_frames_are_taken():
    # Without the stream number, frame 0 of the restart would sit a few numbers behind the
    # old stream's newest and be dropped as late.
    reader = CameraStreamReader(port=0, host="127.0.0.1")
    writer = CameraStreamWriter([("127.0.0.1", reader.port)])
    try:
        rng = np.random.default_rng(2)
        img = [rng.integers(0, 256, (84, 84, 3), dtype=np.uint8) for _ in range(3)]
        for k in range(5):
            writer.send(100_000 * k, 100_000 * k, img[0])
        old = [reader.read(2.0) for _ in range(5)][-1]
        first_stream = writer.stream
        writer.restart()
        assert writer.stream != first_stream and writer.seq == 0
        writer.send(0, 0, img[1])
        new = reader.read(2.0)
        assert (old.seq, old.stream) == (4, first_stream)
        assert (new.seq, new.stream, new.boot_time_us) == (0, writer.stream, 0)
        assert np.array_equal(new.image, img[1]) and reader.restarts == 1 and reader.bad == 0
        # one forged datagram of another stream costs a frame, never the camera's own stream
        for d in encode_frame(77, 5, 5, img[2], stream=writer.stream ^ 0x5A5A):
            writer.sock.sendto(d, ("127.0.0.1", reader.port))
        forged = reader.read(2.0)
        writer.send(100_000, 100_000, img[0])
        after = reader.read(2.0)
        assert forged.stream != writer.stream
        assert (after.seq, after.stream) == (1, writer.stream) and reader.restarts == 3
    finally:
        reader.close()
        writer.close()
