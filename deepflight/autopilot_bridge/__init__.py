"""The simulated PX4/ArduPilot-like MAVLink vehicle (``deepflight sitl``): the autopilot
(``commander.py`` for arming and modes, ``navigator.py`` for what each mode flies), its
personalities, the vehicle side of the MAVLink protocol and the loop over the simulator.

The companion computer's side of the link is :mod:`deepflight.link`; the conventions both
ends share (frames, mode numbering, signing, the camera stream) live there.
"""
