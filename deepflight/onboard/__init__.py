"""The onboard policy runner for the Jetson TX2 (``deepflight fly``) and the on-device check
(``onboard-check``): exactly what ``deployment/jetson/deploy.sh`` ships to the aircraft. The
full-stack harness (``sitl-eval``, ``demo``) lives in :mod:`deepflight.harness`.

The whole import chain of this package must run on Python 3.6 without pybullet,
gymnasium, mavsdk or the trainer.
"""
