"""Fixtures for the runner tests: real exported model files and real processes on free ports.

The SITL vehicle helpers live in tests/autopilot_bridge/sitl_helpers.py; the runner's in
runner_helpers.py beside this file.
"""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "autopilot_bridge"))

from runner_helpers import Flight  # noqa: E402


@pytest.fixture
def flight():
    """Make a vehicle + runner pair (``flight(...)``); both are stopped at the end."""
    made = []

    def make(*args, **kw):
        f = Flight(*args, **kw)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()
