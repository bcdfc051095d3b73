"""A flight as its logs tell it: the vehicle's run log (``sitl --log``) and the runner's (``fly --log``).

:func:`load_flight` reads the files given, tells them apart by their records, and returns a
:class:`Flight` on the vehicle's clock (simulated time since boot):

- ``states``: the vehicle's 10 Hz ``state`` records (pose, mode, armed, d_obs);
- ``decisions``: the runner's ``decision`` records, each at its frame's capture time
  (``frame_t_s``, the camera header's boot time: the vehicle's clock), with the index of its
  recorded policy frame when the runner kept them (``fly --record-frames``);
- ``marks``: where the flight was when something happened: the vehicle's collisions (at their
  own time and pose) and the runner's safety verdicts other than ``fly`` (hover, pause,
  hand back), whose runner-clock times are carried onto the vehicle's clock through the
  decisions (each pairs a runner time with a frame time);
- ``forest``: the cylinders, from the vehicle log's ``scene`` record (a named forest and its
  seed is rebuilt in the env's draw order; a scripted scene lists its cylinders), or from a
  scene file (``--obstacles``) for a log that does not;
- ``frames``: the recorded policy frames (uint8 (N, 84, 84)), or None;
- ``waypoints``: the mission's waypoints in the sim's frame, from the vehicle log's last
  ``mission`` upload record (:class:`Waypoint`: seq, x, y, acceptance radius), and
  ``mission_current``: (t_s, seq) each time MISSION_CURRENT moved, for the item flown toward.

Every way a file can be wrong is a :class:`LogError` whose text is one line naming the file.
"""
from __future__ import annotations

import bisect
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from deepflight.link.mav import M
from deepflight.onboard.records import DecisionRecord

LEG_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME)  # the items drawn as waypoints
DEFAULT_ACCEPT_RADIUS_M = 2.0  # an item's param2 of 0: the runner's default (onboard/mission.py)
# the runner's verdicts worth a mark on the map (deepflight.onboard.safety's names)
MARKED_VERDICTS = ("hover", "pause", "hand_back")


class LogError(ValueError):
    """A log that cannot be replayed; the text is one line naming the file."""


@dataclass(frozen=True)
class State:
    t_s: float
    x: float
    y: float
    z: float
    yaw: float  # ENU, rad
    speed_m_s: float  # horizontal
    mode: str
    armed: bool
    d_obs_m: float


@dataclass(frozen=True)
class Decision:
    t_s: float  # the decided frame's capture time (vehicle clock)
    action: int
    yaw_rate_rad_s: float
    latency_ms: float
    frame_index: int | None  # into Flight.frames


@dataclass(frozen=True)
class Mark:
    t_s: float  # vehicle clock
    x: float
    y: float
    kind: str  # "collision", or a verdict of MARKED_VERDICTS
    text: str


@dataclass(frozen=True)
class Waypoint:
    seq: int  # the mission item
    x: float  # ENU m, the sim's frame
    y: float
    radius_m: float  # reached within this


@dataclass
class Flight:
    states: list
    decisions: list = field(default_factory=list)
    marks: list = field(default_factory=list)
    forest: object = None  # deepflight.sim.forest.Forest
    frames: object = None  # uint8 (N, H, W) or None
    scene: dict = field(default_factory=dict)
    frames_note: str = ""  # why there are no frames, when there are none
    waypoints: tuple = ()  # Waypoint, in mission order
    mission_current: list = field(default_factory=list)  # (t_s, seq) as MISSION_CURRENT moved

    def __post_init__(self):
        self._state_t = [s.t_s for s in self.states]
        self._decision_t = [d.t_s for d in self.decisions]
        self._current_t = [t for t, _ in self.mission_current]

    def current_at(self, t_s: float):
        """The mission item current at ``t_s`` (None before any MISSION_CURRENT was logged)."""
        i = _newest_at(self._current_t, t_s)
        return self.mission_current[i][1] if i >= 0 else None

    def state_at(self, t_s: float) -> int:
        """Index of the newest state at or before ``t_s`` (the first one before it began)."""
        return max(0, _newest_at(self._state_t, t_s))

    def decision_at(self, t_s: float):
        """The newest decision at or before ``t_s``, or None."""
        i = _newest_at(self._decision_t, t_s)
        return self.decisions[i] if i >= 0 else None

    def frame(self, decision):
        if decision is None or decision.frame_index is None or self.frames is None:
            return None
        return self.frames[decision.frame_index] if decision.frame_index < len(self.frames) else None


