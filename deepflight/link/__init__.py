"""The companion computer's side of the MAVLink link: what ships to the aircraft with the runner.

MAVSDK's shape (its ``action``, ``offboard`` and ``telemetry`` plugins): a
:class:`~deepflight.link.client.VehicleClient` holds one :class:`~.connection.Connection` and
one small surface per capability over it: ``telemetry`` (what the vehicle says),
``action`` (arm, take off, modes, hold) and ``offboard`` (body-velocity setpoints). What PX4
and ArduPilot do differently is one type per autopilot (:mod:`.autopilots`), not a branch in
every method. Every command raises :class:`~.errors.CommandError` naming the call and
carrying the MAV_RESULT; none returns a result to test.

Beside the client: :mod:`.frames` (the one ENU/FLU <-> NED/FRD conversion), :mod:`.modes`
(mode numbering of both autopilots), :mod:`.signing` (MAVLink 2 signing, SPEC §5) and
:mod:`.camera_stream` (the simulator's UDP frame stream). The simulated vehicle
(:mod:`deepflight.autopilot_bridge`) uses the same frames, modes, signing and stream.

Python 3.6 compatible (the Jetson's); imports pymavlink and numpy, never the simulator, the
trainer or torch (``tests/test_import_rules.py``, ``tests/deployment``).
"""
