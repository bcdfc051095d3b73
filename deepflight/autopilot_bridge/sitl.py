"""The SITL vehicle: the Gymnasium environment's world behind a MAVLink autopilot, in real time.

One thread runs everything, so nothing races and the order of events is the order of
simulated time:

1. wait (select on the socket) until the wall clock reaches the next physics tick's
   real-time deadline, ``t_sim / speed``, handling every datagram that arrives meanwhile;
2. the autopilot turns mode, setpoint and state into a controller command, and the
   :class:`~deepflight.sim.world.ForestWorld` steps one 240 Hz tick under it;
3. the collision check (the env's rule: smallest laser range < 0.75 m) at 60 Hz;
4. telemetry that is due, and the setpoint's reflection (POSITION_TARGET_LOCAL_NED right
   after the first tick that used a new setpoint);
5. a camera frame when one is due (``camera_rate_hz`` of simulated time), and a run-log line.

The frame is what the env's sensor sees (``EnvConfig.sensor``, ``sitl --sensor``), drawn with
the env's error model and noise stream of the seed (:func:`deepflight.sim.sensors.model_for`,
``noise_rng``): ``rgb`` the camera's image; ``depth`` the 16-bit depth image in mm on the
camera stream (DEPTH16); ``laser`` the scan in mm per beam on the scan stream of its own
(SCAN16, ``scan_targets``, port 5602), with OBSTACLE_DISTANCE (72 sectors, the nearest per
sector: :mod:`~deepflight.autopilot_bridge.protocol.obstacles`) on the MAVLink links. In
lockstep the env draws a reading per step and so does the vehicle, on the same ticks and in
the same order, so each decodes to the env's observation bit for bit.

Every timestamp (telemetry, frames, log) is simulated time, so ``speed`` F changes only
how fast the wall clock runs past it.

Lockstep (``lockstep``, ``deepflight sitl --lockstep``): simulated time stops at each camera
frame while the runner flies (armed, in OFFBOARD/GUIDED) until a setpoint stamped with that
frame's capture time has arrived (``time_boot_ms``, the runner's stamp), and otherwise runs
as fast as the CPU allows; with nobody in control (on the ground, taking off, after the
runner let go) it runs in real time, as a vehicle waiting for its pilot does. The camera then runs at the policy rate (one frame per decision,
10 Hz) and the collision rule, the state log and the frames fall on the same physics ticks
as the env's steps (every 24th), so with ``in_flight`` (spawned at the env's start pose,
2.0 m, 1.0 m/s forward) the flight is ``ForestEnv``'s episode tick for tick. While it is
held, the network is read only at those frames, and the first setpoint stamped with the
held frame is its answer (what the runner sent after it waits for the next frame: a runner
starved of CPU may go to hover on its wall clock right after deciding), so what arrives
when on the wall clock cannot change the flight. A runner that stays silent for ``lockstep_timeout_s`` of wall
time ends the run with a ``lockstep_timeout`` record; while time stands, the heartbeat, the
streams and the frame are repeated every ``_KEEPALIVE_S`` of wall time (a runner that came
up late still finds the vehicle). When the machine cannot hold F, the loop runs as
fast as it can, logs a ``lag`` record with the speed it did hold, and stops owing the
lost time (it does not sprint to catch up). ``speed`` 0 runs unpaced.

The wall clock is injected (``wall_clock.now_s()``); the logic never reads time itself.
"""
from __future__ import annotations

import collections
import json
import math
import os
import select
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from deepflight.link.camera_stream import DEPTH16, SCAN16, CameraStreamWriter
from deepflight.link.frames import GeoOrigin
from deepflight.autopilot_bridge.udp import UdpLink
from deepflight.autopilot_bridge.protocol import VehicleProtocol
from deepflight.autopilot_bridge.personality import personality_for
from deepflight.autopilot_bridge.plan import MISSION
from deepflight.link.signing import LinkSigning
from deepflight.autopilot_bridge.mav_enums import MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO
from deepflight.link.modes import Mode
from deepflight.autopilot_bridge.vehicle import Autopilot
from deepflight.common.clock import MonotonicClock
from deepflight.autopilot_bridge.protocol.obstacles import obstacle_distance, sector_of_beams
from deepflight.common.ports import CAMERA_PORT, GROUND_STATION_PORT, OFFBOARD_API_PORT, SCAN_PORT, VEHICLE_PORT
from deepflight.sim import sensors
from deepflight.sim.laser import beam_angles
from deepflight.sim.config import EnvConfig
from deepflight.sim.forest import scripted_forest, start_yaw_and_forest
from deepflight.sim.looks import draw_look
from deepflight.sim.vehicle import ControlCommand
from deepflight.sim.world import ForestWorld