def _newest_at(times: list, t_s: float) -> int:
    """Index of the last of the sorted ``times`` at or before ``t_s`` (within 1 µs), -1 if none."""
    return bisect.bisect_right(times, t_s + 1e-6) - 1


def _read_jsonl(path: str) -> list:
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise LogError(f"{path}: cannot read it ({e.strerror or e})") from None
    out = []
    lines = raw.split(b"\n")
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            if n == len(lines):  # a last line cut short by a process that was killed mid-write
                break
            raise LogError(f"{path}: line {n} is not JSON: not a run log (sitl --log) or runner log (fly --log)") \
                from None
        if not isinstance(rec, dict) or "type" not in rec:
            raise LogError(f"{path}: line {n} has no record type: not a run log (sitl --log) or runner log "
                           "(fly --log)")
        out.append(rec)
    return out


def _kind(path: str, records: list) -> str:
    types = {r["type"] for r in records}
    if types & {"scene", "state"}:
        return "vehicle"
    if "decision" in types or any(r["type"] == "start" and "model" in r for r in records):
        return "runner"
    raise LogError(f"{path}: neither a vehicle run log (sitl --log: scene and state records) nor a runner log "
                   "(fly --log: start and decision records)")


def _states(path: str, records: list) -> list:
    out = []
    try:
        for r in records:
            if r["type"] == "state":
                p, v = r["pose"], r.get("velocity") or {}
                out.append(State(float(r["t_s"]), float(p["x"]), float(p["y"]), float(p["z"]), float(p["yaw"]),
                                 math.hypot(v.get("vx", 0.0), v.get("vy", 0.0)), str(r["mode"]),
                                 bool(r.get("armed", True)), float(r.get("d_obs_m", math.inf))))
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{path}: a state record lacks {e}: not a vehicle run log of this version") from None
    if not out:
        raise LogError(f"{path}: no state records: the vehicle flew no tick (see its stderr)")
    return out


def forest_of_scene(scene: dict):
    """The cylinders of a ``scene`` record: a scripted scene's own list, or a named forest of
    SPEC §1 rebuilt from its seed in the env's draw order around the start (as ``sitl --seed``
    builds it). KeyError, TypeError or ValueError when the record cannot say."""
    from deepflight.sim.config import forest_config
    from deepflight.sim.forest import scripted_forest, start_yaw_and_forest

    if scene.get("forest") == "scripted":
        return scripted_forest(scene["obstacles"], forest_config(None).cylinder_height_m)
    start = scene.get("start") or (0.0, 0.0)
    _, forest = start_yaw_and_forest(forest_config(scene["forest"]), np.random.default_rng(int(scene["seed"])),
                                     tuple(start[:2]))
    return forest


def forest_of_file(path: str):
    """The cylinders of a scene file (``sitl --obstacles FILE``); LogError, one line, if it is not one."""
    from deepflight.autopilot_bridge.scene import load_scene

    try:
        obstacles, _ = load_scene(path)
        return forest_of_scene({"forest": "scripted", "obstacles": obstacles})
    except ValueError as e:
        raise LogError(str(e)) from None


def _forest(path: str, records: list, obstacles_path: str | None):
    if obstacles_path is not None:
        return forest_of_file(obstacles_path), {"forest": "scripted", "file": obstacles_path}
    scene = next((r for r in records if r["type"] == "scene"), None)
    if scene is None:
        raise LogError(f"{path}: no scene record (a log from before they were written): give the scene file "
                       "that sitl flew with --obstacles FILE")
    if scene.get("forest") == "scripted" and "obstacles" not in scene:
        raise LogError(f"{path}: a scripted scene whose log does not list its cylinders: give the scene file "
                       "that sitl flew (sitl --obstacles FILE) with --obstacles FILE")
    try:
        return forest_of_scene(scene), scene
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{path}: the scene record cannot be rebuilt ({e})") from None


def mission_of_log(records: list):
    """(waypoints, [(t_s, seq), ...]) of a vehicle log's ``mission`` records (the last upload)."""
    waypoints, current = (), []
    for r in records:
        if r["type"] != "mission":
            continue
        if r.get("event") == "uploaded":
            first = int(r.get("first_seq", 0))
            waypoints = tuple(Waypoint(int(it["seq"]), float(it["x"]), float(it["y"]),
                                       float(it["param2"]) if it.get("param2") else DEFAULT_ACCEPT_RADIUS_M)
                              for it in r["items"] if it["command"] in LEG_COMMANDS and it["seq"] >= first
                              and it.get("x") is not None)
            current = []
        elif r.get("event") == "current":
            current.append((float(r["t_s"]), int(r["seq"])))
    return waypoints, current


