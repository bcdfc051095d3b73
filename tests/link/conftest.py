"""The link's tests fly against the simulated vehicle: its helpers live in tests/autopilot_bridge."""
import sys
from pathlib import Path

HELPERS = str(Path(__file__).resolve().parents[1] / "autopilot_bridge")
if HELPERS not in sys.path:
    sys.path.insert(0, HELPERS)

from sitl_fixtures import empty_scene, vehicle_factory  # noqa: E402,F401