_LAG_TOLERANCE_S = 0.25  # wall seconds behind schedule before it counts as not keeping up
_KEEPALIVE_S = 0.25  # lockstep: wall seconds between repeats of telemetry and frame while time stands
_STAMP_TOLERANCE_MS = 1  # a setpoint answers a frame whose capture time is this close (ms)
_MAX_PENDING = 1000  # datagrams read but not yet handled (lockstep): no more are read beyond


@dataclass(frozen=True)
class SitlConfig:
    """Everything ``deepflight sitl`` can be told."""

    autopilot: str = "px4"  # a personality's NAME: "px4" or "ardupilot"
    sysid: int = 1
    listen_host: str = "0.0.0.0"
    listen_port: int = VEHICLE_PORT  # PX4 SITL's offboard-link local port
    targets: tuple = (("127.0.0.1", OFFBOARD_API_PORT), ("127.0.0.1", GROUND_STATION_PORT))
    camera_targets: tuple = (("127.0.0.1", CAMERA_PORT),)
    scan_targets: tuple = (("127.0.0.1", SCAN_PORT),)  # the laser's scan stream (env.sensor "laser")
    camera_rate_hz: float = 30.0  # 0: no camera stream
    speed: float = 1.0  # real-time factor; 0: as fast as possible
    seed: int = 0
    obstacles: tuple | None = None  # ((x, y, radius), ...) instead of a random forest
    # (x, y, yaw) ENU; None: the forest centre facing north, or with in_flight in a seeded
    # forest the env's start of that seed (its random yaw), as ForestEnv.reset(seed) starts
    start: tuple | None = None
    log_path: str | None = None
    log_rate_hz: float = 10.0
    collision_check_hz: float = 60.0
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    env: EnvConfig = field(default_factory=EnvConfig)
    signing_key: bytes | None = field(default=None, repr=False)  # SPEC §5; never printed
    signing_link_id: int = 0
    lockstep: bool = False  # hold simulated time at each frame until its stamped setpoint arrives
    lockstep_timeout_s: float = 30.0  # wall seconds a held frame waits for its answer
    in_flight: bool = False  # spawn at the start pose at the env's altitude and speed, armed, airborne
    exit_on_collision: bool = False  # end the run at the first collision, as an env episode ends

    def __post_init__(self):
        personality_for(self.autopilot)  # ValueError unless it names one
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid={self.sysid} out of range 1..255")
        if not (self.speed == 0 or 0.01 <= self.speed <= 1000) or not math.isfinite(self.speed):
            raise ValueError(f"speed={self.speed!r} must be 0 (unpaced) or in [0.01, 1000]")
        if not 0 <= self.camera_rate_hz <= 240 or not 0 < self.log_rate_hz <= 240:
            raise ValueError("camera_rate_hz must be in [0, 240] and log_rate_hz in (0, 240]")
        if self.lockstep:
            if self.camera_rate_hz != self.env.policy_hz:
                raise ValueError(f"lockstep holds time at each frame, one per policy decision: the camera rate "
                                 f"must be the policy rate, {self.env.policy_hz:g} Hz (--camera-rate {self.camera_rate_hz:g})")
            if not math.isfinite(self.lockstep_timeout_s) or not 0.1 <= self.lockstep_timeout_s <= 3600:
                raise ValueError(f"lockstep_timeout_s={self.lockstep_timeout_s!r} must be in [0.1, 3600] s")


