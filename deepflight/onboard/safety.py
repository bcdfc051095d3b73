"""The runner's safety rules as pure logic over injected time (issue 5, "Safety").

:class:`SafetyMonitor` is told what happened (a frame arrived, a heartbeat arrived, the
vehicle's mode and position) and answers, for each control tick, one :class:`Verdict`:
fly the policy, hover in place (stale frames, or a frozen camera: zero yaw rate and zero speed
until fresh frames return), stop commanding (link lost), or hand back for good (the pilot took over,
or a limit was reached: flight time, geofence, or the vehicle's measured speed or yaw rate
beyond its limit). Commands themselves never exceed the yaw-rate and speed limits
(:meth:`SafetyMonitor.clamp`); the measured-motion rule catches a vehicle that moves
faster than it was told.

The link is alive while anything at all arrives from the autopilot (:meth:`SafetyMonitor.heard`):
its 30-50 Hz telemetry, not its 1 Hz heartbeat alone, so a lossy radio that still carries most
of the stream is not a lost link (at 20 % loss three heartbeats in a row go missing about once
in two minutes; 3 s with no message at all, some 150 of them, does not happen while the link
carries anything). PX4 judges its ground link the same way, over a longer time (COM_DL_LOSS_T,
10 s by default), ArduPilot over 5 s (FS_GCS_TIMEOUT), and the MAVLink heartbeat protocol
calls a system gone after four or five missed 1 Hz heartbeats; the runner's 3 s is shorter
because the vehicle's own offboard-loss failsafe (COM_OF_LOSS_T 1 s, GUID_TIMEOUT 3 s) has
already held the aircraft by then.

A camera can freeze and still stream: the same picture under new capture times (a driver
repeating its last buffer). :meth:`SafetyMonitor.frame` is told whether each fresh frame's
policy image is identical to the one before; identical images that span ``FROZEN_IMAGE_S`` of
capture time while the vehicle moves (faster than ``MOVING_M_S`` or turning faster than
``MOVING_RAD_S``: a moving camera never sees exactly the same 84 x 84 picture that long) mean a
frozen camera: hover, until an image differs. Python 3.6 compatible.
"""
import math
from typing import NamedTuple

FLY, HOVER, PAUSE, HAND_BACK = "fly", "hover", "pause", "hand_back"
# Measured motion may overshoot a limit by this factor (controller transients in a turn)...
MOTION_MARGIN = 1.25
# ...and must stay beyond it this long (s) before the runner hands back.
MOTION_HOLD_S = 0.5
# A frozen camera: identical policy images over this much capture time (s) while the vehicle
# moves (five decisions at 10 Hz: 0.5 m flown blind at 1 m/s before the hover)...
FROZEN_IMAGE_S = 0.5
# ...faster than this (m/s) or turning faster than this (rad/s), as the telemetry says.
MOVING_M_S, MOVING_RAD_S = 0.3, 0.1


class Limits(NamedTuple):
    max_yaw_rate_rad_s: float = 0.8
    max_forward_m_s: float = 1.0
    max_flight_s: float = 600.0
    geofence_m: float = 150.0  # horizontal distance from where the policy took control
    stale_frame_s: float = 0.3
    link_timeout_s: float = 3.0


class Verdict(NamedTuple):
    action: str  # FLY, HOVER, PAUSE (no commands) or HAND_BACK (final)
    reason: str


