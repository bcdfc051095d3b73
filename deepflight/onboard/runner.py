"""The onboard loop: camera frames in, yaw-rate setpoints out, under the safety rules.

One thread, in this order every turn:

1. read the vehicle link (heartbeat, mode, position) and the newest camera frame;
2. preprocess the frame with the environment's own function for the policy's sensor
   (:func:`~deepflight.onboard.camera.policy_frame_of`: ``to_policy_frame`` for the camera,
   ``depth_frame_from_mm``, ``scan_from_mm``) into the :class:`~deepflight.onboard.stacker.FrameStacker`,
   which spaces the stack by capture time (4 frames 0.1 s apart whatever the camera rate);
3. ask :class:`~deepflight.onboard.safety.SafetyMonitor` for a verdict;
4. FLY: when the newest frame reaches the next 0.1 s decision time (10 Hz of camera
   time), run the policy on the stack and send forward 1.0 m/s and its yaw rate at once;
   HOVER (no fresh frame, or a frozen camera): zero forward speed and zero yaw rate; PAUSE
   (nothing heard from the autopilot): send nothing, then wait or exit as configured; HAND_BACK: a limit commands hold, a pilot's takeover sends
   nothing more, ever;
5. between decisions the current setpoint is repeated at ``setpoint_hz`` (20 Hz), so the
   autopilot's offboard stream never starves.

With a mission (``fly --mission``) the runner downloads the vehicle's mission after it
connects (a mission it cannot fly is refused before anything is armed: exit 2), turns it into
legs in the local frame (:mod:`~deepflight.onboard.mission`), and at each decision picks the
action with :func:`~deepflight.common.goal.goal_action` over the policy's Q-values and the
bearing to the current leg's end (the goal rule of docs/missions.md, weight
``mission_weight``). A leg reached is held for its hold time (zero speed and yaw rate), then
MISSION_SET_CURRENT names the next item, so the vehicle's MISSION_CURRENT, which a ground
station shows, follows. At the first RTL or LAND item the runner names it current and hands
it to the autopilot's mission mode (PX4 AUTO.MISSION, ArduCopter AUTO), falling back to RTL
or LAND itself when that mode is refused; after a last waypoint with neither it holds. Then it
ends as any flight does (exit 0), with the mission's summary. A ground station's mode change
stops it at once, as in any flight.

Every setpoint sent in flight carries, in ``time_boot_ms``, the capture time of the frame its
command was chosen on (a decision and its repeats: the decision's frame; a hover: the newest
frame), so a vehicle can tell which frame a setpoint answers: ``deepflight sitl --lockstep``
holds simulated time at each frame until its answer is in. Nothing else here knows of lockstep.

With a :class:`~deepflight.onboard.frame_record.FrameRecorder` (``fly --record-frames DIR``)
each decision's newest policy frame is kept for ``deepflight replay``, written after the
setpoint has gone out.

A camera that restarts (a frame of a new stream: :mod:`~deepflight.onboard.camera`) starts the
frame stack afresh, as at the first frame; the flight goes on. ``deepflight sitl-eval
--lockstep`` flies its episodes back to back that way: the vehicle starts the next forest and
restarts its camera, and this is all the runner sees of it.

Camera frames that carry nothing new are not flown: one whose capture time is not newer than
the newest taken (repeated or out of order), and one on the vehicle's clock (the simulator's
stream) older than the vehicle's newest telemetry by more than one decision period (0.1 s):
a decision on it would answer a world one step gone, so it is dropped, and a stream of only
such frames goes stale and hovers. Both are counted with the camera's drops (``not_newer``,
``late``). Each verdict that changes what the runner does is also sent to the autopilot as a
STATUSTEXT, for the ground station.

Latency is measured from the moment a frame is in hand to the moment its setpoint is
written to the link. Time comes from the injected clock. Python 3.6 compatible: imports
neither pybullet, gymnasium, mavsdk nor the trainer.
"""
import json
import math
import select
import time
from typing import NamedTuple

import numpy as np