class LineReader:
    """Lines from a pipe (``sitl --episodes-from-stdin``'s requests), read without blocking. A
    line longer than ``MAX_LINE`` bytes is kept cut there (its reader refuses it): a pipe that
    never sends a newline cannot make the buffer grow."""

    MAX_LINE = 256

    def __init__(self, fd: int):
        self.fd = fd
        self._buf = b""
        self._overlong = False  # the line being read passed MAX_LINE: the rest of it is dropped
        self._lines: collections.deque = collections.deque()
        self._eof = False

    @property
    def ended(self) -> bool:
        """The pipe closed (EOF) and every line was taken."""
        return self._eof and not self._lines

    def fileno(self) -> int:
        return self.fd

    def read(self) -> None:
        """Take what the pipe holds now (call it when select says it is readable)."""
        data = os.read(self.fd, 4096)
        if not data:
            self._eof = True
            if self._buf:
                self._lines.append(self._buf)
            self._buf = b""
            return
        parts = data.split(b"\n")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if not self._overlong:
                self._buf += part
                if len(self._buf) > self.MAX_LINE:
                    self._buf, self._overlong = self._buf[:self.MAX_LINE], True
            if not last:  # a newline ended this line
                self._lines.append(self._buf)
                self._buf, self._overlong = b"", False

    def line(self) -> str | None:
        """The next whole line, stripped (undecodable bytes replaced), or None."""
        if not self._lines:
            return None
        return self._lines.popleft().decode("utf-8", "replace").strip()


class RunLog:
    """JSON lines: one object per line, each with ``type`` and simulated ``t_s``."""

    def __init__(self, path: str | None):
        self._f = open(path, "w", buffering=1 << 16) if path else None

    def write(self, record: dict) -> None:
        if self._f is not None:
            self._f.write(json.dumps(record, separators=(",", ":")) + "\n")

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


class MissionLog:
    """The mission's progress in the run log (a ``Plan`` listener), so a harness or a replay
    reads it as it reads collisions: ``{"type": "mission", "t_s", "event", ...}`` with event
    ``uploaded`` (every item: ``seq``, ``command``, its place in the sim's frame ``x``, ``y``,
    ``z`` (None where it names none, ``Plan.local``) and ``param1``-``param2``: hold and
    acceptance radius; ``first_seq``: the first item flown, 1 where item 0 is ArduPilot's home),
    ``current`` (``seq``: MISSION_CURRENT moved) and ``reached`` (``seq``: MISSION_ITEM_REACHED)."""

    def __init__(self, plan, log: RunLog, clock, first_seq: int = 0):
        self.plan, self.log, self.clock, self.first_seq = plan, log, clock, first_seq

    def _write(self, event: str, **fields) -> None:
        self.log.write({"type": "mission", "t_s": self.clock.now_s(), "event": event, **fields})

    def on_current(self, seq: int) -> None:
        self._write("current", seq=seq)

    def on_reached(self, seq: int) -> None:
        self._write("reached", seq=seq)

    def on_stored(self, plan_type: int) -> None:
        if plan_type != MISSION:
            return
        items = []
        for it in self.plan.mission:
            x, y, z = self.plan.local(it)
            items.append({"seq": it.seq, "command": it.command, "x": x, "y": y, "z": z,
                          "param1": _finite_or_none(it.param1), "param2": _finite_or_none(it.param2)})
        self._write("uploaded", items=items, first_seq=self.first_seq)


def _finite_or_none(v: float):
    return float(v) if math.isfinite(v) else None  # NaN (MAVLink's "unused") is not JSON


def _setpoint_json(sp):
    if sp is None:
        return None
    return {k: v for k, v in (("frame", sp.frame), ("velocity", sp.velocity), ("position", sp.position),
                              ("climb_m_s", sp.climb_m_s), ("altitude_m", sp.altitude_m),
                              ("yaw_enu", sp.yaw_enu), ("yaw_rate_rad_s", sp.yaw_rate_rad_s),
                              ("t_s", sp.t_s)) if v is not None}


