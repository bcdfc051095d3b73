"""`deepflight view`: the live page, opened in a real headless Chromium during a SITL flight.

The vehicle (`deepflight sitl`) sends its telemetry to the runner, to the view and to a
ground-station client of the test's own, and its frames to the runner and to the view
(`--camera-target` twice). The page is read as a user sees it, in real time; the mode it
shows is checked against the vehicle's heartbeat as the test's ground station hears it, just
before and just after. Nothing here depends on how fast the machine is but the page's update
rate, which the page itself measures (>= 10 a second asked; it polls every 50 ms).
"""
import math
import select
import socket
import subprocess
import sys
import time

import pytest

from chromium_helpers import Chromium, find_chromium
from deepflight.link import modes
from runner_helpers import ROOT, Flight
from sitl_helpers import Client, free_udp_port

# What the page shows, and how many pixels of the path's colour the map image it shows holds
# (a PNG, lossless: drawing.PATH is BGR (190, 110, 20)).
PAGE = """(async () => {
  const v = window.deepflightView, $ = (id) => document.getElementById(id), img = $("map");
  if (!img.complete)  // the map reloads with every change: count the one being loaded
    await new Promise((done) => { img.addEventListener("load", done, {once: true});
                                  img.addEventListener("error", done, {once: true}); });
  let pathPx = 0;
  if (img.naturalWidth) {
    const c = document.createElement("canvas");
    c.width = img.naturalWidth; c.height = img.naturalHeight;
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    for (let i = 0; i < d.length; i += 4)
      if (Math.abs(d[i] - 20) < 40 && Math.abs(d[i + 1] - 110) < 40 && Math.abs(d[i + 2] - 190) < 40) pathPx++;
  }
  return {mode: $("mode").textContent, armed: $("armed").textContent, altitude: $("altitude").textContent,
          speed: $("speed").textContent, points: Number($("path").dataset.points), pathPx: pathPx,
          updates: v.updates, mapLoads: v.mapLoads, cameraLoads: v.cameraLoads, camera: $("camera").naturalWidth,
          rate: Number($("rate").dataset.rate), t: performance.now()};
})()"""


def _start_view(*args):
    proc = subprocess.Popen([sys.executable, "-m", "deepflight.cli", "view", "--port", "0"] + list(args),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(ROOT))
    ready = select.select([proc.stdout], [], [], 60)[0]
    line = proc.stdout.readline() if ready else ""
    if "http://" not in line:
        proc.kill()
        raise AssertionError("the view did not start: %s %s" % (line, proc.communicate()[1]))
    return proc, line.split()[2]


def _mode(gcs):
    gcs.drain()
    hb = gcs.recv("HEARTBEAT", timeout=5.0)
    assert hb is not None, "the test's ground station heard no heartbeat"
    return modes.mode_name(modes.px4_decode(*modes.px4_split(hb.custom_mode)), False)


