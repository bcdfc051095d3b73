"""The onboard policy runner for the Jetson TX2 (``deepflight fly``), its full-stack
evaluation (``sitl-eval``), the demo, and the on-device check (``onboard-check``).

The whole import chain of this package must run on Python 3.6 without pybullet,
gymnasium, mavsdk or the trainer.
"""
