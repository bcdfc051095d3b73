"""`deepflight fly --mission` against `deepflight sitl --lockstep --in-flight`: a ground station
uploads a mission, the runner downloads it, flies its legs with the policy and the goal rule,
moves the vehicle's MISSION_CURRENT along, and hands the LAND item back to the autopilot; a
ground station's mode change mid-mission stops it at once.

Lockstep holds simulated time at each frame until the runner's answer is in, so where the
vehicle flies does not depend on the machine's load: the outcomes asserted here are the
simulation's, not the wall clock's.
"""
import json
import math
import subprocess
import sys
import time

import pytest

from deepflight.link.modes import PX4_MAIN_AUTO, PX4_SUB_LAND, PX4_SUB_MISSION, px4_custom_mode
from mission_station import M, item, land, upload
from runner_helpers import ROOT, read_jsonl
from sitl_helpers import Client, free_udp_port

pytestmark = pytest.mark.slow
AUTO_LAND = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LAND)
AUTO_MISSION = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_MISSION)
POSCTL = px4_custom_mode(3)
# Two waypoints 8 m north, then 8 m east of the start (the local origin), reached within 3 m
# (param2), then land there. Within 2 m (the default) the shipped model may circle a waypoint it
# passes close by: the rule lets the network choose how hard to turn toward it, and it turns at
# 0.4 rad/s, a 2.5 m circle at 1 m/s (docs/missions.md, "Missions from a ground station").
RADIUS_M = 3.0
# The rule's weight: the default (2) is measured in forests; in a scene with nothing in sight the
# shipped network's Q-values favour one turn by more than the default bonus (it is not a scene it
# was trained in), and this test is of the runner's mission machinery, not of the rule.
WEIGHT = "6"
MISSION = [item(0, 8.0, 0.0, params=(0.0, RADIUS_M, 0.0, math.nan)),
           item(1, 8.0, 8.0, params=(0.0, RADIUS_M, 0.0, math.nan)), land(2)]


