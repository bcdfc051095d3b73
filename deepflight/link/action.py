"""Commands that change what the vehicle does: arm, modes, take off, hold (MAVSDK's ``action``).

Every call raises :class:`~.errors.CommandError` naming itself when the autopilot refuses,
and :class:`~.errors.LinkError` when what it waits for does not come.
"""
from deepflight.link.errors import LinkError
from deepflight.link.mav import M
from deepflight.link.modes import Mode

ARM_TIMEOUT_S = 3.0
MODE_TIMEOUT_S = 3.0
HOLD_TIMEOUT_S = 1.5  # the runner's last act: it must not wait long for an answer
TAKEOFF_TIMEOUT_S = 30.0
TAKEOFF_MARGIN_M = 0.1  # within this of the asked altitude counts as there


class Action(object):
    def __init__(self, connection, telemetry):
        self.connection, self.telemetry = connection, telemetry

    def _autopilot(self, call):
        autopilot = self.connection.autopilot
        if autopilot is None:
            raise LinkError("%s: no autopilot heard yet (wait_autopilot first)" % call)
        return autopilot

    def set_mode(self, mode, feed=None, timeout_s=MODE_TIMEOUT_S):
        """Ask for ``mode`` and wait until the heartbeat shows it."""
        call = "set_mode(%s)" % mode.value
        autopilot = self._autopilot(call)
        self.connection.command(M.MAV_CMD_DO_SET_MODE, autopilot.set_mode_params(mode),
                                "%s on %s" % (call, autopilot), feed=feed)
        self.connection.wait_until(lambda: self.telemetry.mode is mode, timeout_s, feed, "mode %s" % mode.value)

    def hold(self, timeout_s=HOLD_TIMEOUT_S):
        """Hold position (PX4 AUTO.LOITER, ArduCopter LOITER) without waiting for the heartbeat to show it."""
        autopilot = self._autopilot("hold()")
        self.connection.command(M.MAV_CMD_DO_SET_MODE, autopilot.set_mode_params(Mode.HOLD),
                                "hold() on %s" % autopilot, timeout_s=timeout_s)

    @property
    def hold_mode_name(self):
        """The name of the mode :meth:`hold` asks for."""
        return self._autopilot("hold_mode_name").mode_name(Mode.HOLD)

    def arm(self, feed=None):
        self.connection.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm()", feed=feed)
        self.connection.wait_until(lambda: self.telemetry.armed, ARM_TIMEOUT_S, feed, "armed")

    def takeoff(self, altitude_m, feed=None, timeout_s=TAKEOFF_TIMEOUT_S):
        """Climb to ``altitude_m`` above home and wait until there (PX4: back in hold; ArduPilot: GUIDED)."""
        call = "takeoff(%.1f m)" % altitude_m
        autopilot = self._autopilot(call)
        tm = self.telemetry
        if autopilot.takeoff_needs_home:
            self.connection.wait_until(lambda: tm.home_amsl_m is not None, 3.0, feed, "a position fix")
        nan = float("nan")
        alt = autopilot.takeoff_altitude(altitude_m, tm.home_amsl_m)
        self.connection.command(M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan, nan, nan, alt], call, feed=feed)
        self.connection.wait_until(
            lambda: tm.relative_alt_m is not None and tm.relative_alt_m >= altitude_m - TAKEOFF_MARGIN_M
            and autopilot.takeoff_done(tm.mode), timeout_s, feed, "takeoff to %.1f m" % altitude_m)
