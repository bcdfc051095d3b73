"""The policy's frames kept for replay: ``deepflight fly --record-frames DIR``.

At every decision the runner appends the newest preprocessed frame of the stack it decided
on (uint8, 84 x 84 gray: what the policy saw last) to one raw file, ``DIR/policy_frames.u8``,
frame k at byte offset k * height * width, and names k in the decision's log record
(``frame_index``). ``DIR/policy_frames.json`` holds the frame size. A reader maps the file
(:func:`read_frames`); a frame cut short by a crash of the runner is ignored.

Why one raw file: appending a frame to an open file is one ``write`` of 7 kB, a few µs;
a PNG file per frame cost 0.2 ms to encode and 0.5 ms to create on the development machine
(ext4, 2 cores). The frame is written after its setpoint has gone out, so the
frame-to-setpoint latency does not include it (``benchmarks/replay_speed.py`` measures the
runner with and without recording). A write that fails (a full disk) ends the recording with
one message, never the flight. Python 3.6 compatible; numpy only.
"""
import json
import os

import numpy as np

FRAMES_FILE = "policy_frames.u8"
META_FILE = "policy_frames.json"


class FrameRecorder(object):
    """Appends frames to ``folder``'s frame file; :meth:`write` returns the frame's index or None."""

    def __init__(self, folder, say=None):
        self.folder = os.path.abspath(folder)
        os.makedirs(self.folder, exist_ok=True)
        self._say = say or (lambda text: None)
        self._shape = None
        self._f = open(os.path.join(self.folder, FRAMES_FILE), "wb", buffering=0)
        self.count = 0

    def write(self, frame):
        """Append ``frame`` (uint8 (H, W)); its index in the file, or None when not recorded."""
        if self._f is None:
            return None
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        try:
            if self._shape is None:
                self._shape = frame.shape
                with open(os.path.join(self.folder, META_FILE), "w") as meta:
                    json.dump({"height": int(frame.shape[0]), "width": int(frame.shape[1]), "dtype": "uint8",
                               "frames": FRAMES_FILE}, meta)
            if frame.shape != self._shape:
                raise ValueError("frame shape %s after %s" % (frame.shape, self._shape))
            self._f.write(frame.tobytes())
        except (IOError, OSError, ValueError) as e:
            self._say("recording frames stopped after %d: %s" % (self.count, e))
            self.close()
            return None
        self.count += 1
        return self.count - 1

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None


def read_frames(folder):
    """The frames recorded in ``folder`` as a read-only uint8 (N, H, W) array (memory-mapped);
    IOError/ValueError naming the folder when it holds no recording."""
    try:
        with open(os.path.join(folder, META_FILE)) as f:
            meta = json.load(f)
        height, width = int(meta["height"]), int(meta["width"])
    except (IOError, OSError) as e:
        raise IOError("%s: no recorded frames (%s)" % (folder, e.strerror or e))
    except (ValueError, KeyError, TypeError):
        raise ValueError("%s: %s is not a frame recording's description" % (folder, META_FILE))
    path = os.path.join(folder, FRAMES_FILE)
    n = os.path.getsize(path) // (height * width)
    if n == 0:
        return np.zeros((0, height, width), dtype=np.uint8)
    return np.memmap(path, dtype=np.uint8, mode="r", shape=(n, height, width))