class LockstepMission:
    def __init__(self, tmp_path, model, mission, *runner_args):
        self.tmp = tmp_path
        scene = tmp_path / "scene.json"
        scene.write_text(json.dumps({"obstacles": [], "start": [0.0, 0.0, 0.0]}))
        self.vehicle_log, self.runner_log = tmp_path / "vehicle.jsonl", tmp_path / "runner.jsonl"
        listen, runner_port, gcs_port, cam = (free_udp_port() for _ in range(4))
        py = [sys.executable, "-m", "deepflight.cli"]
        self.vehicle = subprocess.Popen(py + ["sitl", "--obstacles", str(scene), "--lockstep", "--in-flight",
                                              "--listen", "127.0.0.1:%d" % listen,
                                              "--target", "127.0.0.1:%d" % runner_port,
                                              "--target", "127.0.0.1:%d" % gcs_port,
                                              "--camera-target", "127.0.0.1:%d" % cam, "--log", str(self.vehicle_log)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.gcs = Client(gcs_port, listen)
        assert self.gcs.recv("HEARTBEAT", timeout=20) is not None, "the vehicle did not come up"
        assert upload(self.gcs, mission).type == M.MAV_MISSION_ACCEPTED
        self.runner = subprocess.Popen(py + ["fly", "--model", str(model), "--mission", "--mission-weight", WEIGHT,
                                             "--mavlink", "udpin:127.0.0.1:%d" % runner_port,
                                             "--camera", "udp:127.0.0.1:%d" % cam, "--log", str(self.runner_log)]
                                       + list(runner_args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                       text=True, cwd=str(ROOT))
        self.current = []  # MISSION_CURRENT seqs as the ground station saw them, each change once
        self.modes = []  # the vehicle's custom_mode, each change once

    def watch(self, timeout_s, until=None):
        """Listen as the ground station until the runner exits (or ``until(self)``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.gcs.conn.recv_match(type=["MISSION_CURRENT", "HEARTBEAT"], blocking=True, timeout=0.05)
            if m is not None and m.get_type() == "MISSION_CURRENT" and m.seq not in self.current[-1:]:
                self.current.append(m.seq)
            if m is not None and m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 \
                    and m.custom_mode not in self.modes[-1:]:
                self.modes.append(m.custom_mode)
            if until is not None and until(self):
                return True
            if self.runner.poll() is not None and until is None:
                return True
        return False

    def finish(self, timeout_s=20):
        try:
            _, err = self.runner.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.runner.kill()
            _, err = self.runner.communicate()
            raise AssertionError("the runner did not end:\n" + err)
        self.watch(1.5, until=lambda s: False)  # the vehicle's heartbeats after the runner let go
        return self.runner.returncode, err

    def vlog(self):
        """The vehicle's run log, complete: stops the vehicle first (it buffers its log)."""
        self.close()
        return read_jsonl(self.vehicle_log)

    def close(self):
        for p in (self.runner, self.vehicle):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        if self.gcs is not None:
            self.gcs.close()
            self.gcs = None


@pytest.fixture
def mission_flight():
    made = []

    def make(*args):
        f = LockstepMission(*args)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()


def test_the_runner_flies_the_legs_moves_mission_current_and_hands_landing_back(mission_flight, shipped_model,
                                                                                 tmp_path):
    f = mission_flight(tmp_path, shipped_model, MISSION)
    assert f.watch(40), "the runner did not end"
    rc, err = f.finish()
    assert rc == 0, err
    log = read_jsonl(f.runner_log)
    end = log[-1]
    assert end["type"] == "end" and end["reason"].startswith("mission: 2 of 2 waypoints reached"), end
    assert end["mission"]["reached"] == 2 and end["mission"]["legs"] == 2
    # the ground station saw the mission advance: item 0, 1, then the LAND item handed back
    assert f.current == [0, 1, 2], f.current
    # handed over to the autopilot's mission mode, which flies the LAND item (docs/MODES.md P30)
    assert f.modes[-1] == AUTO_MISSION, f.modes
    assert "commanding LAND instead" not in err
    # every leg was flown toward its waypoint with the goal rule: each decision names its item
    decisions = [r for r in log if r["type"] == "decision"]
    assert [d["mission_seq"] for d in decisions] == sorted(d["mission_seq"] for d in decisions)
    assert {d["mission_seq"] for d in decisions} == {0, 1}
    reached = [r for r in log if r["type"] == "event" and "reached" in r]
    assert [r["mission_seq"] for r in reached] == [0, 1]
    # where the vehicle was when it handed back: within the second waypoint's radius (east 8, north 8)
    states = [r for r in f.vlog() if r["type"] == "state" and r["mode"] == "OFFBOARD"]
    last = states[-1]["pose"]
    assert math.hypot(last["x"] - 8.0, last["y"] - 8.0) <= RADIUS_M + 0.2, last
    assert end["mission"]["distance_m"] > 10.0


def test_a_ground_station_mode_change_mid_mission_stops_the_runner(mission_flight, shipped_model, tmp_path):
    f = mission_flight(tmp_path, shipped_model, MISSION)
    assert f.watch(40, until=lambda s: 1 in s.current), "the first leg was never finished"
    f.gcs.command(176, 1, 3)  # the ground station: POSCTL
    rc, err = f.finish()
    assert rc == 0, err
    end = read_jsonl(f.runner_log)[-1]
    assert "pilot or ground station took over" in end["reason"] and "POSCTL" in end["reason"], end
    assert f.modes[-1] == POSCTL and AUTO_LAND not in f.modes and AUTO_MISSION not in f.modes, f.modes
    assert 2 not in f.current  # the runner did not go on to the hand-back
    assert "commanded hold" not in err and "mission: item 2" not in err  # no hold, no hand-back: nothing more sent


def test_without_a_mission_the_runner_refuses_before_arming(flight, models, tmp_path):
    f = flight(tmp_path, models / "dqn.ts", "--mission", "--arm", "--takeoff", gcs=True)
    rc, err = f.wait_runner(40)
    assert rc == 2, err
    assert "refusing to fly: mission: the vehicle has no mission stored" in err
    hb = f.gcs.recv("HEARTBEAT", timeout=5)
    assert hb is not None and not hb.base_mode & 128  # never armed
