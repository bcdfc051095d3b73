"""MAVLink 2 on the vehicle side: decode what clients send, encode what the vehicle reports.

The only code that knows MAVLink messages for the simulated vehicle, split by concern:

- ``endpoint``: :class:`VehicleProtocol`, datagrams in (parsing, addressing, counters),
  messages out, the tick; it never touches a socket (``send``/``broadcast`` are handed in).
- ``commands``: COMMAND_LONG/INT, one handler per MAV_CMD, the ACK cache, SET_MODE.
- ``setpoints``: SET_POSITION_TARGET_LOCAL_NED into the simulator's frames.
- ``parameters``: the parameter protocol.
- ``services``: the mission protocol (no mission) and TIMESYNC.
- ``streams``: the telemetry, one ``@stream`` function per message in one table, and the
  schedule SET_MESSAGE_INTERVAL changes.

What differs between PX4 and ArduCopter on the wire is asked of the autopilot's personality.
Times on the wire are the vehicle's boot time, which is simulated time.
"""
from deepflight.autopilot_bridge.protocol.commands import ACK_CACHE_S
from deepflight.autopilot_bridge.protocol.endpoint import PEER_TIMEOUT_S, Counters, VehicleProtocol
from deepflight.autopilot_bridge.protocol.streams import DEFAULT_RATES_HZ, MAX_RATE_HZ, STREAMS

__all__ = ["ACK_CACHE_S", "Counters", "DEFAULT_RATES_HZ", "MAX_RATE_HZ", "PEER_TIMEOUT_S", "STREAMS",
           "VehicleProtocol"]
