"""A SITL vehicle and a `deepflight fly` runner as separate processes over loopback UDP."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from deepflight.harness.relay import CameraFaults, Relay, camera_relay
from sitl_helpers import Client, Vehicle, free_udp_port

ROOT = Path(__file__).resolve().parents[2]


def read_jsonl(path):
    out = []
    try:
        with open(path) as f:
            for line in f:
                if line.endswith("\n"):
                    out.append(json.loads(line))
    except FileNotFoundError:
        pass
    return out


class Flight:
    """``deepflight sitl`` (PX4 or ArduPilot personality) and ``deepflight fly`` against it.

    ``camera``: the vehicle streams its camera to the runner; False leaves the runner's camera
    port to the test (see :attr:`camera_port`). ``gcs``: a ground-station client on the
    vehicle's second telemetry port. ``relay``: the MAVLink link between vehicle and runner runs
    through a :class:`~deepflight.harness.relay.Relay` (:attr:`relay`, clean until the test
    impairs it). ``camera_faults``: the vehicle's camera reaches the runner through a
    :class:`~deepflight.harness.relay.CameraFaults` relay (set its ``mode``).
    """

    def __init__(self, tmp_path, model, *runner_args, autopilot="px4", speed=3.0, camera=True, gcs=False,
                 vehicle_args=(), run_runner=True, relay=False, camera_faults=None, seed=0):
        self.tmp = Path(tmp_path)
        self.camera_port = free_udp_port()
        self.camera_relay = None
        vehicle_camera = self.camera_port
        if camera_faults is not None:
            self.camera_relay = camera_relay(("127.0.0.1", self.camera_port), camera_faults, seed=seed).start()
            vehicle_camera = self.camera_relay.port
        self.vehicle_log = self.tmp / "vehicle.jsonl"
        self.runner_log = self.tmp / "runner.jsonl"
        extra = list(vehicle_args) + (["--autopilot", "ardupilot"] if autopilot == "ardupilot" else [])
        self.vehicle = Vehicle(*extra, speed=speed, client_ports=2, log=self.vehicle_log,
                               camera_port=vehicle_camera if camera else None)
        self.mavlink_port = self.vehicle.client_ports[0]
        self.relay = None
        if relay:  # binds the port the vehicle sends to; the runner listens behind it
            self.mavlink_port = free_udp_port()
            self.relay = Relay(("127.0.0.1", self.mavlink_port), port=self.vehicle.client_ports[0], seed=seed).start()
        self.gcs = Client(self.vehicle.client_ports[1], self.vehicle.port) if gcs else None
        self.runner = None
        self._vehicle_stopped = False
        if run_runner:
            self.start_runner(model, *runner_args)

    def runner_cmd(self, model, *args):
        return [sys.executable, "-m", "deepflight.cli", "fly", "--model", str(model),
                "--mavlink", "udpin:127.0.0.1:%d" % self.mavlink_port,
                "--camera", "udp:127.0.0.1:%d" % self.camera_port, "--log", str(self.runner_log)] + list(args)

    def start_runner(self, model, *args):
        self.runner = subprocess.Popen(self.runner_cmd(model, *args), stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True, cwd=str(ROOT))
        return self.runner

    def wait_runner(self, timeout):
        try:
            out, err = self.runner.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.runner.kill()
            out, err = self.runner.communicate()
            raise AssertionError("runner did not finish in %.0f s:\n%s" % (timeout, err))
        return self.runner.returncode, err

    def log(self):
        return read_jsonl(self.runner_log)

    def vlog(self):
        """The vehicle's run log, complete: stops the vehicle first (it buffers its log)."""
        self.stop_vehicle()
        return read_jsonl(self.vehicle_log)

    def stop_vehicle(self):
        if not self._vehicle_stopped:
            self._vehicle_stopped = True
            self.vehicle.stop()

    def wait_log(self, cond, timeout, what="", source=None):
        """The first runner-log record with ``cond(record)``, polling the file."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for rec in (source or self.log)():
                if cond(rec):
                    return rec
            if self.runner is not None and self.runner.poll() is not None and source is None:
                break
            time.sleep(0.1)
        err = ""
        if self.runner is not None and self.runner.poll() is not None:
            err = self.runner.stderr.read()
        raise AssertionError("no log record %s within %.0f s\n%s" % (what, timeout, err))

    def wait_in_control(self, timeout=40):
        return self.wait_log(lambda r: r.get("text", "").startswith("in control"), timeout, "'in control'")

    def signal_runner(self, signum=signal.SIGINT):
        self.runner.send_signal(signum)

    def close(self):
        if self.runner is not None and self.runner.poll() is None:
            self.runner.kill()
            self.runner.communicate()
        if self.gcs is not None:
            self.gcs.close()
        self.stop_vehicle()
        for relay in (self.relay, self.camera_relay):
            if relay is not None:
                relay.stop()


def states(vlog, since_t=None):
    return [r for r in vlog if r["type"] == "state" and (since_t is None or r["t_s"] >= since_t)]
