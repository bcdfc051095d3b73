"""Full-stack episodes: `deepflight sitl` and `deepflight fly` as two processes over MAVLink.

Episode ``i`` of an evaluation with seed ``S`` flies the forest and start pose that
``ForestEnv.reset(seed=S + i)`` draws (the very forest of ``deepflight eval``'s episode i),
handed to the vehicle as a scripted scene. The runner arms, takes off to 2.0 m and flies
until a collision or 100 s of vehicle time under the policy (the env's 1000 steps); this
module watches as a ground station would (heartbeat mode, STATUSTEXT, vehicle time).

With ``lockstep`` the vehicle builds the forest of that seed itself (``sitl --seed S``),
spawns in flight at the env's start pose and holds simulated time at each frame until the
runner's setpoint for it is in (``sitl --lockstep --in-flight``): the runner takes over where
``ForestEnv.reset`` starts, and the flight is the env's episode tick for tick.

Distance, encounters, crash and return come from the vehicle's run log, read the way the
environment counts them: its 10 Hz ``state`` records from the moment OFFBOARD/GUIDED
began, the env's encounter tracker fed with the env's laser ranges at each logged pose,
and the env's reward of each record's ``d_obs_m``.

Not part of the runner (it imports the simulator); the runner runs as its own process.
"""
import collections
import json
import math
import os
import random
import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np

IN_CONTROL_MODES = ("OFFBOARD", "GUIDED")


# Ports handed to processes that bind them later. A port the kernel hands out itself (bind to
# port 0, an unbound sendto) comes from its ephemeral range, so a pick from that range can be
# taken by any socket in the meantime: CI once failed on "Address already in use" that way.
# Picks come from below that range instead, above Ray's worker ports (10002-19999), and not
# again among a process's next 1 024 picks (long after its first taker bound it or ended), so
# only a process that binds a fixed port of its own can collide.
PICK_FROM_PORT = 20000
_handed_out = collections.deque(maxlen=1024)


def _ephemeral_low(path="/proc/sys/net/ipv4/ip_local_port_range"):
    try:
        with open(path) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 49152  # IANA's dynamic range, what macOS and Windows use


def free_port(kind=socket.SOCK_DGRAM):
    """A loopback port (UDP, or TCP with ``socket.SOCK_STREAM``) outside the kernel's ephemeral
    range that is free now and none of this process's last 1 024 picks (a kernel pick when
    that range leaves no room below it)."""
    high = min(_ephemeral_low(), 32768)
    if high - PICK_FROM_PORT >= 1000:
        rng = random.Random()
        for _ in range(200):
            port = rng.randrange(PICK_FROM_PORT, high)
            if port not in _handed_out and _bindable(port, kind):
                _handed_out.append(port)
                return port
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bindable(port, kind):
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_udp_port():
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port():
    return free_port(socket.SOCK_STREAM)


def free_udp_ports(n):
    """``n`` distinct loopback UDP ports that were free a moment ago."""
    ports = set()
    while len(ports) < n:
        ports.add(free_udp_port())
    return list(ports)


PORT_ATTEMPTS = 3  # starts of one episode on fresh ports when a process finds its port taken
LINGER_S = 10.0  # lockstep: wall seconds the vehicle answers the runner after the episode (stopped sooner)
# lockstep: wall seconds a held frame waits for the runner's answer. The first one waits while the runner
# process starts (torch's import alone took 30 s on a 2-core machine running five other jobs: a Ray test
# failed on sitl's default of 30); the harness's own deadlines catch a runner that is gone.
LOCKSTEP_TIMEOUT_S = 120.0


def _port_was_taken(workdir):
    for name in ("vehicle.err", "runner.err"):
        try:
            with open(os.path.join(workdir, name)) as f:
                if "Address already in use" in f.read():
                    return True
        except OSError:
            pass
    return False


def scene_for_seed(env, seed):
    """(forest, (x, y, yaw)) of ``env.reset(seed=seed)``: the in-process evaluation's episode."""
    env.reset(seed=seed)
    x, y, yaw = env.trajectory[0]
    return env.forest, (x, y, yaw)


def write_scene(path, forest, start):
    x, y, yaw = start
    heading_deg = (90.0 - math.degrees(yaw)) % 360.0
    with open(path, "w") as f:
        json.dump({"obstacles": [[float(a), float(b), float(r)] for a, b, r in
                                 zip(forest.x, forest.y, forest.radius)],
                   "start": [x, y, heading_deg]}, f)


