"""pybullet, with its "pybullet build time: ..." banner kept off the terminal.

pybullet prints the banner from C to standard error when it is imported: one line per
process (env workers, SITL vehicles), between the progress bars and tables of every
command. Here the import runs with file descriptor 2 pointed at /dev/null (C's stderr is
unbuffered, so nothing is left behind). :func:`connect_direct` turns a failed connection
into an error of its own.
"""
import os
import sys
from contextlib import contextmanager

__all__ = ["connect_direct", "p"]


@contextmanager
def _stderr_silenced():
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # stderr replaced (pytest capture, notebooks)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


with _stderr_silenced():
    import pybullet as p


def connect_direct() -> int:
    """A new headless (DIRECT) physics client."""
    client = p.connect(p.DIRECT)
    if client < 0:
        raise RuntimeError("pybullet could not start a DIRECT physics client")
    return client
