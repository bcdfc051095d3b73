"""The harness tests fly the real runner (tests/onboard/runner_helpers.py) against the real
vehicle (tests/autopilot_bridge/sitl_helpers.py)."""
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
for folder in ("onboard", "autopilot_bridge"):
    if str(TESTS / folder) not in sys.path:
        sys.path.insert(0, str(TESTS / folder))
