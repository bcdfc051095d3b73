"""`fly --record-frames DIR`: the policy's frames in one raw file, read back as they were written."""
import os
import subprocess
import sys

import numpy as np
import pytest

from deepflight.onboard.frame_record import FRAMES_FILE, FrameRecorder, read_frames
from runner_helpers import ROOT


def test_frames_come_back_in_order_and_a_torn_last_frame_is_ignored(tmp_path):
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (5, 84, 84), dtype=np.uint8)
    said = []
    rec = FrameRecorder(str(tmp_path / "frames"), said.append)
    assert [rec.write(f) for f in frames] == [0, 1, 2, 3, 4]
    assert rec.write(np.zeros((10, 10), np.uint8)) is None and "stopped after 5" in said[0]
    assert rec.write(frames[0]) is None  # stopped for good: the flight goes on without it
    rec.close()
    with open(str(tmp_path / "frames" / FRAMES_FILE), "ab") as f:
        f.write(b"\x01" * 100)  # the runner died mid-write
    back = read_frames(str(tmp_path / "frames"))
    assert back.shape == (5, 84, 84) and np.array_equal(back, frames)


def test_no_recording_is_a_clear_error(tmp_path):
    with pytest.raises(IOError, match="no recorded frames"):
        read_frames(str(tmp_path))


def test_fly_refuses_to_start_when_it_cannot_record(tmp_path, models):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly", "--model", str(models / "dqn.ts"),
                          "--record-frames", str(blocker / "frames"), "--camera", "udp:0"],
                         capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert res.returncode == 2, res.stderr
    assert "refusing to start: cannot record frames in" in res.stderr and "Traceback" not in res.stderr
    assert not os.path.exists(str(blocker / "frames"))
