"""MAVLink: the simulated PX4/ArduPilot-like vehicle (``deepflight sitl``) and the
companion-side vehicle link the onboard runner drives any MAVLink autopilot with.

All MAVLink message knowledge of the project lives in this package.
"""