def _until(browser, cond, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = browser.evaluate(PAGE)
        if cond(s):
            return s
        time.sleep(0.2)
    raise AssertionError("the page never showed %s: %s" % (what, s))


@pytest.mark.slow
def test_the_live_page_follows_a_sitl_flight_in_chromium(shipped_model, tmp_path):
    find_chromium()
    view_cam, gcs_port = free_udp_port(), free_udp_port()
    f = Flight(tmp_path, shipped_model, speed=2.0, run_runner=False,
               vehicle_args=["--camera-target", "127.0.0.1:%d" % view_cam, "--target", "127.0.0.1:%d" % gcs_port])
    gcs = Client(gcs_port, f.vehicle.port)
    view, url = _start_view("--mavlink", "udpin:127.0.0.1:%d" % f.vehicle.client_ports[1],
                            "--camera", "udp:127.0.0.1:%d" % view_cam, "--seed", "0", "--duration", "300")
    browser = None
    try:
        browser = Chromium(url, str(tmp_path / "profile"))
        # Before the runner: the vehicle as it boots, in Hold on the ground.
        # cameraLoads counts failed loads too, and an image not yet decoded reads 0 px: wait for the 420 px frame.
        _until(browser, lambda s: s["mode"] != "-" and s["cameraLoads"] > 0 and s["camera"] == 420, 30,
               "the vehicle and its camera")
        before = _mode(gcs)
        s = browser.evaluate(PAGE)
        assert before == s["mode"] == _mode(gcs) == "AUTO.LOITER" and s["armed"] == "disarmed", s
        assert float(s["altitude"].split()[0]) < 0.2
        # The runner arms, takes off and flies; the page follows.
        f.start_runner(shipped_model, "--arm", "--takeoff", "--duration", "60")
        f.wait_in_control(90)
        _until(browser, lambda s: s["mode"] == "OFFBOARD", 10, "OFFBOARD")
        before = _mode(gcs)
        s1 = browser.evaluate(PAGE)
        time.sleep(3.0)
        s2 = browser.evaluate(PAGE)
        after = _mode(gcs)
        assert before == s1["mode"] == s2["mode"] == after == "OFFBOARD", (before, s1, s2, after)
        assert s2["armed"] == "armed" and abs(float(s2["altitude"].split()[0]) - 2.0) < 0.2, s2
        assert 0.5 < float(s2["speed"].split()[0]) < 1.5, s2
        assert s2["points"] > s1["points"] > 0 and s2["pathPx"] > s1["pathPx"] > 0, (s1, s2)  # the path grows
        assert s2["mapLoads"] > s1["mapLoads"] and s2["cameraLoads"] > s1["cameraLoads"]
        per_s = (s2["updates"] - s1["updates"]) / ((s2["t"] - s1["t"]) / 1000.0)
        assert per_s >= 10.0 and s2["rate"] >= 10.0, (per_s, s2)
        browser.screenshot(str(tmp_path / "view.png"))
        assert (tmp_path / "view.png").stat().st_size > 20000
    finally:
        if browser is not None:
            browser.close()
        view.terminate()
        _, err = view.communicate(timeout=20)
        gcs.close()
        f.close()
    assert view.returncode == 0, err


def test_a_listen_only_client_never_sends():
    from pymavlink import mavutil

    from deepflight.link.client import VehicleClient
    from deepflight.link.errors import LinkError
    from deepflight.common.clock import MonotonicClock

    M = mavutil.mavlink
    for listen_only in (False, True):  # the same exchange: a commanding client answers, a listener never
        port = free_udp_port()
        client = VehicleClient("udpin:127.0.0.1:%d" % port, MonotonicClock(), listen_only=listen_only)
        vehicle = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % port, source_system=1, source_component=1)
        t_end = time.monotonic() + 1.5  # past the client's own 1 s heartbeat period
        while time.monotonic() < t_end:
            vehicle.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       modes.px4_encode(modes.Mode.HOLD), M.MAV_STATE_STANDBY)
            vehicle.mav.attitude_send(0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
            client.connection.wait_readable(0.1)
            client.connection.poll()
        assert client.telemetry.mode_name == "AUTO.LOITER" and client.telemetry.yaw_enu_rad == pytest.approx(math.pi / 2 - 0.5)
        heard = vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        assert (heard is None) == listen_only
        if listen_only:
            with pytest.raises(LinkError, match="sends nothing"):
                client.offboard.set_velocity_body(1.0, 0.0)
        client.close()
        vehicle.close()


def _view_error(*args):
    res = subprocess.run([sys.executable, "-m", "deepflight.cli", "view", "--duration", "5"] + list(args),
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("deepflight view: error:")
    return lines[0]


def test_bad_ports_and_sources_are_one_line_and_exit_2(tmp_path):
    assert "--port 70000: expected a port number" in _view_error("--port", "70000")
    page = socket.socket()
    page.bind(("127.0.0.1", 0))
    page.listen()
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        assert "Address already in use" in _view_error("--port", str(page.getsockname()[1]))
        # the runner's frame port: the view says how to get a stream of its own
        line = _view_error("--port", "0", "--camera", "udp:%d" % taken.getsockname()[1])
        assert "--camera-target 127.0.0.1:5600 --camera-target 127.0.0.1:5601" in line
        line = _view_error("--port", "0", "--camera", "off", "--mavlink", "udpin:127.0.0.1:%d" % taken.getsockname()[1])
        assert "cannot listen there" in line
    finally:
        page.close()
        taken.close()
    assert "the view sends nothing" in _view_error("--mavlink", "udpout:127.0.0.1:14550")
    assert "cannot read it" in _view_error("--port", "0", "--obstacles", str(tmp_path / "missing.json"))
