"""One vehicle on one link, as MAVSDK's ``System``: a connection and a surface per capability.

    vehicle = VehicleClient("udpin:0.0.0.0:14540", MonotonicClock())
    vehicle.connection.wait_autopilot(10.0)      # "px4" or "ardupilot"
    vehicle.action.arm(); vehicle.action.takeoff(2.0)
    vehicle.offboard.set_velocity_body(0.0, 0.0); vehicle.offboard.start(feed=stream)
    vehicle.telemetry.state                      # a frozen VehicleState, ENU/FLU
    vehicle.mission.download(); vehicle.mission.set_current(2); vehicle.mission.home()

Callers never touch raw MAVLink. See :mod:`deepflight.link` for the package's shape.
"""
from deepflight.link.action import Action
from deepflight.link.connection import Connection
from deepflight.link.mav import M
from deepflight.link.mission import Mission
from deepflight.link.offboard import Offboard
from deepflight.link.telemetry import Telemetry


class VehicleClient(object):
    def __init__(self, url, clock, source_system=1, source_component=M.MAV_COMP_ID_ONBOARD_COMPUTER,
                 connection=None, signing=None, listen_only=False):
        """See :class:`~deepflight.link.connection.Connection` for the arguments."""
        self.connection = Connection(url, clock, source_system, source_component, connection, signing, listen_only)
        self.telemetry = Telemetry(self.connection)
        self.action = Action(self.connection, self.telemetry)
        self.offboard = Offboard(self.connection, self.action)
        self.mission = Mission(self.connection)

    def close(self):
        self.connection.close()
