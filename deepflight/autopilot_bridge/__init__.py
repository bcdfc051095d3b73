"""MAVLink: the simulated PX4/ArduPilot-like vehicle and the companion-side vehicle link.

All MAVLink message knowledge of the project lives in this package. (Work in progress:
see the issue tracker; nothing here is usable yet.)
"""
