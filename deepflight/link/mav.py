"""pymavlink, imported once for the link, speaking MAVLink 2 (pymavlink reads MAVLINK20 at import)."""
import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
