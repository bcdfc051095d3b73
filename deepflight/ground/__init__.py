"""Seeing a flight, from the ground: ``deepflight replay`` (a video rendered from a flight's
logs) and ``deepflight view`` (a live page in the browser, listening as a ground station).

Neither sends anything to the vehicle. Both draw with :mod:`deepflight.ground.drawing`, so the
video and the live page show the same map and the same yaw-rate arrow.
"""
