"""The full-stack harness: flies the onboard runner against the simulated vehicle, each in
its own process over real MAVLink and the camera stream (``deepflight sitl-eval``,
``deepflight demo``). It imports the simulator and the evaluation, so it lives apart from
``deepflight.onboard``, which is exactly what ships to the aircraft."""