def _read_jsonl(path):
    out = []
    if os.path.isfile(path):
        with open(path) as f:
            for line in f:
                if line.endswith("\n"):
                    out.append(json.loads(line))
    return out


def _stop(proc, sig=signal.SIGTERM, wait_s=10.0):
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _die_with_parent():
    """In a child between fork and exec: SIGTERM it when the process that started it dies (Linux's
    PR_SET_PDEATHSIG), so a harness killed mid-episode (a Ray worker) leaves no vehicle or runner
    flying on its own."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG


_CHILD_SETUP = _die_with_parent if sys.platform.startswith("linux") else None


class EpisodeRun(object):
    """What one full-stack episode left: vehicle and runner logs, and how it ended."""

    def __init__(self, vehicle_log, runner_log, ended, wall_s, land_seq=None):
        self.vehicle_log, self.runner_log, self.ended, self.wall_s = vehicle_log, runner_log, ended, wall_s
        self.land_seq = land_seq  # a mission's LAND item (None: no mission)


def fly_episode(model, forest, start, workdir, speed=1.0, max_s=100.0, backend="auto", autopilot="px4",
                boot_timeout_s=60.0, say=None, lockstep=None, record_frames=None, looks=("plain", None),
                mission=None, mission_weight=None, sensor="rgb", link_relay=None):
    """Run the vehicle and the runner for one episode; returns an :class:`EpisodeRun`.

    ``sensor``: what the vehicle streams and the runner's model reads (SPEC §1: ``sitl
    --sensor``, ``fly --sensor``): rgb frames or depth images on the camera stream, or the
    laser's scans on the scan stream (sent to the port the camera's would use).

    ``mission``: a :class:`~deepflight.harness.ground_station.GroundMission`, uploaded through
    the watching ground station's client once the vehicle is up and before the runner starts
    (so its download finds it); the runner flies it (``fly --mission --mission-weight W``), and
    the episode ends as well when MISSION_CURRENT reaches the LAND item (the runner handed the
    landing back: ``ended`` "reached"). In lockstep the vehicle flies one step past ``max_s``,
    so an arrival on the last step is still handed back and logged.

    ``looks``: ``(name, seed)``: the vehicle's camera shows the look ``name`` drawn from
    ``seed`` (SPEC §1; the env's look of that seed), ``("plain", None)`` the paper's.

    ``record_frames``: a folder where the runner keeps its policy frames (``fly
    --record-frames``), for ``deepflight replay``; None: not kept.

    ``link_relay``: None, or the keywords of a :class:`~deepflight.harness.relay.Relay`
    (``forward``, ``back``: :class:`~deepflight.harness.relay.Impairment`; ``seed``): the
    MAVLink link from the vehicle to the runner runs through that relay, in this process.

    ``lockstep``: None (real time at ``speed``: the runner arms, takes off and takes over), or
    ``(seed, forest_name)``: the vehicle flies that seed's forest in lockstep from the env's
    start in flight, and ends the episode itself (first collision, or ``max_s``)."""
    from deepflight.link.client import VehicleClient
    from deepflight.common.clock import MonotonicClock

    os.makedirs(workdir, exist_ok=True)
    scene = os.path.join(workdir, "scene.json")
    write_scene(scene, forest, start)
    vlog, rlog = os.path.join(workdir, "vehicle.jsonl"), os.path.join(workdir, "runner.jsonl")
    py = [sys.executable, "-m", "deepflight.cli"]
    if lockstep is None:
        world = ["--obstacles", scene, "--speed", str(speed)]
        if (looks[0] != "plain" or sensor != "rgb") and looks[1] is not None:
            world += ["--seed", str(looks[1])]  # the seed draws the look and the sensor's errors; the scene file holds the forest
        takeoff = ["--arm", "--takeoff"]
    else:
        flown_s = float(max_s) + (0.1 if mission is not None else 0.0)
        world = ["--seed", str(lockstep[0]), "--forest", lockstep[1], "--lockstep", "--in-flight",
                 "--exit-on-collision", "--duration", repr(flown_s), "--linger", repr(LINGER_S),
                 "--lockstep-timeout", repr(LOCKSTEP_TIMEOUT_S)]
        takeoff = []  # already flying: the runner takes over as from a pilot
    world += ["--looks", looks[0], "--sensor", sensor]
    limit_wall = boot_timeout_s + (max_s + 30.0) / (speed if speed > 0 and lockstep is None else 1.0)
    for attempt in range(PORT_ATTEMPTS):
        listen, runner_port, watch_port, cam_port = free_udp_ports(4)
        relay, vehicle_target = None, runner_port
        if link_relay is not None:
            from deepflight.harness.relay import Relay

            relay = Relay(("127.0.0.1", runner_port), **link_relay).start()
            vehicle_target = relay.port
        vehicle = subprocess.Popen(py + ["sitl"] + world + ["--autopilot", autopilot,
                                         "--listen", "127.0.0.1:%d" % listen, "--target", "127.0.0.1:%d" % vehicle_target,
                                         "--target", "127.0.0.1:%d" % watch_port,
                                         "--camera-target", "127.0.0.1:%d" % cam_port,
                                         "--scan-target", "127.0.0.1:%d" % cam_port, "--log", vlog],
                                   stdout=subprocess.DEVNULL, stderr=open(os.path.join(workdir, "vehicle.err"), "w"),
                                   preexec_fn=_CHILD_SETUP)
        watch = VehicleClient("udpin:127.0.0.1:%d" % watch_port, MonotonicClock(), source_system=254,
                              source_component=190)
        # Speak first, so the vehicle knows this ground station's address from the start.
        watch.connection.conn.last_address = ("127.0.0.1", listen)
        t0_wall = time.monotonic()
        runner, land_seq = None, None
        try:
            ended = None
            if mission is not None:
                ended, land_seq = _upload(watch, vehicle, mission, boot_timeout_s, os.path.join(workdir, "mission.plan"))
            t_control = None
            if ended is None:
                runner = subprocess.Popen(
                    py + ["fly", "--model", str(model), "--backend", backend, "--sensor", sensor] + takeoff + [
                        "--mavlink", "udpin:127.0.0.1:%d" % runner_port, "--camera", "udp:127.0.0.1:%d" % cam_port,
                        "--log", rlog, "--max-flight-time", "100000", "--geofence", "100000"]
                    + (["--record-frames", str(record_frames)] if record_frames else [])
                    + (["--mission"] if mission is not None else [])
                    + (["--mission-weight", repr(float(mission_weight))] if mission_weight is not None else []),
                    stdout=subprocess.DEVNULL, stderr=open(os.path.join(workdir, "runner.err"), "w"),
                    preexec_fn=_CHILD_SETUP)
                ended, t_control = _watch_episode(vehicle, runner, watch, vlog, lockstep, max_s, t0_wall + limit_wall,
                                                  land_seq)
        finally:
            if runner is not None:
                _stop(runner)
            _stop(vehicle)
            watch.close()
            if relay is not None:
                relay.stop()
        # A process that finds its port taken (another process bound that port itself, after
        # free_udp_ports saw it free) exits before the runner takes control, and the episode
        # starts again on other ports.
        if t_control is not None or attempt + 1 == PORT_ATTEMPTS or not _port_was_taken(workdir):
            break
        if say:
            say("a port was taken before the vehicle or runner bound it (%s); starting again on other ports" % ended)
    if lockstep is None and ended == "collision" and os.path.exists(vlog):
        # Real time flies on 0.5 s past max_s so that the logs reach it; a collision in that
        # margin comes after the episode's end.
        _, start, collisions = _control_window(_read_jsonl(vlog), max_s)
        if start is not None and not collisions:
            ended = "time limit"
    return EpisodeRun(vlog, rlog, ended, time.monotonic() - t0_wall, land_seq)


def _upload(watch, vehicle, mission, timeout_s, plan_path):
    """Upload ``mission`` as the ground station once the vehicle's heartbeat is heard, keep it as
    a QGroundControl plan file; (None, the LAND item's seq), or (why not, None)."""
    from deepflight.ground.planfile import write_plan
    from deepflight.harness.ground_station import upload
    from deepflight.link.errors import LinkError

    def feed():
        if vehicle.poll() is not None:
            raise LinkError("the vehicle exited (%s)" % vehicle.returncode)

    try:
        watch.connection.wait_autopilot(timeout_s)
        items = upload(watch, mission, feed=feed)
    except LinkError as e:
        return "mission upload failed: %s" % e, None
    write_plan(plan_path, items, watch.mission.home())
    return None, mission.land_seq(watch.connection.autopilot.mission_item0_is_home)


def _lockstep_ending(vlog):
    """How a lockstep episode that the vehicle ended itself ended, from its closed log."""
    return "collision" if any(r["type"] == "collision" for r in _read_jsonl(vlog)) else "time limit"


def _watch_episode(vehicle, runner, watch, vlog, lockstep, max_s, deadline, land_seq=None):
    """Watch one episode's processes as a ground station until it ends or the wall-clock
    ``deadline`` passes; returns how it ended and the vehicle time the runner took control
    (None if it never did). ``land_seq``: a mission's LAND item, whose MISSION_CURRENT ends it
    ("reached": the runner handed the landing back)."""
    t_control = None
    while time.monotonic() < deadline:
        watch.connection.wait_readable(0.05)
        watch.connection.poll()
        if land_seq is not None and watch.mission.current_seq == land_seq:
            return "reached", t_control
        # In lockstep the vehicle ends the episode itself, closes its log and says so; it
        # lingers, answering the runner's hold on its way out, until stopped.
        if lockstep is not None and any(text.startswith("run ended") for _, _, text in watch.connection.statustexts):
            return _lockstep_ending(vlog), t_control
        if vehicle.poll() is not None:
            if lockstep is not None and vehicle.returncode == 0:  # ended, and its linger ran out
                return _lockstep_ending(vlog), t_control
            return "vehicle exited (%s)" % vehicle.returncode, t_control
        if runner.poll() is not None:
            return "runner exited (%s)" % runner.returncode, t_control
        if lockstep is None and any("collision" in text for _, _, text in watch.connection.statustexts):
            return "collision", t_control
        now_v = watch.connection.vehicle_time_s
        if t_control is None and watch.telemetry.in_command_mode and now_v is not None:
            t_control = now_v
        if lockstep is None and t_control is not None and now_v is not None and now_v - t_control >= max_s + 0.5:
            return "time limit", t_control
    return "timeout", t_control


class EpisodePair(object):
    """One vehicle and one runner flying episodes back to back (issue 31): the vehicle
    (``sitl --in-flight --episodes-from-stdin``, in lockstep, or in real time at ``speed``:
    the soak benchmark's) starts the forest of each seed on
    request, on the same link, and restarts its camera stream; the runner (``fly``, as for one
    episode) stacks frames afresh on the new stream and flies on. Each episode is the env's
    episode of its seed tick for tick, as :func:`fly_episode`'s are, without two process
    start-ups and a takeover per episode. ``fly(seed)`` flies one and returns its
    :class:`EpisodeRun`; the vehicle's log of each is ``workdir/vehicle-SEED.jsonl``, the
    runner's one log ``workdir/runner.jsonl``."""

    def __init__(self, model, env_config, workdir, backend="auto", autopilot="px4", max_s=100.0,
                 boot_timeout_s=60.0, say=None, speed=None):
        self.model, self.config, self.workdir = model, env_config, workdir
        self.speed = speed  # None: lockstep
        self.backend, self.autopilot, self.max_s = backend, autopilot, float(max_s)
        self.boot_timeout_s, self.say = boot_timeout_s, say
        self.vehicle = self.runner = None
        self._events = b""
        os.makedirs(workdir, exist_ok=True)
        self.runner_log = os.path.join(workdir, "runner.jsonl")

    def _vehicle_log(self, seed):
        return os.path.join(self.workdir, "vehicle-%d.jsonl" % seed)

    def _start(self, seed):
        """Both processes, the vehicle flying ``seed`` first; retried on fresh ports when one of
        them finds its port taken (see :func:`fly_episode`)."""
        py = [sys.executable, "-m", "deepflight.cli"]
        cfg = self.config
        for attempt in range(PORT_ATTEMPTS):
            listen, runner_port, cam_port = free_udp_ports(3)
            self.vehicle = subprocess.Popen(
                py + ["sitl", "--seed", str(seed), "--forest", cfg.forest.name, "--looks", cfg.looks,
                      "--sensor", cfg.sensor, "--in-flight", "--exit-on-collision"]
                + (["--lockstep", "--lockstep-timeout", repr(LOCKSTEP_TIMEOUT_S)] if self.speed is None
                   else ["--speed", repr(float(self.speed))]) + [
                      "--duration", repr(self.max_s), "--episodes-from-stdin", "--autopilot", self.autopilot,
                      "--listen", "127.0.0.1:%d" % listen, "--target", "127.0.0.1:%d" % runner_port,
                      "--camera-target", "127.0.0.1:%d" % cam_port, "--scan-target", "127.0.0.1:%d" % cam_port,
                      "--log", os.path.join(self.workdir, "vehicle-{seed}.jsonl")],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                stderr=open(os.path.join(self.workdir, "vehicle.err"), "w"), preexec_fn=_CHILD_SETUP)
            self.runner = subprocess.Popen(
                py + ["fly", "--model", str(self.model), "--backend", self.backend, "--sensor", cfg.sensor,
                      "--mavlink", "udpin:127.0.0.1:%d" % runner_port, "--camera", "udp:127.0.0.1:%d" % cam_port,
                      "--log", self.runner_log, "--max-flight-time", "1000000", "--geofence", "100000"],
                stdout=subprocess.DEVNULL, stderr=open(os.path.join(self.workdir, "runner.err"), "w"),
                preexec_fn=_CHILD_SETUP)
            event = self._next_event(time.monotonic() + self.boot_timeout_s + (self.max_s + 30.0) / (self.speed or 1.0))
            if event.get("event") == "ended" or attempt + 1 == PORT_ATTEMPTS or not _port_was_taken(self.workdir):
                return event
            self.close()
            if self.say:
                self.say("a port was taken before the vehicle or runner bound it; starting again on other ports")
        return event

    def _next_event(self, deadline):
        """The vehicle's next JSON event on its stdout, or ``{"event": why}`` when it cannot come
        (a process exited, or the wall-clock ``deadline`` passed)."""
        fd = self.vehicle.stdout.fileno()
        while True:
            line, sep, rest = self._events.partition(b"\n")
            if sep:
                self._events = rest
                if line.startswith(b"{"):
                    try:
                        return json.loads(line.decode())
                    except ValueError:
                        pass
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return {"event": "timeout"}
            if self.runner.poll() is not None:
                return {"event": "runner exited (%s)" % self.runner.returncode}
            ready, _, _ = select.select([fd], [], [], min(left, 0.5))
            if ready:
                data = os.read(fd, 65536)
                if not data:
                    self.vehicle.wait()
                    return {"event": "vehicle exited (%s)" % self.vehicle.returncode}
                self._events += data

    def fly(self, seed):
        """Fly the forest of ``seed``; its :class:`EpisodeRun` (``ended``: "collision", "time
        limit", or why the episode could not end)."""
        t0 = time.monotonic()
        deadline = t0 + self.boot_timeout_s + (self.max_s + 30.0) / (self.speed or 1.0)
        if self.vehicle is None:
            event = self._start(seed)
        else:
            try:
                self.vehicle.stdin.write(b"next %d\n" % seed)
                self.vehicle.stdin.flush()
            except OSError:  # the vehicle is gone: its exit is the answer
                pass
            event = self._next_event(deadline)
            while event.get("event") == "started":
                event = self._next_event(deadline)
        kind = event.get("event")
        if kind == "ended" and event.get("seed") == seed:
            why = event.get("why", "")
            ended = "collision" if why == "collision" else "time limit" if why.endswith("flown") else why
        else:
            ended = kind if kind != "ended" else "ended another episode (%s)" % event.get("seed")
        return EpisodeRun(self._vehicle_log(seed), self.runner_log, ended, time.monotonic() - t0)

    def close(self):
        if self.runner is not None:
            _stop(self.runner)  # first: its hold on the way out is answered by the waiting vehicle
        if self.vehicle is not None:
            try:
                self.vehicle.stdin.close()  # EOF: no more episodes
            except OSError:
                pass
            try:
                self.vehicle.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
            _stop(self.vehicle)
            self.vehicle.stdout.close()
        self.vehicle = self.runner = None
        self._events = b""


def seed_forest(env_config, seed):
    """The forest of ``ForestEnv.reset(seed=seed)`` without building the env (what a lockstep
    vehicle draws from its seed: sim/forest.py ``start_yaw_and_forest``)."""
    from deepflight.sim.forest import start_yaw_and_forest

    return start_yaw_and_forest(env_config.forest, np.random.default_rng(seed), (0.0, 0.0))[1]


def fly_back_to_back(episodes, model, env_config, workdir, workers=2, backend="auto", autopilot="px4", max_s=100.0,
                     say=None):
    """Lockstep episodes ``episodes`` ((index, seed), ...) on ``workers`` :class:`EpisodePair`
    s, each taking the next episode when it is done with one; yields each
    :class:`EpisodeOutcome` as it lands (in no fixed order: sort by ``index``). Closing the
    generator stops the pairs."""
    import queue
    import threading

    if workers < 1:
        raise ValueError("workers=%r must be >= 1" % (workers,))
    todo, done = queue.Queue(), queue.Queue()
    for item in episodes:
        todo.put(item)
    stop = threading.Event()

    def work(k):
        pair = EpisodePair(model, env_config, os.path.join(workdir, "worker%d" % k), backend, autopilot, max_s,
                            say=say)
        try:
            while not stop.is_set():
                try:
                    index, seed = todo.get_nowait()
                except queue.Empty:
                    break
                run = pair.fly(seed)
                try:
                    result, error = episode_result(seed, run, seed_forest(env_config, seed), env_config,
                                                   max_s=max_s), None
                except (RuntimeError, OSError, ValueError) as e:
                    result, error = None, "%s (%s)" % (e, run.ended)
                done.put(EpisodeOutcome(index, seed, result, run.ended, run.wall_s, None, error, pair.workdir,
                                        socket.gethostname()))
                if error is not None:
                    break
        finally:
            pair.close()
            done.put(None)

    threads = [threading.Thread(target=work, args=(k,), name="lockstep-pair-%d" % k, daemon=True)
               for k in range(min(workers, todo.qsize()))]
    for t in threads:
        t.start()
    try:
        left = len(threads)
        while left:
            o = done.get()
            if o is None:
                left -= 1
                continue
            yield o
    finally:
        stop.set()
        for t in threads:
            t.join()


class EpisodeOutcome(object):
    """One episode as ``sitl-eval`` reports it: episode ``index`` (forest ``seed``), its
    EpisodeResult (None, and ``error`` says why, if the runner never took control), how it ended,
    its wall time, the runner's ``end`` summary, and where it flew (``host``, ``workdir``)."""

    def __init__(self, index, seed, result, ended, wall_s, runner, error, workdir, host):
        self.index, self.seed, self.result, self.ended, self.wall_s = index, seed, result, ended, wall_s
        self.runner, self.error, self.workdir, self.host = runner, error, workdir, host


def fly_seed(index, seed, model, env_config, workdir, speed=1.0, backend="auto", autopilot="px4", lockstep=False,
             max_s=100.0, mission_weight=None):
    """Fly episode ``index`` of an evaluation, the forest and start of ``ForestEnv.reset(seed=seed)``,
    end to end (:func:`fly_episode`) and read it (:func:`episode_result`); an :class:`EpisodeOutcome`.
    ``sitl-eval`` calls it once per episode, here or in a Ray task.

    With the goal task (``env_config.goal``) the episode is the env's mission of that seed: its
    goal (``sim/goal.py`` ``draw_goal``) uploaded as a mission (``ground_station.goal_mission``),
    flown by the runner with the goal rule at ``mission_weight``, within the env's time limit
    (``EnvConfig.goal_time_limit_steps``: twice the straight flight) instead of ``max_s``."""
    from deepflight.sim.env import ForestEnv

    env = ForestEnv(env_config)
    try:
        forest, start = scene_for_seed(env, seed)
        goal = env.goal  # the env's goal of this seed (None without the goal task)
    finally:
        env.close()
    mission = None
    if goal is not None:
        from deepflight.harness.ground_station import goal_mission

        mission = goal_mission(goal, env_config)
        straight_m = math.hypot(goal[0] - start[0], goal[1] - start[1])
        max_s = env_config.goal_time_limit_steps(straight_m) / env_config.policy_hz
    run = fly_episode(model, forest, start, workdir, speed=speed, max_s=max_s, backend=backend, autopilot=autopilot,
                      lockstep=(seed, env_config.forest.name) if lockstep else None, looks=(env_config.looks, seed),
                      mission=mission, mission_weight=mission_weight, sensor=env_config.sensor)
    try:
        result, error = episode_result(seed, run, forest, env_config, max_s=max_s, goal=goal), None
    except RuntimeError as e:
        result, error = None, str(e)
    return EpisodeOutcome(index, seed, result, run.ended, run.wall_s, runner_summary(run), error, workdir,
                          socket.gethostname())


def _control_window(log, max_s):
    """(state records, index of the first in control or None, collisions in the ``max_s``
    after it) of a vehicle log: the episode as the env would have flown it."""
    states = [r for r in log if r["type"] == "state"]
    start = next((i for i, r in enumerate(states) if r["mode"] in IN_CONTROL_MODES), None)
    if start is None:
        return states, None, []
    t0 = states[start]["t_s"]
    return states, start, [r for r in log if r["type"] == "collision" and t0 <= r["t_s"] <= t0 + max_s + 1e-6]


def _reached_at(log, land_seq, t0, max_s):
    """The vehicle time MISSION_CURRENT first named the LAND item within ``max_s`` of ``t0`` (the
    runner handed the landing back: the goal reached), from the log's ``mission`` records; None if never."""
    return next((r["t_s"] for r in log if r["type"] == "mission" and r["event"] == "current"
                 and r["seq"] == land_seq and t0 - 1e-9 <= r["t_s"] <= t0 + max_s + 1e-6), None)


def episode_result(seed, run, forest, env_config, max_s=100.0, goal=None, arrival_radius_m=None):
    """The :class:`~deepflight.policy.evaluate.EpisodeResult` of a full-stack episode, from its logs.

    ``goal`` (x, y): a mission to it (``fly_episode(mission=...)``): it ends reached when the
    runner handed the landing back (``mission`` records of the vehicle log), and the result
    carries the ``mission`` record ``deepflight eval --goal`` keeps (policy/evaluate.py), its
    path over the straight line to the circle of ``arrival_radius_m`` (None: the env's)."""
    from deepflight.policy.evaluate import EpisodeResult
    from deepflight.sim.laser import per_cylinder_min_range
    from deepflight.sim.metrics import EncounterTracker
    from deepflight.sim.reward import reward

    log = _read_jsonl(run.vehicle_log)
    states, start, collisions = _control_window(log, max_s)
    if start is None:
        raise RuntimeError("the runner never took control (%s); see %s" % (run.ended, run.vehicle_log))
    t0 = states[start]["t_s"]
    reach_t = _reached_at(log, run.land_seq, t0, max_s) if goal is not None else None
    if reach_t is not None:  # a collision after the hand-back is not the episode's
        collisions = [c for c in collisions if c["t_s"] <= reach_t + 1e-9]
        if collisions:
            reach_t = None
    t_end = collisions[0]["t_s"] if collisions else (reach_t if reach_t is not None else t0 + max_s)
    # up to the crash (whose own record, at the crash's tick in lockstep, the collision stands for)
    window = [r for r in states[start:] if (r["t_s"] < t_end - 1e-9 if collisions else r["t_s"] <= t_end + 1e-6)]
    tracker = EncounterTracker(env_config.reward.safe_distance_m)
    reach = env_config.laser.range_m + float(np.max(forest.radius)) if len(forest.x) else 0.0
    distance, total, path = 0.0, 0.0, []
    crashed = bool(collisions)
    # the crash step last: the env's -10 as its last reward, its encounter counted as the env counts it
    for r in window + collisions[:1]:
        p = r["pose"]
        if path:
            distance += math.hypot(p["x"] - path[-1][0], p["y"] - path[-1][1])
            total += reward(r["d_obs_m"], env_config.reward)
        path.append((p["x"], p["y"]))
        near = np.nonzero(np.hypot(forest.x - p["x"], forest.y - p["y"]) < reach)[0]
        ranges = per_cylinder_min_range(env_config.laser, p["x"], p["y"], p["yaw"], forest.x[near], forest.y[near],
                                        forest.radius[near])
        tracker.update(near, ranges)
    t_last = t_end if crashed else min(t_end, window[-1]["t_s"])
    steps = max(1, int(round((t_last - t0) / 0.1)))
    displacement = math.hypot(path[-1][0] - path[0][0], path[-1][1] - path[0][1]) if path else 0.0
    scene = next((r for r in log if r["type"] == "scene"), {})
    look = scene.get("look") if scene.get("looks", "plain") != "plain" else None
    mission = None
    if goal is not None:
        gx, gy = float(goal[0]), float(goal[1])
        straight_m = math.hypot(gx - path[0][0], gy - path[0][1])
        if arrival_radius_m is None:
            arrival_radius_m = env_config.goal.arrival_radius_m if env_config.goal is not None else 2.0
        mission = {"reached": reach_t is not None, "timed_out": not crashed and reach_t is None,
                   "time_s": float(t_last - t0),
                   "path_over_straight": float(distance) / (straight_m - arrival_radius_m),
                   "straight_m": straight_m, "goal": [gx, gy],
                   "goal_distance_m": math.hypot(gx - path[-1][0], gy - path[-1][1])}
    result = EpisodeResult(seed, steps, float(distance), crashed, int(tracker.count), float(total), displacement,
                           look=look, mission=mission)
    result.path = path
    return result


def two_proportion_test(crashes_a, encountered_a, crashes_b, encountered_b, z_crit=1.959964):
    """Two-proportion z-test of the crash-per-encounter rates (1 - avoidance rate) of two evaluations.

    Returns ``(z, same)``: ``same`` when |z| < z_crit (95 %, two-sided): the two avoidance
    rates are equal within statistical error.
    """
    if encountered_a == 0 or encountered_b == 0:
        raise ValueError("both evaluations need encounters")
    pa, pb = crashes_a / encountered_a, crashes_b / encountered_b
    pooled = (crashes_a + crashes_b) / (encountered_a + encountered_b)
    var = pooled * (1 - pooled) * (1.0 / encountered_a + 1.0 / encountered_b)
    if var == 0:
        return 0.0, pa == pb
    z = (pa - pb) / math.sqrt(var)
    return z, abs(z) < z_crit


DISTANCE_TOLERANCE_M = 0.01  # issue 13: "distance within 1 cm"


def outcome(result):
    """A mission's outcome, as the mission table counts it: "reached", "collided" or "timed out"
    (None for an episode without a goal)."""
    m = result.mission
    if m is None:
        return None
    return "reached" if m["reached"] else "collided" if result.crashed else "timed out"


def episode_identity(full_stack, in_process):
    """Episode by episode: is the full-stack episode the in-process one (same crash, encounters
    and steps, distance within 1 cm; for missions the same outcome too)? For each that is not,
    the first step whose position differs (both need ``path``). Returns the JSON record
    ``sitl-eval --lockstep --compare`` (and ``--mission``) keeps."""
    same, differ, worst = 0, [], 0.0
    for a, b in zip(full_stack, in_process):
        d = abs(a.distance_m - b.distance_m)
        worst = max(worst, d)
        if (a.crashed, a.obstacles_encountered, a.steps, outcome(a)) \
                == (b.crashed, b.obstacles_encountered, b.steps, outcome(b)) and d <= DISTANCE_TOLERANCE_M:
            same += 1
            continue
        first = next((k for k, (p, q) in enumerate(zip(a.path, b.path)) if p != q), min(len(a.path), len(b.path)))
        gap = math.hypot(a.path[first][0] - b.path[first][0], a.path[first][1] - b.path[first][1]) \
            if first < min(len(a.path), len(b.path)) else None
        differ.append({"seed": a.seed, "first_differing_step": first, "gap_m_there": gap,
                       "full_stack": [a.steps, a.crashed, a.obstacles_encountered, a.distance_m]
                       + ([outcome(a)] if a.mission else []),
                       "in_process": [b.steps, b.crashed, b.obstacles_encountered, b.distance_m]
                       + ([outcome(b)] if b.mission else [])})
    bit_exact = sum(a.path == b.path for a, b in zip(full_stack, in_process))
    # identical by the counts above, yet not the same flight: where the two paths part
    diverging = [{"seed": a.seed, "first_differing_step": next(k for k, (p, q) in enumerate(zip(a.path, b.path))
                                                               if p != q)}
                 for a, b in zip(full_stack, in_process)
                 if a.path != b.path and a.seed not in {d["seed"] for d in differ}
                 and any(p != q for p, q in zip(a.path, b.path))]
    return {"episodes": len(full_stack), "identical": same, "bit_exact_paths": bit_exact,
            "max_distance_diff_m": worst, "differing": differ, "diverging": diverging,
            "missions": any(a.mission is not None for a in full_stack)}


def format_identity(rec):
    lines = ["lockstep: %d of %d %s identical to the in-process evaluation (same %scrash, encounters and "
             "steps, distance within 1 cm); %d with every step's position equal to the bit; largest distance "
             "difference %.3g m" % (rec["identical"], rec["episodes"],
                                     "missions" if rec.get("missions") else "episodes",
                                     "outcome, " if rec.get("missions") else "", rec["bit_exact_paths"],
                                     rec["max_distance_diff_m"])]
    for d in rec.get("diverging", ()):
        lines.append("  seed %d: the same outcome and counts, but the flight parts from the in-process one at "
                     "step %d (a decision taken differently there; docs/missions.md says why)"
                     % (d["seed"], d["first_differing_step"]))
    for d in rec["differing"]:
        lines.append("  seed %d differs first at step %d (%s): full stack %s, in process %s"
                     % (d["seed"], d["first_differing_step"],
                        "%.3g m apart" % d["gap_m_there"] if d["gap_m_there"] is not None else "one path ended",
                        d["full_stack"], d["in_process"]))
    return "\n".join(lines)


def runner_summary(run):
    ends = [r for r in _read_jsonl(run.runner_log) if r["type"] == "end"]
    return ends[-1] if ends else None
