"""What PX4 and ArduCopter do differently on the companion link, one type each.

PX4 numbers its modes as (main, sub) packed into custom_mode, takes off in its own
AUTO.TAKEOFF mode to an AMSL altitude, and enters OFFBOARD only while a setpoint stream is
live (COM_OF_LOSS_T); it holds in AUTO.LOITER. ArduCopter numbers its modes plainly, takes
off inside GUIDED to an altitude above home, enters GUIDED without a stream and holds in
LOITER. Adding a third autopilot is adding a third type here (PX4's land detector is the
model: one base, one subclass per vehicle type).
"""
from deepflight.link import modes
from deepflight.link.mav import M
from deepflight.link.modes import Mode

PX4, ARDUPILOT = "px4", "ardupilot"


class Autopilot(object):
    """The base: what the client asks of an autopilot type."""

    name = None
    # ArduCopter arms and takes off in its command mode (GUIDED); PX4 in its own Takeoff mode.
    takes_off_in_command_mode = False
    # PX4's OFFBOARD needs a live setpoint stream first (COM_OF_LOSS_T); ArduCopter's GUIDED does not.
    command_mode_needs_stream = False
    # Whether the takeoff altitude is AMSL (needs the home altitude first) or above home.
    takeoff_needs_home = False
    # ArduPilot keeps home as mission item 0 (a ground station writes it there, and the vehicle
    # skips it when flying); PX4's item 0 is the first item flown.
    mission_item0_is_home = False

    def decode(self, custom_mode):
        """HEARTBEAT.custom_mode -> Mode, or None for a mode this client does not know."""
        raise NotImplementedError

    def mode_name(self, mode):
        """The name a ground station shows for ``mode``."""
        raise NotImplementedError

    def set_mode_params(self, mode):
        """DO_SET_MODE's params for ``mode``."""
        raise NotImplementedError

    def takeoff_altitude(self, altitude_m, home_amsl_m):
        """NAV_TAKEOFF's param7 for a climb to ``altitude_m`` above home."""
        raise NotImplementedError

    def takeoff_done(self, mode):
        """Whether a takeoff that reached its altitude is over, given the mode now."""
        raise NotImplementedError

    def __repr__(self):
        return self.name


class Px4(Autopilot):
    name = PX4
    command_mode_needs_stream = True
    takeoff_needs_home = True

    def decode(self, custom_mode):
        return modes.px4_decode(*modes.px4_split(custom_mode))

    def mode_name(self, mode):
        return modes.mode_name(mode, False)

    def set_mode_params(self, mode):
        main, sub = modes.px4_split(modes.px4_encode(mode))
        return [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub]

    def takeoff_altitude(self, altitude_m, home_amsl_m):
        return home_amsl_m + altitude_m  # PX4: AMSL

    def takeoff_done(self, mode):
        return mode is Mode.HOLD  # AUTO.TAKEOFF ends in AUTO.LOITER


class ArduPilot(Autopilot):
    name = ARDUPILOT
    takes_off_in_command_mode = True
    mission_item0_is_home = True

    def decode(self, custom_mode):
        return modes.copter_decode(custom_mode)

    def mode_name(self, mode):
        return modes.mode_name(mode, True)

    def set_mode_params(self, mode):
        return [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.copter_encode(mode)]

    def takeoff_altitude(self, altitude_m, home_amsl_m):
        return altitude_m  # ArduCopter: metres above home

    def takeoff_done(self, mode):
        return True  # it stays in GUIDED


def for_heartbeat(msg):
    """The autopilot type an autopilot's HEARTBEAT names."""
    return ArduPilot() if msg.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA else Px4()
