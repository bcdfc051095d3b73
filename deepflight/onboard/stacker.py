"""Observation stacks from timestamped camera frames, at the policy rate whatever the camera rate.

The policy was trained on 4 frames 0.1 s apart, oldest first (SPEC §1). A camera delivers
frames at 15, 30 or 60 Hz, so the runner keeps a short history of preprocessed frames
with their capture times and, for a decision at the newest frame's time ``t``, picks for
each slot ``k`` the frame captured nearest to ``t - (3 - k) * 0.1`` s. Until the history
spans 0.3 s the oldest frame fills the missing slots, as the environment repeats the
first frame of an episode. Python 3.6 compatible.
"""
import collections

import numpy as np


class FrameStacker(object):
    def __init__(self, period_s=0.1, stack=4, history_s=1.0):
        if period_s <= 0 or stack < 1:
            raise ValueError("period_s must be > 0 and stack >= 1")
        self.period_s, self.stack = float(period_s), int(stack)
        self._keep_s = max(history_s, period_s * stack + 0.5)
        self._frames = collections.deque()  # (t_s, frame)

    def clear(self):
        self._frames.clear()

    def push(self, t_s, frame):
        """Add a preprocessed frame (``uint8 (84, 84)``, or a scan's ``(1081,)``) captured at ``t_s`` (seconds, any epoch)."""
        if self._frames and t_s <= self._frames[-1][0]:
            raise ValueError("frame times must increase (got %.6f after %.6f)" % (t_s, self._frames[-1][0]))
        self._frames.append((float(t_s), frame))
        while self._frames and self._frames[0][0] < t_s - self._keep_s:
            self._frames.popleft()

    @property
    def newest_time_s(self):
        return self._frames[-1][0] if self._frames else None

    def stack_now(self):
        """The ``uint8 (stack, ...)`` observation (the frames' shape) for a decision at the newest frame."""
        if not self._frames:
            raise RuntimeError("no frame yet")
        times = np.array([t for t, _ in self._frames])
        t_new = times[-1]
        out = []
        for k in range(self.stack):
            want = t_new - (self.stack - 1 - k) * self.period_s
            i = int(np.argmin(np.abs(times - want)))
            out.append(self._frames[i][1])
        return np.stack(out)