from deepflight.link.errors import CommandError, LinkError, SigningMismatch
from deepflight.link.modes import Mode
from deepflight.common.actions import FORWARD_SPEED_M_S, yaw_rate_of
from deepflight.common.goal import DEFAULT_WEIGHT, goal_action, goal_relative
from deepflight.onboard import mission as missions
from deepflight.onboard.camera import policy_frame_of
from deepflight.onboard.records import Command, DecisionRecord, SafetyRecord
from deepflight.onboard.safety import FLY, HAND_BACK, HOVER, PAUSE, Limits, SafetyMonitor
from deepflight.onboard.stacker import FrameStacker

EXIT_OK, EXIT_REFUSED, EXIT_LINK_LOST, EXIT_LINK_ERROR = 0, 2, 3, 4
# The loop waits for the camera, not for each MAVLink message: the link is read at every turn (a frame,
# a setpoint due) and at least this often. A vehicle sends a few hundred messages a second of its time
# (a lockstep one thousands a wall second), and a process woken by each one costs the vehicle's core a
# context switch per message; 10 ms is far inside every reaction the safety rules ask for.
LINK_POLL_S = 0.01


class RunnerConfig(NamedTuple):
    forward_m_s: float = FORWARD_SPEED_M_S  # (paper) constant forward speed
    policy_period_s: float = 0.1  # (paper) 10 Hz decisions, in camera time
    setpoint_hz: float = 20.0  # the stream between decisions (PX4 needs > 2 Hz, ArduPilot < 3 s)
    duration_s: float = math.inf  # flight under the policy, runner clock; then hold and exit
    arm: bool = False
    takeoff: bool = False
    takeoff_alt_m: float = 2.0  # (code) the altitude the policy was trained at
    on_link_loss: str = "wait"  # or "exit" (non-zero)
    connect_timeout_s: float = 30.0
    limits: Limits = Limits()
    mission: bool = False  # fly the vehicle's mission (module docstring)
    mission_weight: float = DEFAULT_WEIGHT  # the goal rule's weight, Q units per radian (common/goal.py)


class JsonLog(object):
    """JSON lines, each with ``type`` and the runner clock's ``t_s``; None: no file."""

    def __init__(self, path):
        self._f = open(path, "w", buffering=1) if path else None

    def write(self, record):
        if self._f is not None:
            self._f.write(json.dumps(record, separators=(",", ":")) + "\n")

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None


class _Stop(Exception):
    pass


class _Refused(Exception):
    """Something that must stop the flight before it starts (a mission the runner cannot fly)."""