class Sitl:
    """A simulated vehicle on the network. ``run()`` until ``stop()`` or a duration."""

    def __init__(self, cfg: SitlConfig = SitlConfig(), wall_clock=None, unix_clock=time.time):
        """``unix_clock()``: Unix seconds, for the signing timestamps (SPEC §5) only."""
        self.cfg = cfg
        env = cfg.env
        self.wall = wall_clock or MonotonicClock()
        self.world = ForestWorld(env.vehicle, env.camera, env.laser)
        self.clock = self.world.clock
        self.peers: dict = {}
        self._pending: collections.deque = collections.deque()  # (data, addr) read, not yet handled
        self.link = UdpLink(cfg.listen_host, cfg.listen_port, cfg.targets, peers=self.peers)
        self.signing = LinkSigning(cfg.signing_key, unix_clock, cfg.signing_link_id) if cfg.signing_key else None
        self._sectors = sector_of_beams(beam_angles(env.laser))
        targets = cfg.scan_targets if env.sensor == "laser" else cfg.camera_targets
        self.camera = CameraStreamWriter(targets) if cfg.camera_rate_hz > 0 else None
        self._dt = self.world.dt_s
        # lockstep: the env's rule at the env's rate (each step's end), the state log on the same ticks
        check_hz = env.policy_hz if cfg.lockstep else cfg.collision_check_hz
        self._check_every = max(1, int(round(env.vehicle.physics_hz / check_hz)))
        self._ticks_per_frame = max(1, int(round(env.vehicle.physics_hz / env.policy_hz)))
        self._ticks_per_log = max(1, int(round(env.vehicle.physics_hz / cfg.log_rate_hz)))
        self._running = False
        self.stop_requested = False  # stop() was called (SIGTERM, Ctrl-C): the run did not end by itself
        self._begin(cfg)

    def _begin(self, cfg: SitlConfig, keep_control: bool = False, announce: bool = False, stream=None) -> None:
        """Everything of one run (one episode): the seed's forest, look and sensor errors, the
        world reset into it, a fresh autopilot and protocol on the same link, the run log.
        ``keep_control``: the vehicle comes up in the command mode (OFFBOARD / GUIDED);
        ``announce``: every telemetry stream goes out once before the first frame (a runner that
        flew the run before learns the new boot time before it sees the new stream); ``stream``:
        the run before's last setpoint, its companion's stream going on (``Autopilot.spawn_in_flight``)."""
        self.cfg = cfg
        env = cfg.env
        start = cfg.start if cfg.start is not None else (0.0, 0.0, math.pi / 2)
        if cfg.obstacles is not None:
            forest = scripted_forest(cfg.obstacles, env.forest.cylinder_height_m)
        else:
            # the env's draw order: the same seed gives the env's forest (SPEC §1)
            env_yaw, forest = start_yaw_and_forest(env.forest, np.random.default_rng(cfg.seed), start[:2])
            if cfg.start is None and cfg.in_flight:
                start = (0.0, 0.0, env_yaw)
        self.forest = forest
        # the env's look of this seed (SPEC §1): the camera stream shows what ForestEnv.reset(seed) shows
        self.look = draw_look(env.looks, cfg.seed, env.plain_share)
        self.rest_z_m = env.vehicle.size_m[2] / 2
        x, y, yaw = start
        if cfg.in_flight:  # where ForestEnv.reset starts: its altitude, already at its speed
            self.world.reset(forest, x, y, env.altitude_m, yaw, env.forward_speed_m_s, look=self.look)
        else:
            self.world.reset(forest, x, y, self.rest_z_m, yaw, 0.0, look=self.look)
            self.world.quad.armed = False
        self.log = RunLog(cfg.log_path)
        # which world this run flew: a named forest of SPEC §1 and its seed, or a scripted scene
        # with its cylinders (x, y, radius), so the log alone redraws the flight (deepflight replay)
        scene = {"type": "scene", "forest": "scripted" if cfg.obstacles is not None else env.forest.name,
                 "seed": None if cfg.obstacles is not None else cfg.seed, "cylinders": len(forest),
                 "start": list(start), "in_flight": cfg.in_flight, "lockstep": cfg.lockstep,
                 "looks": self.look.name, "look": self.look.to_json(), "sensor": env.sensor}
        if cfg.obstacles is not None:
            scene["obstacles"] = [list(ob) for ob in forest.as_list()]
        self.log.write(scene)
        self.autopilot = Autopilot(personality_for(cfg.autopilot), rest_z_m=self.rest_z_m,
                                   brake_m_s2=env.vehicle.max_accel_m_s2,
                                   notify=self._notify, clock=self.clock)
        self._pending.clear()
        self.log.write({"type": "signing", "enabled": self.signing is not None, "link_id": cfg.signing_link_id})
        self._drops_logged = self.signing.total_drops() if self.signing is not None else 0
        self._next_drops_log_wall = -math.inf
        self.protocol = VehicleProtocol(self.autopilot, self.clock, self.link.send, self.link.broadcast,
                                        sysid=cfg.sysid, origin=cfg.origin, on_event=self._event,
                                        signing=self.signing)
        self.protocol.peers = self.peers
        self.autopilot.plan.listeners.append(MissionLog(self.autopilot.plan, self.log, self.clock,
                                                        self.autopilot.personality.MISSION_FIRST_ITEM))
        # for depth and laser, the env's error model of this seed and its noise stream
        self._sensor_model = self._sensor_rng = None
        if env.sensor != "rgb":
            self._sensor_model = sensors.model_for(env.sensor, env.looks, cfg.seed)
            self._sensor_rng = sensors.noise_rng(cfg.seed)
        self._next_cam = 0.0
        self._next_log = 0.0
        self._in_contact = False
        self.collisions = 0
        self.lag_events = 0
        self.d_obs_m = env.laser.range_m
        self.state = self.world.state()
        self.autopilot.reset_home(self.state)
        if cfg.in_flight:
            self.autopilot.spawn_in_flight(self.state, keep_control, stream)
        self.held_speeds: list = []
        # lockstep: the frame held (capture time in ms) until a setpoint stamped with it is taken
        self._held_ms: int | None = None
        self._answered = False
        self._last_frame = None  # (us, image) of the newest frame, repeated while time stands
        self._first_control = cfg.in_flight  # spawned: time stands at 0 until the runner first answers
        self.lockstep_timeouts = 0
        self.protocol.setpoints.on_taken = self._on_setpoint_taken
        self.protocol.tick(self.state)
        if announce:
            self.protocol.streams.send_all()
        if cfg.lockstep:  # tick 0 is the env's reset: its frame, its log line (in flight: once the runner has it)
            if not self._first_control:
                self._log_state(self.state)
            self._send_frame(self.state)

    def next_episode(self, seed: int, log_path: str | None) -> None:
        """Start the forest of ``seed`` (``ForestEnv.reset(seed)``'s, in flight at its start) after
        a run that ended, on the same link, as ``deepflight sitl --episodes-from-stdin`` does:
        simulated time starts again at 0 (in lockstep the env's episode tick for tick; its boot
        time that of a vehicle that rebooted), the camera begins a new stream, and a vehicle the
        runner had in its command mode comes up in it, armed, so the runner's flight goes on in
        the new forest."""
        if not self.cfg.in_flight or self.cfg.obstacles is not None:
            raise ValueError("episodes one after another need a seeded forest and in_flight")
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed {seed!r}: must be an integer >= 0")
        from dataclasses import replace

        keep = self.autopilot.mode is Mode.OFFBOARD
        stream = self.autopilot.setpoint if keep else None
        self.log.close()
        if self.camera is not None:
            self.camera.restart()
        self._begin(replace(self.cfg, seed=seed, log_path=log_path, start=None), keep_control=keep, announce=True,
                    stream=stream)

    # -- wiring -------------------------------------------------------------------------
    def _notify(self, severity: int, text: str) -> None:
        self.protocol.statustext(severity, text)

    def _event(self, kind: str, **fields) -> None:
        if kind == "statustext":
            self.log.write({"type": "statustext", "t_s": self.clock.now_s(), **fields})
        elif kind in ("command", "param", "handler_error", "stale_setpoint", "companion_statustext"):
            self.log.write({"type": kind, "t_s": self.clock.now_s(), **fields})

    @property
    def port(self) -> int:
        return self.link.port

    # -- one tick -----------------------------------------------------------------------
    def step(self) -> None:
        """One physics tick with everything that hangs off it."""
        world, ap = self.world, self.autopilot
        cmd = ap.update(self.state)
        world.quad.armed = cmd is not None
        world.step(cmd if cmd is not None else ControlCommand(), 1)
        s = self.state = world.state()
        if world.ticks % self._check_every == 0:
            self._check_collision(s)
        self.protocol.tick(s)
        t = s.t_s
        if self.cfg.lockstep:  # on the env's ticks: a frame per step, the log on the same grid
            if self.camera is not None and world.ticks % self._ticks_per_frame == 0:
                self._send_frame(s)
            if world.ticks % self._ticks_per_log == 0:
                self._log_state(s)
        else:
            if self.camera is not None and t + 1e-9 >= self._next_cam:
                self._next_cam += 1.0 / self.cfg.camera_rate_hz
                if self._next_cam <= t:
                    self._next_cam = t + 1.0 / self.cfg.camera_rate_hz
                self._send_frame(s)
            if t + 1e-9 >= self._next_log:
                self._next_log += 1.0 / self.cfg.log_rate_hz
                self._log_state(s)
        if self.signing is not None:
            self._log_signing_drops()

    # -- lockstep -----------------------------------------------------------------------
    def _send_frame(self, s) -> None:
        """Read the sensor in state ``s`` and publish it; in lockstep, hold time at it if the runner flies."""
        us = self.clock.now_us()
        env, world = self.cfg.env, self.world
        if env.sensor == "rgb":
            reading = (world.render(s), None)
        elif env.sensor == "depth":
            reading = (sensors.depth_mm(self._sensor_model, world.render_depth(s), self._sensor_rng), DEPTH16)
        else:
            scan = sensors.laser_mm(self._sensor_model, world.laser_scan_fast(s), self._sensor_rng, env.laser.range_m)
            reading = (scan[None, :], SCAN16)
        self._last_frame = (us,) + reading
        self._publish(*self._last_frame)
        if self.cfg.lockstep and self._gated():
            self._held_ms, self._answered = int(round(us / 1000)), False
            self.protocol.setpoints.awaited_ms = self._held_ms

    def _publish(self, us: int, image, fmt) -> None:
        self.camera.send(us, us, image, fmt)
        if fmt == SCAN16:
            self.protocol.broadcast(obstacle_distance(self.protocol.enc, us, image[0], self._sectors,
                                                      self.cfg.env.laser.range_m))

    def _gated(self) -> bool:
        """Whether the runner flies now, so time waits for its answers: from an in-flight spawn
        until its first answer, then while armed in OFFBOARD (PX4) or GUIDED (ArduCopter)."""
        ap = self.autopilot
        return self._first_control or (ap.armed and ap.mode is Mode.OFFBOARD and not ap.crashed)

    def _on_setpoint_taken(self, stamp_ms: int) -> None:
        held = self._held_ms
        if held is not None and abs((stamp_ms - held + (1 << 31)) % (1 << 32) - (1 << 31)) <= _STAMP_TOLERANCE_MS:
            self._answered = True

    def _keepalive(self) -> None:
        """While time stands: telemetry and the held frame again (a new sequence number, the
        same capture time), for a runner that was not listening yet when they first went out."""
        self.protocol.streams.send_all()
        if self._last_frame is not None:
            self._publish(*self._last_frame)

    def _wait_for_answer(self) -> None:
        """Hold simulated time at the held frame until a setpoint stamped with it is taken,
        the runner lets go (the mode left, disarmed), or ``lockstep_timeout_s`` of wall time."""
        wall, timeout = self.wall, self.cfg.lockstep_timeout_s
        start = wall.now_s()
        next_keepalive = start + _KEEPALIVE_S
        while self._running and not self._answered and self._gated():
            self.poll(0.01)
            if self._answered:
                break
            now = wall.now_s()
            if now >= next_keepalive:
                self._keepalive()
                next_keepalive = now + _KEEPALIVE_S
            if now - start > timeout:
                self.lockstep_timeouts += 1
                t = self.clock.now_s()
                self.log.write({"type": "lockstep_timeout", "t_s": t, "frame_t_s": self._held_ms / 1000,
                                "waited_wall_s": now - start, "mode": self._mode_name()})
                print(f"deepflight sitl: lockstep: no setpoint stamped with the frame of t = {t:.3f} s within "
                      f"{timeout:g} s of wall time; is the runner flying (its log says why not)? Stopping.",
                      file=sys.stderr, flush=True)
                self._running = False
                break
        if self._answered and self._first_control:
            self._first_control = False
            self._log_state(self.state)  # t = 0 in the runner's hands: where the env's episode starts
        self._held_ms = self.protocol.setpoints.awaited_ms = None

    def _log_signing_drops(self) -> None:
        """A ``signing_drops`` record when more messages were dropped for their signature, at
        most once a second of wall time, so a flood shows without the log becoming one."""
        total = self.signing.total_drops()
        if total == self._drops_logged or self.wall.now_s() < self._next_drops_log_wall:
            return
        if self._drops_logged == 0:
            print("deepflight sitl: signing: dropping messages that are unsigned, signed with another key or "
                  "replayed (counts in the run log)", file=sys.stderr, flush=True)
        self._drops_logged = total
        self._next_drops_log_wall = self.wall.now_s() + 1.0
        self.log.write({"type": "signing_drops", "t_s": self.clock.now_s(), **self.signing.drops})

    def _check_collision(self, s) -> None:
        _, ranges = self.world.laser_min_ranges(s)
        finite = ranges[np.isfinite(ranges)]
        rng = self.cfg.env.laser.range_m
        self.d_obs_m = float(min(finite.min(), rng)) if finite.size else rng
        hit = self.d_obs_m < self.cfg.env.reward.crash_distance_m and s.z < self.forest.height_m
        if hit and not self._in_contact:
            self.collisions += 1
            self.autopilot.on_collision()
            self.protocol.statustext(MAV_SEVERITY_CRITICAL, f"collision: obstacle at {self.d_obs_m:.2f} m, disarmed")
            self.log.write({"type": "collision", "t_s": s.t_s, "pose": self._pose(s), "d_obs_m": self.d_obs_m,
                            "mode": self._mode_name(), "setpoint": _setpoint_json(self.autopilot.setpoint)})
            if self.cfg.exit_on_collision:
                self._running = False
        self._in_contact = hit

    def _pose(self, s) -> dict:
        return {"x": s.x, "y": s.y, "z": s.z, "yaw": s.yaw}

    def _mode_name(self) -> str:
        return self.autopilot.personality.mode_name(self.autopilot.mode)

    def _log_state(self, s) -> None:
        ap = self.autopilot
        self.log.write({"type": "state", "t_s": s.t_s, "wall_s": self.wall.now_s(), "pose": self._pose(s),
                        "velocity": {"vx": s.vx, "vy": s.vy, "vz": s.vz}, "mode": self._mode_name(),
                        "armed": ap.armed, "landed": ap.landed.name, "setpoint": _setpoint_json(ap.setpoint),
                        "d_obs_m": self.d_obs_m, "collisions": self.collisions})

    # -- the real-time loop -------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> int:
        """Handle every datagram waiting, waiting up to ``timeout_s`` for the first. In
        lockstep, the datagram that answers the held frame is the last one handled: what
        the runner sent after it (a repeat, a hover chosen while this process was starved of
        CPU) waits for the next frame, so the held frame's answer flies its step."""
        pending = self._pending
        if timeout_s > 0 and not pending:
            select.select([self.link.sock], [], [], timeout_s)
        if len(pending) < _MAX_PENDING:
            pending.extend(self.link.recv_all())
        n = 0
        while pending:
            data, addr = pending.popleft()
            self.protocol.handle_datagram(data, addr)
            n += 1
            if self._held_ms is not None and self._answered:
                break
        return n

    def _poll_until(self, deadline_wall_s: float) -> None:
        """Handle datagrams until the wall clock reaches ``deadline_wall_s`` (at least one poll)."""
        while True:
            left = deadline_wall_s - self.wall.now_s()
            self.poll(left if left > 0 else 0.0)
            if left <= 0:
                break

    def stop(self) -> None:
        self._running = False
        self.stop_requested = True

    def run(self, duration_s: float | None = None) -> dict:
        """Fly until ``stop()`` or ``duration_s`` of simulated time; returns a summary."""
        speed = self.cfg.speed
        wall = self.wall
        self._running = True
        t_end = math.inf if duration_s is None else self.clock.now_s() + duration_s
        w0, s0 = wall.now_s(), self.clock.now_s()
        win_w, win_s = w0, s0  # the window over which the held speed is measured
        start_w, start_s = w0, s0
        free = None  # lockstep without a runner in control: (wall, sim) that real time runs from
        while self._running and self.clock.now_s() + 1e-9 < t_end:
            sim_next = self.clock.now_s() + self._dt
            if self.cfg.lockstep:
                if self._held_ms is not None:
                    free = None
                    self._wait_for_answer()
                    if not self._running:
                        break
                elif self._gated():
                    free = None  # the runner flies, no frame's tick: nothing is read, so the
                    # moment a datagram arrives on the wall clock cannot change the flight
                else:  # nobody to wait for (on the ground, taking off, after the runner let go): 1x
                    now_w = wall.now_s()
                    if free is None or now_w - (free[0] + sim_next - free[1]) > _LAG_TOLERANCE_S:
                        free = (now_w, self.clock.now_s())
                    self._poll_until(free[0] + sim_next - free[1])
            elif speed > 0:
                deadline = w0 + (sim_next - s0) / speed
                self._poll_until(deadline)
                behind = wall.now_s() - deadline
                if behind > _LAG_TOLERANCE_S:
                    now_w, now_s = wall.now_s(), self.clock.now_s()
                    held = (now_s - win_s) / max(now_w - win_w, 1e-9)
                    self.lag_events += 1
                    self.held_speeds.append(held)
                    self.log.write({"type": "lag", "t_s": now_s, "wall_s": now_w, "requested_speed": speed,
                                    "held_speed": held, "behind_s": behind})
                    if self.lag_events == 1:
                        print(f"deepflight sitl: cannot keep up with --speed {speed:g} (held {held:.2f}x); "
                              "see the run log", file=sys.stderr)
                    w0, s0 = now_w, now_s  # stop owing the lost time
                    win_w, win_s = now_w, now_s
            else:
                self.poll(0.0)
            self.step()
            if wall.now_s() - win_w > 5.0:
                win_w, win_s = wall.now_s(), self.clock.now_s()
        elapsed = wall.now_s() - start_w
        sim = self.clock.now_s() - start_s
        if self.signing is not None and self.signing.total_drops() != self._drops_logged:
            self._next_drops_log_wall = -math.inf
            self._log_signing_drops()  # the final count, whatever the rate limit
        return {"sim_s": sim, "wall_s": elapsed, "speed_held": sim / elapsed if elapsed > 0 else math.inf,
                "lag_events": self.lag_events, "collisions": self.collisions,
                "lockstep_timeouts": self.lockstep_timeouts,
                "counters": vars(self.protocol.counters),
                "signing_drops": dict(self.signing.drops) if self.signing is not None else None}

    def linger(self, seconds: float, why: str, requests=None, announce: bool = True) -> str | None:
        """After a run that ended by itself (``why``: "collision", "30.0 s flown"): the run log ends
        here; then, for up to ``seconds`` of wall time or until ``stop()``, the link is answered
        with simulated time stopped (no tick, no frame, no log record: the flight is over), so a
        companion's last commands, a hold on its way out, get their ACKs at once. Heartbeats go
        on every 0.25 s, and a STATUSTEXT says the run ended and why.

        ``requests``: a :class:`LineReader` (``sitl --episodes-from-stdin``): the linger also ends
        at its next line, which it returns (None: it ended, or the time ran out). ``announce``
        False: no STATUSTEXT (a linger that goes on after a refused request)."""
        self.log.close()
        if announce:
            self.protocol.statustext(MAV_SEVERITY_INFO, f"run ended: {why}")
        deadline = self.wall.now_s() + seconds
        next_keepalive = self.wall.now_s()
        while not self.stop_requested:
            now = self.wall.now_s()
            if now >= deadline:
                break
            if now >= next_keepalive:
                self.protocol.broadcast(self.protocol.heartbeat())
                next_keepalive = now + _KEEPALIVE_S
            wait = min(deadline, next_keepalive) - now
            if requests is not None:
                if requests.ended:
                    return None
                line = requests.line()
                if line is not None:
                    return line
                ready, _, _ = select.select([self.link.sock, requests.fileno()], [], [], max(0.0, wait))
                if requests.fileno() in ready:
                    requests.read()
                wait = 0.0
            self.poll(wait)
        return None

    def close(self) -> None:
        self.log.close()
        self.link.close()
        if self.camera is not None:
            self.camera.close()
        self.world.close()
