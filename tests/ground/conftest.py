"""The ground tests fly the real vehicle and runner (tests/autopilot_bridge/sitl_helpers.py,
tests/onboard/runner_helpers.py) and watch them as a ground station would."""
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
for folder in ("onboard", "autopilot_bridge"):
    if str(TESTS / folder) not in sys.path:
        sys.path.insert(0, str(TESTS / folder))