class SafetyMonitor(object):
    def __init__(self, limits=Limits()):
        for name, value in zip(limits._fields, limits):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError("limit %s=%r must be a positive number" % (name, value))
        self.limits = limits
        self._frame_t = None
        self._heartbeat_t = None
        self._start_t = None
        self._home = None
        self._final = None
        self._over_since = None
        self._moving = False
        self._same_image_s = 0.0  # capture time over which the images have been identical, moving
        self._last_capture_t = None
        self.frozen = False  # the camera repeats one image (FROZEN_IMAGE_S)
        self.pilot_took_over = False

    # -- events -----------------------------------------------------------------------
    def frame(self, recv_t_s, capture_t_s=None, same_image=False):
        """A fresh frame reached the runner at ``recv_t_s`` (runner clock: what staleness is
        judged by); ``same_image``: its policy image is identical to the previous frame's."""
        self._frame_t = recv_t_s if self._frame_t is None else max(self._frame_t, recv_t_s)
        if capture_t_s is None:
            return
        last, self._last_capture_t = self._last_capture_t, capture_t_s
        if not same_image:
            self._same_image_s, self.frozen = 0.0, False
        elif self._moving and last is not None:
            self._same_image_s += max(0.0, capture_t_s - last)
            self.frozen = self.frozen or self._same_image_s >= FROZEN_IMAGE_S - 1e-6

    def camera_restarted(self):
        """A new camera stream: its images are not compared with the old stream's (frozen counts afresh)."""
        self._same_image_s, self.frozen, self._last_capture_t = 0.0, False, None

    def heard(self, t_s):
        """The newest message of any kind from the autopilot arrived at ``t_s``: the link lives."""
        self._heartbeat_t = t_s

    heartbeat = heard  # a heartbeat is one such message

    def took_control(self, t_s, x_m, y_m):
        """The policy has control from now: flight time and geofence count from here."""
        self._start_t, self._home = t_s, (x_m, y_m)

    def mode_left(self, mode_name):
        """The vehicle left the mode we command in: someone else has control. Final."""
        if self._final is None:
            self._final = Verdict(HAND_BACK, "mode changed to %s: pilot or ground station took over" % mode_name)
            self.pilot_took_over = True

    def motion(self, t_s, speed_m_s, yaw_rate_rad_s, fresh=True):
        """The vehicle's measured horizontal speed and yaw rate (any sign) at ``t_s``; ``fresh``:
        measured just now (a silent link's last word is no evidence that the vehicle moves)."""
        lim = self.limits
        self._moving = fresh and (speed_m_s > MOVING_M_S or abs(yaw_rate_rad_s) > MOVING_RAD_S)
        over = speed_m_s > lim.max_forward_m_s * MOTION_MARGIN or \
            abs(yaw_rate_rad_s) > lim.max_yaw_rate_rad_s * MOTION_MARGIN
        if not over or self._start_t is None:
            self._over_since = None
            return
        if self._over_since is None:
            self._over_since = t_s
        elif t_s - self._over_since >= MOTION_HOLD_S and self._final is None:
            self._final = Verdict(HAND_BACK, "vehicle beyond its limits (%.2f m/s, %.2f rad/s; limits %.2f m/s, "
                                  "%.2f rad/s)" % (speed_m_s, yaw_rate_rad_s, lim.max_forward_m_s,
                                                   lim.max_yaw_rate_rad_s))

    # -- decision ---------------------------------------------------------------------
    def check(self, now_s, x_m=None, y_m=None):
        lim = self.limits
        if self._final is not None:
            return self._final
        if self._heartbeat_t is None or now_s - self._heartbeat_t > lim.link_timeout_s:
            return Verdict(PAUSE, "nothing from the autopilot for %.1f s: link lost" % lim.link_timeout_s)
        if self._start_t is not None and now_s - self._start_t >= lim.max_flight_s:
            self._final = Verdict(HAND_BACK, "flight time limit %.0f s reached" % lim.max_flight_s)
            return self._final
        if self._home is not None and x_m is not None and \
                math.hypot(x_m - self._home[0], y_m - self._home[1]) >= lim.geofence_m:
            self._final = Verdict(HAND_BACK, "geofence %.0f m from the start reached" % lim.geofence_m)
            return self._final
        if self._frame_t is None or now_s - self._frame_t > lim.stale_frame_s:
            return Verdict(HOVER, "no camera frame newer than %.2f s: hovering" % lim.stale_frame_s)
        if self.frozen:
            return Verdict(HOVER, "camera frozen (one image %.1f s, moving): hovering" % FROZEN_IMAGE_S)
        return Verdict(FLY, "")

    def clamp(self, forward_m_s, yaw_rate_rad_s):
        """Setpoints within the yaw-rate and speed limits."""
        lim = self.limits
        return (max(-lim.max_forward_m_s, min(lim.max_forward_m_s, forward_m_s)),
                max(-lim.max_yaw_rate_rad_s, min(lim.max_yaw_rate_rad_s, yaw_rate_rad_s)))
