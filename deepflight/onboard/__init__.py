"""The onboard policy runner for the Jetson TX2. (Work in progress: nothing here yet.)

The whole import chain of this package must run on Python 3.6 without pybullet,
gymnasium, mavsdk or the trainer.
"""
