"""Body-velocity setpoints and the mode that takes them (MAVSDK's ``offboard``).

Setpoints are a forward speed and a yaw rate in the policy's FLU frame, altitude held, sent
as SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED; the FLU -> FRD conversion happens
here, once, with :mod:`.frames`. PX4's OFFBOARD takes them only while their stream is live,
so :meth:`Offboard.start` expects the caller's ``feed`` to keep streaming.
"""
from deepflight.link import frames
from deepflight.link.mav import M
from deepflight.link.modes import Mode

# SET_POSITION_TARGET_LOCAL_NED: use vx, vy, vz and yaw rate; ignore position, acceleration, yaw.
VELOCITY_YAW_RATE_MASK = 0b0000010111000111  # 1479, what MAVSDK sends for set_velocity_body


class Offboard(object):
    def __init__(self, connection, action):
        self.connection, self.action = connection, action
        self.setpoints_sent = 0

    def set_velocity_body(self, forward_m_s, yaw_rate_rad_s, stamp_s=None):
        """Body velocity (forward, FLU) and yaw rate (FLU, > 0 counter-clockwise), altitude held.

        ``stamp_s``: the capture time (camera clock, seconds) of the frame the command was
        chosen on; it goes out in ``time_boot_ms``, rounded to the millisecond, so a lockstep
        vehicle knows which frame this setpoint answers. None: this client's clock."""
        c = self.connection
        c.may_send()
        fwd, right, down = frames.flu_to_frd(forward_m_s, 0.0, 0.0)
        rate_frd = frames.yaw_rate_flu_to_frd(yaw_rate_rad_s)
        t_ms = int(round(stamp_s * 1000)) if stamp_s is not None else int(c.clock.now_s() * 1000)
        c.conn.mav.set_position_target_local_ned_send(
            t_ms & 0xFFFFFFFF, c.target_system or 1, c.target_component,
            M.MAV_FRAME_BODY_NED, VELOCITY_YAW_RATE_MASK, 0, 0, 0, fwd, right, down + 0.0, 0, 0, 0, 0, rate_frd)
        self.setpoints_sent += 1

    @property
    def needs_stream(self):
        """Whether the command mode needs a live setpoint stream before it is asked for (PX4's OFFBOARD)."""
        return self.connection.autopilot.command_mode_needs_stream

    def start(self, feed=None):
        """Enter the mode that takes setpoints: OFFBOARD (PX4; ``feed`` must keep the stream live) or GUIDED."""
        self.action.set_mode(Mode.OFFBOARD, feed)