def _decisions(path: str, records: list) -> list:
    out = []
    for r in records:
        if r["type"] != "decision":
            continue
        try:
            d = DecisionRecord.from_json(r)
            out.append(Decision(float(d.frame_t_s), int(d.action), float(d.yaw_rate_rad_s), float(d.latency_ms),
                                d.frame_index))
        except (TypeError, ValueError) as e:
            raise LogError(f"{path}: {e}: not a runner log of this version") from None
    return out


def runner_to_vehicle_time(records: list):
    """A function from the runner's clock to the vehicle's, through the decisions (each sent at
    runner time ``t_s`` on the frame captured at vehicle time ``frame_t_s``): interpolated
    between decisions, extrapolated beyond them at the flight's mean rate. None without decisions."""
    pairs = sorted((float(r["t_s"]), float(r["frame_t_s"])) for r in records if r["type"] == "decision")
    if not pairs:
        return None
    tr, tv = np.array(pairs).T
    rate = (tv[-1] - tv[0]) / (tr[-1] - tr[0]) if tr[-1] > tr[0] else 1.0

    def to_vehicle(t_r: float) -> float:
        if t_r < tr[0]:
            return float(tv[0] + rate * (t_r - tr[0]))
        if t_r > tr[-1]:
            return float(tv[-1] + rate * (t_r - tr[-1]))
        return float(np.interp(t_r, tr, tv))

    return to_vehicle


def _frames(path: str, records: list, frames_dir: str | None):
    """(frames or None, why not)."""
    from deepflight.onboard.frame_record import read_frames

    start = next((r for r in records if r["type"] == "start"), {})
    folder = frames_dir or start.get("record_frames")
    if not folder:
        return None, "no policy frames: the runner flew without --record-frames DIR"
    try:
        return read_frames(folder), ""
    except (OSError, ValueError) as e:
        if frames_dir:
            raise LogError(f"--frames {frames_dir}: {e}") from None
        return None, f"no policy frames: {e}"


def load_flight(paths, obstacles_path: str | None = None, frames_dir: str | None = None) -> Flight:
    """The :class:`Flight` in ``paths`` (the vehicle's run log, and the runner's log if given)."""
    logs = {}
    for path in paths:
        if os.path.isdir(path):
            raise LogError(f"{path}: a folder, not a log file")
        records = _read_jsonl(path)
        if not records:
            raise LogError(f"{path}: empty: not a run log")
        kind = _kind(path, records)
        if kind in logs:
            raise LogError(f"{path}: a second {kind} log (after {logs[kind][0]}): give one flight's logs")
        logs[kind] = (path, records)
    if "vehicle" not in logs:
        raise LogError("replay needs the vehicle's run log (sitl --log) for the map; the runner's log (fly --log) "
                       "adds the policy's frames and decisions")
    vpath, vrecs = logs["vehicle"]
    states = _states(vpath, vrecs)
    forest, scene = _forest(vpath, vrecs, obstacles_path)
    marks, frames, frames_note = [], None, "no runner log given"
    state_t = [s.t_s for s in states]
    for r in vrecs:
        if r["type"] == "collision":
            p = r["pose"]
            marks.append(Mark(float(r["t_s"]), float(p["x"]), float(p["y"]), "collision",
                              f"collision ({r.get('d_obs_m', math.nan):.2f} m)"))
    decisions = []
    if "runner" in logs:
        rpath, rrecs = logs["runner"]
        decisions = _decisions(rpath, rrecs)
        frames, frames_note = _frames(rpath, rrecs, frames_dir)
        to_vehicle = runner_to_vehicle_time(rrecs)
        for r in rrecs:
            if r["type"] == "safety" and r.get("action") in MARKED_VERDICTS and to_vehicle is not None:
                t = to_vehicle(float(r["t_s"]))
                s = states[max(0, _newest_at(state_t, t))]
                marks.append(Mark(t, s.x, s.y, r["action"], r.get("reason") or r["action"]))
    elif frames_dir:
        raise LogError("--frames needs the runner's log (fly --log), whose decisions index the frames")
    marks.sort(key=lambda m: m.t_s)
    try:
        waypoints, current = mission_of_log(vrecs)
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{vpath}: a mission record lacks {e}: not a vehicle run log of this version") from None
    return Flight(states=states, decisions=decisions, marks=marks, forest=forest, frames=frames, scene=scene,
                  frames_note=frames_note, waypoints=waypoints, mission_current=current)
