"""Injected clocks, so the same logic runs in simulated and in real time (SPEC §3).

Logic never reads the wall clock itself: it is handed a clock. Python 3.6 compatible.
"""
import time


class SimClock(object):
    """Simulated time, advanced explicitly by whoever owns the physics."""

    def __init__(self, start_s=0.0):
        self._t_s = float(start_s)

    def now_s(self):
        return self._t_s

    def now_us(self):
        return int(round(self._t_s * 1e6))

    def advance(self, dt_s):
        if dt_s < 0:
            raise ValueError("time cannot run backwards (dt_s=%r)" % dt_s)
        self._t_s += dt_s

    def reset(self, start_s=0.0):
        self._t_s = float(start_s)


class MonotonicClock(object):
    """Real time from the OS monotonic clock, zero at construction."""

    def __init__(self):
        self._t0 = time.monotonic()

    def now_s(self):
        return time.monotonic() - self._t0

    def now_us(self):
        return int(round(self.now_s() * 1e6))
