"""SET_POSITION_TARGET_LOCAL_NED in: offboard (PX4) and GUIDED (ArduCopter) setpoints.

Decoded into the simulator's frames as a :class:`~deepflight.autopilot_bridge.topics.Setpoint`
(MAV_FRAME_LOCAL_NED / LOCAL_OFFSET_NED: world; the body frames: heading-relative, as PX4's and
ArduPilot's body frames are). Its reflection, POSITION_TARGET_LOCAL_NED, is a stream
(``streams.position_target_local_ned``), sent at once after each accepted setpoint.

A setpoint's ``time_boot_ms`` is its stamp: the onboard runner puts there the capture time of
the frame its command was chosen on (a lockstep vehicle waits for it). A link that duplicates
or reorders datagrams can deliver a setpoint after a newer one from the same sender; flown, it
would undo the newer command for a stream period. So a setpoint stamped earlier than the newest
one taken from its sender (system and component), by at most ``STALE_WINDOW_MS``, is dropped
and counted (``counters.stale_setpoints``, and a ``stale_setpoint`` event for the run log); one
with the same stamp is the stream's repeat of the same command and is taken. A stamp further
behind than the window is a new clock (a restarted sender, or the runner's own clock giving way
to the camera's when the first frame arrives) and starts the count afresh; stamps compare
modulo 2**32 ms, as the field wraps. MAVSDK and most senders stamp with their own boot clock,
which only moves forward, so they are never dropped. A setpoint stamped with the capture time
of the frame a lockstep vehicle holds time at (``awaited_ms``) is the answer it waits for,
never stale: a runner's first answer after holds stamped with its own clock is one.
"""
from __future__ import annotations

import math

from deepflight.link import frames
from deepflight.autopilot_bridge.protocol.wire import M, f
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_WARNING
from deepflight.autopilot_bridge.topics import Setpoint

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK)
IGN_PX, IGN_PY, IGN_PZ, IGN_VX, IGN_VY, IGN_VZ = 1, 2, 4, 8, 16, 32
IGN_ACC, IGN_YAW, IGN_YAW_RATE = 64 | 128 | 256, 1024, 2048
STALE_WINDOW_MS = 1000  # a datagram held back longer than this on the link has missed COM_OF_LOSS_T anyway
NEW_CLOCK_RUN = 10  # stale setpoints in a row that mean the sender's clock changed
BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD)
WORLD_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)


class Setpoints:
    def __init__(self, proto):
        self.proto = proto
        self.ap = proto.ap
        self.dirty = False  # a setpoint was taken: its reflection goes out with the next tick
        # on_taken(time_boot_ms) after each setpoint the autopilot took: a lockstep vehicle
        # (sitl.Sitl) reads the stamp to know which camera frame the setpoint answers
        self.on_taken = None
        self._newest_ms = {}  # (system, component) -> the newest stamp taken from that sender
        self._stale_run = {}  # (system, component) -> stale setpoints dropped in a row
        self.awaited_ms = None  # lockstep: the capture time (ms) of the frame time is held at

    def handlers(self) -> dict:
        return {"SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target}

    def _say(self, text: str, kind: str) -> None:
        self.ap.say(MAV_SEVERITY_WARNING, text, kind=kind)

    def _on_set_position_target(self, msg, addr) -> None:
        if not self.proto.for_me(msg):
            return
        self.proto.counters.setpoints += 1
        mask, frame = msg.type_mask, msg.coordinate_frame
        if frame not in BODY_FRAMES + WORLD_FRAMES:
            self._say(f"Setpoint rejected: frame {frame} not supported", "sp_frame")
            return
        s = self.proto.state
        yaw_now = s.yaw if s is not None else 0.0
        pos = vel = alt = climb = yaw = rate = None
        if not mask & (IGN_PX | IGN_PY):
            if frame != M.MAV_FRAME_LOCAL_NED:
                self._say("Setpoint rejected: positions only in MAV_FRAME_LOCAL_NED", "sp_frame")
                return
            e, n, _ = frames.ned_to_enu(f(msg.x), f(msg.y), 0.0)
            pos = (e, n)
        if not mask & IGN_PZ and frame == M.MAV_FRAME_LOCAL_NED:
            alt = -f(msg.z)
        if not mask & (IGN_VX | IGN_VY):
            if frame in BODY_FRAMES:
                f_, l_, _ = frames.frd_to_flu(f(msg.vx), f(msg.vy), 0.0)
                vel = (f_, l_)
            else:
                e, n, _ = frames.ned_to_enu(f(msg.vx), f(msg.vy), 0.0)
                vel = (e, n)
        if not mask & IGN_VZ and alt is None:
            climb = -f(msg.vz)
        if not mask & IGN_YAW_RATE:
            rate = frames.yaw_rate_frd_to_flu(f(msg.yaw_rate))
        elif not mask & IGN_YAW:
            y = f(msg.yaw)
            if frame in BODY_FRAMES and math.isfinite(y):
                yaw = frames.wrap_pi(yaw_now - y)
            else:
                yaw = frames.yaw_ned_to_enu(y) if math.isfinite(y) else y
        if pos is None and vel is None and (mask & IGN_ACC) != IGN_ACC and alt is None and climb is None:
            self._say("Setpoint rejected: acceleration setpoints not supported", "sp_acc")
            return
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        newest = self._newest_ms.get(sender)
        stamp = msg.time_boot_ms
        awaited = self.awaited_ms is not None and abs(((stamp - self.awaited_ms + (1 << 31)) % (1 << 32)) - (1 << 31)) <= 1
        if newest is not None and not awaited:
            behind = (newest - stamp) % (1 << 32)
            run = self._stale_run.get(sender, 0)
            if 0 < behind <= STALE_WINDOW_MS and run + 1 < NEW_CLOCK_RUN:
                self._stale_run[sender] = run + 1
                self.proto.counters.stale_setpoints += 1
                self.proto.on_event("stale_setpoint", stamp_ms=stamp, newest_ms=newest)
                return
        sp = Setpoint(self.proto.clock.now_s(), "heading" if frame in BODY_FRAMES else "world", vel, pos, climb,
                      alt, yaw, rate)
        if self.ap.on_setpoint(sp):
            self._newest_ms[sender] = stamp
            self._stale_run[sender] = 0
            self.dirty = True
            if self.on_taken is not None:
                self.on_taken(msg.time_boot_ms)