class Runner(object):
    def __init__(self, policy, camera, link, clock, config=RunnerConfig(), log=None, say=None, recorder=None):
        if config.on_link_loss not in ("wait", "exit"):
            raise ValueError("on_link_loss must be 'wait' or 'exit', got %r" % config.on_link_loss)
        self.policy, self.camera, self.link, self.clock, self.cfg = policy, camera, link, clock, config
        self._policy_frame = policy_frame_of(getattr(policy, "sensor", "rgb"))  # the sensor the model reads
        self.log = log or JsonLog(None)
        self._say = say or (lambda text: None)
        self.safety = SafetyMonitor(config.limits)
        self.stacker = FrameStacker(period_s=config.policy_period_s)
        self.recorder = recorder  # a FrameRecorder, or None: frames are not kept
        self._stop_reason = None
        self._command = None  # the Command being streamed, or None
        self._next_setpoint = 0.0
        self._next_decision_t = None
        self.latencies_ms = []
        self.infer_ms = []
        self.decisions = 0
        self.frames = 0
        self.setpoints = 0
        self.control_t_s = None
        self._verdict = None
        self._first_decision_t = self._last_decision_t = None  # this camera stream's first and last
        self._stream_decisions = 0  # decisions on this stream
        self._past_span = (0.0, 0)  # (camera seconds, decision intervals) of the streams before it
        self._drops_logged = None  # the camera's drop counters as last written to the log
        self._next_drops_log_s = -math.inf
        self._signing_logged = None  # the link's signing drop counters as last written to the log
        self._next_signing_log_s = -math.inf
        self._last_image = None  # the newest policy frame taken (a frozen camera repeats it)
        self._stream = None  # the camera stream the stack holds frames of
        self.streams = 0  # new streams since the first (camera restarts)
        self._frame_drops = {"not_newer": 0, "late": 0}  # frames read but not flown (module docstring)
        self.mission = None  # a mission.MissionProgress while flying a mission
        self._mission_end = None  # how the mission ended ("LAND handed to AUTO.MISSION", ...)
        self._progress = None  # the newest mission.Progress

    # -- outside events ------------------------------------------------------------------
    def stop(self, reason):
        """Ask the loop to command hold and end (a signal handler calls this)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def say(self, text, **fields):
        self._say(text)
        rec = {"type": "event", "t_s": self.clock.now_s(), "text": text}
        rec.update(fields)
        self.log.write(rec)

    # -- the flight ----------------------------------------------------------------------
    def run(self):
        """Connect, take control, fly; returns the exit code. Summary in :attr:`summary`."""
        self.log.write({"type": "start", "t_s": self.clock.now_s(), "model": self.policy.describe(),
                        "camera": getattr(self.camera, "description", ""), "link": self.link.connection.url,
                        "config": {k: (v._asdict() if hasattr(v, "_asdict") else v)
                                   for k, v in self.cfg._asdict().items() if k != "duration_s"},
                        "duration_s": self.cfg.duration_s if math.isfinite(self.cfg.duration_s) else None,
                        "record_frames": self.recorder.folder if self.recorder is not None else None,
                        # maps the log's t_s onto the OS monotonic clock (shared by processes on Linux)
                        "monotonic_minus_t_s": time.monotonic() - self.clock.now_s()})
        code, reason = EXIT_OK, ""
        try:
            self._take_control()
            code, reason = self._fly()
        except _Stop:
            reason = self._stop_reason
            if self.link.connection.heartbeat_t_s is not None:
                self._hold()
        except _Refused as e:
            code, reason = EXIT_REFUSED, str(e)
            self.say("refusing to fly: %s" % e)
        except SigningMismatch as e:  # a configuration error: restarting cannot fix it
            code, reason = EXIT_REFUSED, str(e)
            self.say("link: %s" % e)
        except LinkError as e:
            code, reason = EXIT_LINK_ERROR, str(e)
            self.say("link: %s" % e)
        self.summary = self._summarize(code, reason)
        self.log.write(dict(self.summary, type="end", t_s=self.clock.now_s()))
        return code

    def _feed_zero(self):
        """Between commands while taking control: keep a zero setpoint stream live."""
        if self._stop_reason is not None:
            raise _Stop()
        now = self.clock.now_s()
        if now >= self._next_setpoint:
            self._next_setpoint = now + 1.0 / self.cfg.setpoint_hz
            self.link.offboard.set_velocity_body(0.0, 0.0)
            self.setpoints += 1

    def _idle(self):
        if self._stop_reason is not None:
            raise _Stop()

    def _take_control(self):
        link, cfg = self.link, self.cfg
        kind = link.connection.wait_autopilot(cfg.connect_timeout_s)
        self.say("autopilot: %s (system %s), mode %s, %s" % (kind, link.connection.target_system, link.telemetry.mode_name,
                                                              "armed" if link.telemetry.state.armed else "disarmed"),
                 autopilot=kind)
        if cfg.mission:
            self._load_mission()
        if cfg.arm:
            if link.connection.autopilot.takes_off_in_command_mode and link.telemetry.mode is not Mode.OFFBOARD:
                link.action.set_mode(Mode.OFFBOARD, feed=self._idle)  # ArduCopter arms and takes off in GUIDED
            if not link.telemetry.state.armed:
                link.action.arm(feed=self._idle)
                self.say("armed")
            if cfg.takeoff:
                self.say("taking off to %.1f m" % cfg.takeoff_alt_m)
                link.action.takeoff(cfg.takeoff_alt_m, feed=self._idle)
        else:
            self.say("waiting for the pilot to arm and take off")
            link.connection.wait_until(lambda: link.telemetry.state.armed and not link.telemetry.state.landed, math.inf, self._idle, "airborne")
        if link.telemetry.mode is not Mode.OFFBOARD:
            if link.offboard.needs_stream:  # PX4's OFFBOARD: a live setpoint stream first (COM_OF_LOSS_T)
                t_end = self.clock.now_s() + 0.3
                while self.clock.now_s() < t_end:
                    link.connection.wait_readable(0.01)
                    link.connection.poll()
                    self._feed_zero()
            link.offboard.start(feed=self._feed_zero)
        s = link.telemetry.state
        self.setpoints = 0  # the rate counts the stream under the policy only
        self.control_t_s = self.clock.now_s()
        self.safety.took_control(self.control_t_s, s.x_m, s.y_m)
        self.say("in control: %s at (%.1f, %.1f, %.1f) m" % (link.telemetry.mode_name, s.x_m, s.y_m, s.z_m),
                 pose={"x": s.x_m, "y": s.y_m, "z": s.z_m})

    def _load_mission(self):
        """Download the mission and plan its legs; :class:`_Refused` if it cannot be flown."""
        link = self.link
        items = link.mission.download(feed=self._idle)
        home = link.mission.home(feed=self._idle)
        s = link.telemetry.state
        try:
            plan = missions.plan_mission(items, home, link.connection.autopilot.mission_item0_is_home,
                                         start=(s.x_m, s.y_m), geofence_m=self.cfg.limits.geofence_m)
        except missions.MissionRefused as e:
            raise _Refused("mission: %s" % e)
        self.mission = missions.MissionProgress(plan)
        end = ("then %s (item %d) handed to the autopilot" % (plan.hand_back.mode.value, plan.hand_back.seq)
               if plan.hand_back else "then hold")
        self.say("mission: %d items, %d legs (%s), %s" % (
            len(items), len(plan.legs), ", ".join("%d at (%.1f, %.1f) m" % (leg.seq, leg.x_m, leg.y_m)
                                                  for leg in plan.legs), end),
                 mission={"items": len(items), "legs": [leg._asdict() for leg in plan.legs],
                          "hand_back": plan.hand_back.seq if plan.hand_back else None, "passed": list(plan.passed)})
        for note in plan.notes:
            self.say("mission: %s" % note)

    def _feed_command(self):
        """While a mission call waits: keep the stream in force live."""
        if self._stop_reason is not None:
            raise _Stop()
        if self._command is not None and self.clock.now_s() >= self._next_setpoint:
            self._send(self._command)

    def _mission_step(self, frame):
        """Advance the mission at a decision; True when it has ended (handed back or held)."""
        link, m = self.link, self.mission
        link.connection.poll()  # the telemetry sent before this frame: the position it was taken at
        s = link.telemetry.state
        p = self._progress = m.update(frame.t_s, s.x_m, s.y_m)
        if p.arrived is not None:
            self.say("mission: item %d reached (%d of %d), %.1f m flown%s" % (
                p.arrived.seq, m.reached, len(m.plan.legs), m.distance_flown_m,
                ", holding %g s" % p.arrived.hold_s if p.arrived.hold_s > 0 else ""),
                mission_seq=p.arrived.seq, reached=m.reached)
        if p.left is not None:
            nxt = p.leg.seq if p.leg is not None else (m.plan.hand_back.seq if m.plan.hand_back else None)
            if nxt is not None:
                self._set_current(nxt)
        if p.action != missions.DONE:
            return False
        self._hand_back()
        return True

    def _set_current(self, seq):
        try:
            self.link.mission.set_current(seq, feed=self._feed_command)
        except LinkError as e:  # progress a ground station does not see; the flight goes on
            self.say("mission: %s" % e)

    def _hand_back(self):
        """After the last leg: the autopilot flies the hand-back item (its mission mode, else RTL
        or LAND itself), or holds when the mission has none."""
        link, plan = self.link, self.mission.plan
        self._command = None
        if plan.hand_back is None:
            self._hold()
            self._mission_end = "last waypoint reached, holding"
            return
        link.offboard.set_velocity_body(0.0, 0.0, self.stacker.newest_time_s)
        self.setpoints += 1
        item = plan.hand_back
        try:
            link.action.set_mode(Mode.MISSION, feed=self._idle)
            self._mission_end = "item %d (%s) handed to %s" % (item.seq, item.mode.value, link.telemetry.mode_name)
        except CommandError as e:  # an autopilot that does not fly missions itself
            self.say("mission: %s; commanding %s instead" % (e, item.mode.value))
            try:
                link.action.set_mode(item.mode, feed=self._idle)
                self._mission_end = "item %d (%s) commanded: %s" % (item.seq, item.mode.value,
                                                                   link.telemetry.mode_name)
            except CommandError as e2:
                self._hold()
                self._mission_end = "item %d (%s) refused (%s), holding" % (item.seq, item.mode.value, e2)
        self.say("mission: %s" % self._mission_end)

    def _fly(self):
        link, cfg, clock = self.link, self.cfg, self.clock
        period = 1.0 / cfg.setpoint_hz
        t_end = self.control_t_s + cfg.duration_s
        # A turn starts when a frame arrives, a setpoint is due, or LINK_POLL_S has passed: the
        # link's messages wait in its socket until then (see LINK_POLL_S). A camera without a
        # file descriptor (VideoCapture) leaves the link's to wake the loop.
        camera_fd = self.camera.fileno()
        fds = [camera_fd] if camera_fd is not None else [fd for fd in (link.connection.fileno(),) if fd is not None]
        longest = min(period, LINK_POLL_S) if camera_fd is not None else period
        last_hb = link.connection.heartbeat_t_s
        while True:
            if self._stop_reason is not None:
                self._hold()
                return EXIT_OK, self._stop_reason
            link.connection.poll()
            now = clock.now_s()
            if link.connection.heartbeat_t_s is not None:
                self.safety.heard(link.connection.heard_t_s)
                if link.connection.heartbeat_t_s != last_hb:  # a fresh heartbeat: its mode is the vehicle's now
                    last_hb = link.connection.heartbeat_t_s
                    if not link.telemetry.in_command_mode:
                        self.safety.mode_left(link.telemetry.mode_name)
            s = link.telemetry.state
            pos_t = link.telemetry.position_t_s
            self.safety.motion(now, s.forward_m_s, s.yaw_rate_rad_s,
                               fresh=pos_t is not None and now - pos_t < self.cfg.policy_period_s * 3)
            frame = self._take_frame()
            self._log_camera_drops(now)
            self._log_signing_drops(now)
            verdict = self.safety.check(now, s.x_m, s.y_m)
            if verdict != self._verdict:
                self._verdict = verdict
                self.log.write(SafetyRecord(now, verdict.action, verdict.reason).as_json())
                if verdict.reason:
                    self._say(verdict.reason)
                    link.connection.send_statustext(4, verdict.reason)  # MAV_SEVERITY_WARNING
            if verdict.action == HAND_BACK:
                self._command = None
                if not self.safety.pilot_took_over:
                    self._hold()
                return EXIT_OK, verdict.reason
            if verdict.action == PAUSE:
                self._command = None
                if cfg.on_link_loss == "exit":
                    return EXIT_LINK_LOST, verdict.reason
            elif verdict.action == HOVER:
                self._command = Command(0.0, 0.0, self.stacker.newest_time_s)
                self._next_decision_t = None
            elif verdict.action == FLY and frame is not None and self._decision_due(frame.t_s):
                if self.mission is not None and self._mission_step(frame):
                    m = self.mission
                    return EXIT_OK, "mission: %d of %d waypoints reached, %s" % (m.reached, len(m.plan.legs),
                                                                                 self._mission_end)
                self._decide(frame)
            if self._command is not None and clock.now_s() >= self._next_setpoint:
                self._send(self._command)
            if clock.now_s() >= t_end:
                self._hold()
                return EXIT_OK, "flight duration %.0f s done" % cfg.duration_s
            wait = max(0.0, min(self._next_setpoint - clock.now_s(), longest))
            due = getattr(self.camera, "next_due_s", lambda: None)()
            if due is not None:
                wait = min(wait, max(0.0, due - clock.now_s()))
            if fds:
                try:
                    select.select(fds, [], [], wait)
                except InterruptedError:
                    pass
            elif wait > 0:
                time.sleep(wait)

    def _take_frame(self):
        frame = self.camera.read_latest()
        if frame is None:
            return None
        stream = getattr(frame, "stream", 0)
        if stream != self._stream:
            if self._stream is not None:
                self._new_stream(frame)
            self._stream = stream
        newest = self.stacker.newest_time_s
        if newest is not None and frame.t_s <= newest:
            self._frame_drops["not_newer"] += 1
            return None  # a repeated or reordered frame carries nothing new
        connection = getattr(self.link, "connection", None)  # (a test's stand-in link may have none)
        vehicle_t = connection.vehicle_time_s if connection is not None else None
        if getattr(self.camera, "on_vehicle_clock", False) and vehicle_t is not None and \
                vehicle_t - frame.t_s > self.cfg.policy_period_s:
            self._frame_drops["late"] += 1
            return None  # older than one decision period (module docstring)
        image = self._policy_frame(frame.image)
        # A picture with nothing in it that motion moves (every row one value: open ground under
        # an empty sky) repeats honestly while the vehicle flies: it never counts as the same
        # picture (onboard/safety.py, "a camera can freeze").
        same = self._last_image is not None and np.array_equal(image, self._last_image) and \
            bool(np.any(np.ptp(image.reshape(image.shape[0], -1) if image.ndim > 1 else image[None], axis=1) > 2))
        self._last_image = image
        self.stacker.push(frame.t_s, image)
        self.safety.frame(frame.recv_s, frame.t_s, same)
        self.frames += 1
        return frame

    def _new_stream(self, frame):
        """The camera restarted (a new stream): its frames do not stack with the old stream's, whose
        capture times may be on a clock that restarted with it, so the stack starts afresh at this
        frame, as at the first one (the oldest frame fills the missing slots)."""
        self.stacker.clear()
        self._next_decision_t = None
        self._last_image = None
        self.safety.camera_restarted()
        if self._first_decision_t is not None:  # the old stream's camera time (a new clock may start now)
            self._past_span = (self._past_span[0] + self._last_decision_t - self._first_decision_t,
                               self._past_span[1] + self._stream_decisions - 1)
        self._first_decision_t = self._last_decision_t = None
        self._stream_decisions = 0
        self.streams += 1
        self.say("camera: a new stream (the camera restarted), frame stack started afresh", stream=frame.stream,
                 frame_t_s=frame.t_s)

    def _camera_drops(self):
        drops = getattr(self.camera, "drops", None)
        if drops is None:
            return dict(self._frame_drops) if any(self._frame_drops.values()) else None
        return dict(drops(), **self._frame_drops)

    def _log_camera_drops(self, now):
        """A ``camera_drops`` log record when the camera dropped more datagrams (malformed,
        hostile or late: see CameraStreamReader), at most once a second, so a flood shows in
        the log without the log becoming the flood; the first one is also said."""
        if now < self._next_drops_log_s:
            return
        drops = self._camera_drops()
        if not drops or not any(drops.values()) or drops == self._drops_logged:
            return
        self._next_drops_log_s = now + 1.0
        if self._drops_logged is None:
            self._say("camera: dropping datagrams that are not frames of the expected size (%s)"
                      % ", ".join("%s %d" % kv for kv in sorted(drops.items()) if kv[1]))
        self._drops_logged = drops
        rec = {"type": "camera_drops", "t_s": now}
        rec.update(drops)
        self.log.write(rec)

    def _log_signing_drops(self, now):
        """A ``signing_drops`` record when the link dropped more messages for their signature
        (unsigned, another key, replayed: SPEC §5), at most once a second; the first is said."""
        drops = self.link.connection.signing_drops()
        if now < self._next_signing_log_s or not drops or not any(drops.values()) or drops == self._signing_logged:
            return
        self._next_signing_log_s = now + 1.0
        if self._signing_logged is None:
            self._say("link: dropping messages that are unsigned, signed with another key or replayed (%s)"
                      % ", ".join("%s %d" % kv for kv in sorted(drops.items()) if kv[1]))
        self._signing_logged = drops
        rec = {"type": "signing_drops", "t_s": now}
        rec.update(drops)
        self.log.write(rec)

    def _decision_due(self, t_s):
        # A grid of decision times 0.1 s apart in camera time; the first frame at or past a
        # grid point (within a little jitter) decides, so a 15 Hz camera still gives 10 Hz.
        if self._next_decision_t is None or t_s > self._next_decision_t + self.cfg.policy_period_s:
            self._next_decision_t = t_s
        if t_s + 0.02 < self._next_decision_t:
            return False
        self._next_decision_t += self.cfg.policy_period_s
        return True

    def _decide(self, frame):
        obs = self.stacker.stack_now()
        t0 = time.perf_counter()
        q = self.policy.q_values(obs)
        infer_ms = (time.perf_counter() - t0) * 1e3
        p = self._progress
        target = None
        if p is None:
            action = int(np.argmax(q))
            forward, rate = self.safety.clamp(self.cfg.forward_m_s, yaw_rate_of(action))
        elif p.action == missions.HOLD:
            action = int(np.argmax(q))  # logged; the hold flies zero speed and yaw rate
            forward, rate = 0.0, 0.0
            target = p.distance_m
        else:
            tm = self.link.telemetry
            yaw = tm.yaw_enu_rad if tm.yaw_enu_rad is not None else 0.0
            target, bearing = goal_relative(tm.state.x_m, tm.state.y_m, yaw, p.leg.x_m, p.leg.y_m)
            action = goal_action(q, bearing, self.cfg.mission_weight)
            forward, rate = self.safety.clamp(self.cfg.forward_m_s, yaw_rate_of(action))
        self._command = Command(forward, rate, frame.t_s)
        self._send(self._command)
        latency_ms = (self.clock.now_s() - frame.recv_s) * 1e3
        newest = obs[-1].reshape(1, -1) if obs.ndim == 2 else obs[-1]  # a scan is kept as a 1-row frame
        kept = self.recorder.write(newest) if self.recorder is not None else None  # after the setpoint
        self.decisions += 1
        self._stream_decisions += 1
        self.latencies_ms.append(latency_ms)
        if self._first_decision_t is None:
            self._first_decision_t = frame.t_s
        self._last_decision_t = frame.t_s
        self.infer_ms.append(infer_ms)
        self.log.write(DecisionRecord(self.clock.now_s(), frame.t_s, action, rate, seq=frame.seq, forward_m_s=forward,
                                      latency_ms=round(latency_ms, 3), infer_ms=round(infer_ms, 3),
                                      frame_index=kept, mission_seq=p.leg.seq if p is not None else None,
                                      target_m=round(target, 3) if target is not None else None).as_json())

    def _send(self, command):
        self.link.offboard.set_velocity_body(command.forward_m_s, command.yaw_rate_rad_s, command.frame_t_s)
        self.setpoints += 1
        self._next_setpoint = self.clock.now_s() + 1.0 / self.cfg.setpoint_hz

    def _hold(self):
        """Zero setpoint, then the autopilot's own hold: the aircraft is the pilot's again."""
        if not self.safety.pilot_took_over and self.link.telemetry.in_command_mode:
            self.link.offboard.set_velocity_body(0.0, 0.0, self.stacker.newest_time_s)
            self.setpoints += 1
            try:
                self.link.action.hold()
                answer = "accepted"
            except CommandError as e:
                answer = "result %s" % e.result
            self.say("commanded hold (%s): %s" % (self.link.action.hold_mode_name, answer))
        self._command = None

    def _summarize(self, code, reason):
        lat = np.array(self.latencies_ms) if self.latencies_ms else None
        flown = (self.clock.now_s() - self.control_t_s) if self.control_t_s is not None else 0.0
        return {"exit_code": code, "reason": reason, "flown_s": flown, "frames": self.frames,
                "decisions": self.decisions, "setpoints": self.setpoints,
                "setpoint_rate_hz": self.setpoints / flown if flown > 0 else 0.0,
                "decision_rate_hz": self.decisions / flown if flown > 0 else 0.0,
                # per second of camera time (simulated time on `deepflight sitl --speed F`): 10 Hz
                "decision_rate_camera_hz": self._camera_rate(),
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat is not None else None,
                "latency_ms_p99": float(np.percentile(lat, 99)) if lat is not None else None,
                "infer_ms_p50": float(np.median(self.infer_ms)) if self.infer_ms else None,
                # datagrams the frame port dropped, by reason (None: a camera without counters)
                "camera_drops": self._camera_drops(),
                "camera_restarts": self.streams,
                # messages the link dropped for their signature, by reason (None: not signing)
                "signing_drops": self.link.connection.signing_drops(),
                "mission": self._mission_summary()}

    def _camera_rate(self):
        """Decisions per second of camera time, over every stream the camera sent."""
        span, intervals = self._past_span
        if self._first_decision_t is not None:
            span += self._last_decision_t - self._first_decision_t
            intervals += self._stream_decisions - 1
        return intervals / span if intervals > 0 and span > 0 else 0.0

    def _mission_summary(self):
        m = self.mission
        if m is None:
            return None
        return {"legs": len(m.plan.legs), "reached": m.reached, "distance_m": round(m.distance_flown_m, 2),
                "time_s": (self._last_decision_t - self._first_decision_t
                           if self._first_decision_t is not None else 0.0),
                "end": self._mission_end}
