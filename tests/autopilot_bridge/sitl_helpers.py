"""A SITL vehicle in a subprocess on free loopback ports, and a raw pymavlink client for it."""
import contextlib
import json
import os
import select
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from deepflight.harness.sitl_eval import free_udp_port  # noqa: E402,F401  (the tests use it from here)



class Vehicle:
    """``deepflight sitl`` running as its own process, as a user would run it."""

    def __init__(self, *extra, speed=4.0, client_ports=1, camera_port=None, log=None):
        self.client_ports = [free_udp_port() for _ in range(client_ports)]
        self.port = free_udp_port()
        args = [sys.executable, "-m", "deepflight.cli", "sitl", "--listen", f"127.0.0.1:{self.port}",
                "--speed", str(speed), "--camera-rate", "0" if camera_port is None else "30"]
        for p in self.client_ports:
            args += ["--target", f"127.0.0.1:{p}"]
        if camera_port is not None:
            args += ["--camera-target", f"127.0.0.1:{camera_port}"]
        if log is not None:
            args += ["--log", str(log)]
        args += list(extra)
        self.speed = speed
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        out, err = self.proc.communicate()
        return out, err


class Client:
    """A raw MAVLink 2 client (a ground station) on one of the vehicle's target ports."""

    def __init__(self, port: int, vehicle_port: int, sysid=255, compid=190):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid)
        # Speak first, before hearing the vehicle: register it as the udpin socket's client.
        addr = ("127.0.0.1", vehicle_port)
        self.conn.last_address = addr
        if hasattr(self.conn, "clients"):
            self.conn.clients.add(addr)
            self.conn.clients_last_alive[addr] = time.time() + 1e6
        self.mav = self.conn.mav

    def recv(self, types, timeout=5.0, cond=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
            if m is not None and (cond is None or cond(m)):
                return m
        return None

    def drain(self):
        """Drop everything received so far, so the next message is fresh."""
        while select.select([self.conn.port], [], [], 0)[0]:
            self.conn.recv_match(blocking=False)

    def command(self, command, *params, target=(1, 1), timeout=3.0, confirmation=0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target[0], target[1], command, confirmation, *p)
        return self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == command)

    def setpoint(self, forward=0.0, right=0.0, down=0.0, yaw_rate_frd=0.0, frame=8, mask=1479, target=1):
        self.mav.set_position_target_local_ned_send(0, target, 1, frame, mask, 0, 0, 0, forward, right, down,
                                                    0, 0, 0, 0, yaw_rate_frd)

    def boot_s(self, timeout=5.0) -> float:
        m = self.recv("ATTITUDE", timeout)
        return m.time_boot_ms / 1000.0

    def wait_until(self, cond, timeout, types="HEARTBEAT", feed=None):
        """Receive ``types`` until ``cond(msg)``; ``feed()`` runs between messages (e.g. setpoints)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if feed is not None:
                feed()
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.05)
            if m is not None and cond(m):
                return m
        return None

    def close(self):
        self.conn.close()



@contextlib.contextmanager
def mavsdk_autopilot(vehicle, timeout_s=20.0):
    """MAVSDK's native binding as a ground station on ``vehicle``'s first target port: yields
    the System of the autopilot it found, and destroys the Mavsdk instance after."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{vehicle.client_ports[0]}")
        system = sdk.first_autopilot(timeout_s)
        assert system is not None, "MAVSDK found no autopilot"
        yield system
    finally:
        sdk.destroy()


def wait_for(pred, timeout, what):
    """``pred()``'s first truthy value within ``timeout`` wall seconds, else AssertionError naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def angle_off_deg(a_deg, b_deg):
    """The smallest difference between two compass angles, degrees in [0, 180]."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def print_vehicle_story(log, err):
    """On a failure, what the vehicle said and whether it kept its speed (pytest shows stdout):
    its stderr's tail and the STATUSTEXT, lag and collision records of its run log ``log``."""
    print("vehicle stderr:", err[-2000:])
    with contextlib.suppress(OSError):
        for line in log.read_text().splitlines():
            rec = json.loads(line)
            if rec.get("type") in ("statustext", "lag", "collision"):
                print("vehicle:", rec)


def assert_px4_param_listing(every):
    """MAVSDK's ``param.get_all_params()`` (either client's result): PX4's names in PX4's types,
    each listed once, after MIS_TAKEOFF_ALT was set to 3.5 m."""
    ints = {p.name: p.value for p in every.int_params}
    floats = {p.name: p.value for p in every.float_params}
    assert ints["RTL_CONE_ANG"] == 30 and ints["MAV_SYS_ID"] == 1 and ints["MAV_TYPE"] == 2
    assert floats["MIS_TAKEOFF_ALT"] == pytest.approx(3.5)
    assert floats["COM_OF_LOSS_T"] == pytest.approx(1.0)
    assert not set(ints) & set(floats)


@contextlib.contextmanager
def native_mavsdk(empty_scene, wrap, speed):
    """A vehicle in ``empty_scene`` at ``speed`` and the native MAVSDK (4.x) connected to it as a
    ground station, healthy position and home; yields ``wrap(system)``. The vehicle's story is
    printed if the block fails, and a traceback on its stderr fails the test."""
    from pathlib import Path

    from mavsdk import ComponentType, Configuration, Mavsdk

    log = Path(empty_scene).with_name("vehicle.jsonl")
    failed = False
    vehicle = Vehicle("--obstacles", empty_scene, speed=speed, log=log)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{vehicle.client_ports[0]}")
        system = sdk.first_autopilot(20.0)
        assert system is not None, "MAVSDK found no autopilot"
        d = wrap(system)
        wait_for(lambda: d.tel.health().is_global_position_ok and d.tel.health().is_home_position_ok, 20,
                 "healthy global position and home")
        yield d
    except BaseException:
        failed = True
        raise
    finally:
        sdk.destroy()
        out, err = vehicle.stop()
        if failed:
            print_vehicle_story(log, err)
        assert "Traceback" not in err, err


async def first_of(stream, pred=lambda _: True, timeout=10.0, what="a telemetry value"):
    """The first item of a MAVSDK (gRPC) stream that satisfies ``pred``; the stream is closed after."""
    import asyncio

    async def scan():
        async with contextlib.aclosing(stream) as items:
            async for item in items:
                if pred(item):
                    return item
        raise AssertionError(f"the stream ended before {what}")
    try:
        return await asyncio.wait_for(scan(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"timed out waiting for {what}") from None
